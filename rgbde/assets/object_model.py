"""Tracked objects: the embedded ones and a user's own, described by ``object.json``.

An object is a folder holding a mesh (OBJ, PLY, GLB: anything trimesh reads,
with its material and texture files) and ``object.json``, which says how the
raw mesh becomes metric: vertices ``(v + offset) * scale``, so the bounding box
is centred on the object origin and the largest vertex-to-vertex distance is
``diameter_m`` (the crop width of both networks). ``rgbde object init MESH
--diameter D`` (``write_object_description``) writes it beside the mesh.

An object is referred to by a *ref*: the name of an embedded object (``duck``)
or the path of a folder with an ``object.json`` (or of the file itself). Its
*identity* (name, diameter, SHA-256 of the metric mesh and texture) travels in
dataset shards, weights and simulated sequences, so that data, networks and
sequences of different objects are never mixed silently.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from functools import cached_property
from importlib import resources
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.render.mesh import Mesh, load_mesh

#: The object used when none is named (a textured rubber duck, 4,212 triangles).
DEFAULT_OBJECT = "duck"
DESCRIPTION = "object.json"
#: Keys ``object.json`` must have (the rest is provenance for people).
REQUIRED_KEYS = ("name", "mesh", "scale", "offset", "diameter_m", "extents_m")
_EMBEDDED = "rgbde.assets"


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A metric object model.

    Attributes:
        name: the object's name (its folder name for embedded objects).
        mesh: the mesh in the object frame [m], origin at the bounding-box centre.
        diameter_m: largest vertex-to-vertex distance [m] (the crop width).
        extents_m: (x, y, z) bounding-box size [m].
        ref: how to load it again (``load_object(ref)``), also in another
            process: the embedded name, or the absolute path of its folder.
    """

    name: str
    mesh: Mesh
    diameter_m: float
    extents_m: tuple[float, float, float]
    ref: str = DEFAULT_OBJECT

    @cached_property
    def mesh_sha256(self) -> str:
        """SHA-256 of the metric mesh (positions, faces, uv, colours, texture): equal for equal objects."""
        return mesh_digest(self.mesh)

    def identity(self) -> dict:
        """``{"name", "diameter_m", "mesh_sha256"}``: what data, weights and sequences record of the object."""
        return {"name": self.name, "diameter_m": float(self.diameter_m), "mesh_sha256": self.mesh_sha256}


def mesh_digest(mesh: Mesh) -> str:
    """Hex SHA-256 over a mesh's arrays (shapes and bytes; normals follow from them and are left out)."""
    h = hashlib.sha256()
    for name in ("vertices", "faces", "uv", "colors", "texture"):
        a = getattr(mesh, name)
        h.update(name.encode())
        if a is None:
            h.update(b"none")
            continue
        a = np.ascontiguousarray(a)
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def object_names() -> list[str]:
    """Names of the embedded objects (directories with an ``object.json``)."""
    root = resources.files(_EMBEDDED) / "objects"
    return sorted(p.name for p in root.iterdir() if (p / DESCRIPTION).is_file())


def default_object() -> ObjectModel:
    """The default object (the duck, 0.18 m diameter), loaded once and cached."""
    return load_object(DEFAULT_OBJECT)


def canonical_ref(ref: str | os.PathLike | None) -> str:
    """``ref`` as ``load_object`` caches it: an embedded name, or the absolute folder of an ``object.json``.

    ``None`` and ``"default"`` mean the default object.

    Raises:
        InputError: neither an embedded name nor an existing folder or ``object.json``.
    """
    if ref is None or str(ref) == "default":
        return DEFAULT_OBJECT
    text = os.fspath(ref)
    if text in object_names():
        return text
    path = Path(text).expanduser()
    if path.is_file() and path.name == DESCRIPTION:
        path = path.parent
    if path.is_dir():
        if not (path / DESCRIPTION).is_file():
            raise InputError(path, f"folder has no {DESCRIPTION}; make one with "
                                   f"`rgbde object init MESH --diameter D`")
        return str(path.resolve())
    raise InputError(text, f"neither an embedded object ({', '.join(object_names())}) nor a folder with an "
                           f"{DESCRIPTION}")


def load_object(ref: str | os.PathLike | None = None) -> ObjectModel:
    """Load an object by ref: an embedded name or a folder (or ``object.json``) of a user's object (cached).

    Raises:
        InputError: an unknown ref, a description that is not JSON or lacks a
            field, a missing mesh, or a mesh whose diameter no longer matches its
            description (the file changed since ``object.json`` was written).
    """
    key = canonical_ref(ref)
    if key not in _CACHE:
        _CACHE[key] = _load(key)
    return _CACHE[key]


#: Loaded objects by canonical ref (one ``ObjectModel`` per object and process).
_CACHE: dict[str, ObjectModel] = {}


def _load(ref: str) -> ObjectModel:
    if ref in object_names():
        directory = resources.files(_EMBEDDED) / "objects" / ref
        with resources.as_file(directory) as folder:
            return _from_folder(Path(folder), ref=ref, name=ref, check_diameter=False)
    return _from_folder(Path(ref), ref=ref, name=None, check_diameter=True)


def _from_folder(folder: Path, *, ref: str, name: str | None, check_diameter: bool) -> ObjectModel:
    info_path = folder / DESCRIPTION
    try:
        info = json.loads(info_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, RecursionError, json.JSONDecodeError) as exc:
        raise InputError(info_path, f"cannot read the object description: {exc}") from None
    if not isinstance(info, dict):
        raise InputError(info_path, "object description is not a JSON object")
    missing = [k for k in REQUIRED_KEYS if k not in info and not (k == "name" and name is not None)]
    if missing:
        raise InputError(info_path, f"object description lacks key {missing[0]!r}")
    try:
        scale, offset = float(info["scale"]), np.asarray(info["offset"], dtype=np.float64)
        diameter = float(info["diameter_m"])
        extents = tuple(float(e) for e in info["extents_m"])
    except (TypeError, ValueError) as exc:
        raise InputError(info_path, f"bad geometry fields: {exc}") from None
    if offset.shape != (3,) or len(extents) != 3 or not (scale > 0 and diameter > 0):
        raise InputError(info_path, "need scale > 0, diameter_m > 0, a 3-vector offset and three extents")
    mesh_path = mesh_in_folder(info["mesh"], folder, info_path)
    mesh = load_mesh(mesh_path, scale=scale, offset=offset)
    if check_diameter and abs(mesh.diameter - diameter) > 1e-4 * diameter:
        raise InputError(info_path, f"the mesh's diameter is {mesh.diameter:.6f} m, the description says "
                                    f"{diameter:.6f} m: {info['mesh']} changed since the description was "
                                    "written; run `rgbde object init` on it again")
    return ObjectModel(name=str(name if name is not None else info["name"]), mesh=mesh, diameter_m=diameter,
                       extents_m=extents, ref=ref)


def mesh_in_folder(mesh, folder: Path, where: Path) -> Path:
    """The mesh file ``object.json`` names, which must lie inside the object's ``folder``.

    ``mesh`` is a path relative to the folder. An absolute path, a ``..`` step
    or a symbolic link that leads out of the folder is refused, so that an
    ``object.json`` cannot make rgbde read (and render into its outputs) a
    file elsewhere.
    """
    if not isinstance(mesh, str) or not mesh.strip():
        raise InputError(where, f"mesh must be a file name relative to {folder}, got {mesh!r}")
    rel = Path(mesh)
    if rel.is_absolute() or rel.drive:
        raise InputError(where, f"mesh {mesh!r} is an absolute path; it must name a file inside {folder}")
    if ".." in rel.parts:
        raise InputError(where, f"mesh {mesh!r} steps out of the object's folder with '..'; it must name a "
                                f"file inside {folder}")
    try:
        root, path = folder.resolve(), (folder / rel).resolve()
    except (OSError, RuntimeError) as exc:  # RuntimeError: a symlink loop (Python < 3.13)
        raise InputError(where, f"mesh {mesh!r} cannot be resolved: {exc}") from None
    if not path.is_relative_to(root):
        raise InputError(where, f"mesh {mesh!r} is a link to {path}, outside the object's folder {folder}")
    if not path.is_file():
        raise InputError(where, f"its mesh {mesh!r} is not in {folder}")
    return path


def normalisation(path, diameter_m: float) -> dict:
    """The ``object.json`` geometry fields that make the mesh at ``path`` metric.

    ``offset`` (file units) centres the bounding box on the origin; ``scale``
    [m per file unit] makes the largest vertex-to-vertex distance
    ``diameter_m``. Returns ``{"scale", "offset", "diameter_m", "extents_m",
    "num_triangles"}``, the last three measured on the resulting mesh.
    """
    return _normalised(path, diameter_m)[0]


def _normalised(path, diameter_m: float) -> tuple[dict, Mesh]:
    """``(normalisation(path, diameter_m), the metric mesh it describes)``."""
    raw = load_mesh(path, scale=1.0)
    if not raw.diameter > 0:
        raise InputError(path, "mesh has no extent (all vertices at one point)")
    # Bounds from the float64 file values, not the float32 mesh, so that the
    # centre is exact.
    import trimesh

    bounds = np.asarray(trimesh.load(path, force="mesh", process=False).bounds, dtype=np.float64)
    offset = -(bounds[0] + bounds[1]) / 2.0 + 0.0  # + 0.0: no "-0.0" in object.json
    scale = float(diameter_m) / raw.diameter
    mesh = load_mesh(path, scale=scale, offset=offset)
    return {
        "scale": scale,
        "offset": offset.tolist(),
        "diameter_m": mesh.diameter,
        "extents_m": mesh.extents.tolist(),
        "num_triangles": mesh.num_triangles,
    }, mesh


def write_object_description(mesh_path: str | os.PathLike, diameter_m: float, *, name: str | None = None,
                             source: str | None = None, licence: str | None = None,
                             overwrite: bool = False) -> Path:
    """Write ``object.json`` beside ``mesh_path``, making it a user object (``load_object(folder)``).

    Args:
        mesh_path: the mesh file; its material and texture files stay beside it.
        diameter_m: the object's real largest extent [m] (vertex to vertex), as
            measured on the object: the mesh is scaled to it.
        name: the object's name (default: the mesh file's stem).
        source, licence: provenance, recorded for people.
        overwrite: replace an existing ``object.json``.

    Returns:
        The path of the written description (atomic write).

    Raises:
        InputError: a missing or unreadable mesh, a diameter that is not a
            positive size in metres, or an existing description without ``overwrite``.
    """
    from rgbde.io.atomic import atomic_write_path

    mesh_path = Path(mesh_path)
    if not mesh_path.is_file():
        raise InputError(mesh_path, "mesh file not found")
    diameter_m = float(diameter_m)
    if not 0.005 <= diameter_m <= 5.0:
        raise InputError("--diameter", f"{diameter_m:g} m is not an object's size in metres (0.005-5 m)")
    out = mesh_path.parent / DESCRIPTION
    if out.exists() and not overwrite:
        raise InputError(out, "exists; pass --force to replace it")
    geometry, mesh = _normalised(mesh_path, diameter_m)
    info = {
        "name": name or mesh_path.stem,
        "mesh": mesh_path.name,
        "source": source or "",
        "licence": licence or "",
        "transform": "vertices_m = (vertices_file + offset) * scale; offset in file units, scale in metres per "
                     "file unit",
        **geometry,
        "appearance": appearance(mesh),
        "mesh_sha256": mesh_digest(mesh),
    }
    with atomic_write_path(out) as tmp:
        tmp.write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    _CACHE.pop(str(out.parent.resolve()), None)  # a cached object of this folder is stale now
    return out


def appearance(mesh: Mesh) -> str:
    """``"texture"``, ``"vertex colours"`` or ``"none"``: what the renderer paints the object with."""
    if mesh.texture is not None:
        return "texture"
    return "vertex colours" if mesh.colors is not None else "none"


def check_recorded_object(meta: dict, obj: ObjectModel, where) -> None:
    """Refuse a sequence whose metadata (``rgbde simulate``'s ``object``, ``object_sha256``) names another object.

    Recordings and the paper's layout carry no object: nothing to check then.
    """
    name, digest = meta.get("object"), meta.get("object_sha256")
    if name is None and digest is None:
        return
    if (digest is not None and digest != obj.mesh_sha256) or (digest is None and name != obj.name):
        raise InputError(where, f"sequence shows object {name!r}, the trackers are set up for {obj.name!r}: pass "
                                "--object with the object it was simulated with")
