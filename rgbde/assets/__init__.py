"""Files shipped with rgbde: the default tracked object and background photos.

Objects live in ``objects/<name>/``: the mesh files as they were copied from
their source, plus ``object.json`` describing provenance, licence and how the
raw mesh becomes a metric object (vertices ``(v + offset) * scale``, so the
bounding box is centred on the object origin and the largest vertex-to-vertex
distance is ``diameter_m``). See ``README.md`` next to this file.

Background photos are scikit-image's bundled sample images (no download).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources

import numpy as np

from rgbde.errors import InputError
from rgbde.render.mesh import Mesh, load_mesh

#: The object used when none is named (a textured rubber duck, 4,212 triangles).
DEFAULT_OBJECT = "duck"

# Photos from skimage.data that ship inside the scikit-image wheel (no pooch
# download); greyscale ones are repeated to 3 channels. ``moon`` and ``page``
# are left out: their docstrings state no licence. Sources: README.md.
_PHOTOS: dict[str, tuple[str, int | None]] = {
    # name: (skimage.data function, index into its tuple result or None)
    "astronaut": ("astronaut", None),
    "chelsea": ("chelsea", None),
    "coffee": ("coffee", None),
    "rocket": ("rocket", None),
    "motorcycle_left": ("stereo_motorcycle", 0),
    "motorcycle_right": ("stereo_motorcycle", 1),
    "hubble_deep_field": ("hubble_deep_field", None),
    "immunohistochemistry": ("immunohistochemistry", None),
    "retina": ("retina", None),
    "brick": ("brick", None),
    "grass": ("grass", None),
    "gravel": ("gravel", None),
    "camera": ("camera", None),
    "coins": ("coins", None),
    "clock": ("clock", None),
    "cell": ("cell", None),
    "text": ("text", None),
}


@dataclass(frozen=True, eq=False)
class ObjectModel:
    """A metric object model.

    Attributes:
        name: directory name under ``objects/``.
        mesh: the mesh in the object frame [m], origin at the bounding-box centre.
        diameter_m: largest vertex-to-vertex distance [m] (the crop width).
        extents_m: (x, y, z) bounding-box size [m].
    """

    name: str
    mesh: Mesh
    diameter_m: float
    extents_m: tuple[float, float, float]


def object_names() -> list[str]:
    """Names of the embedded objects (directories with an ``object.json``)."""
    root = resources.files(__name__) / "objects"
    return sorted(p.name for p in root.iterdir() if (p / "object.json").is_file())


def default_object() -> ObjectModel:
    """The default object (the duck, 0.18 m diameter), loaded once and cached."""
    return load_object(DEFAULT_OBJECT)


@lru_cache(maxsize=None)
def load_object(name: str) -> ObjectModel:
    """Load embedded object ``name`` as described by its ``object.json`` (cached).

    Raises:
        InputError: unknown name, or a description missing a field.
    """
    if name not in object_names():
        raise InputError("name", f"unknown object {name!r}; embedded objects: {object_names()}")
    directory = resources.files(__name__) / "objects" / name
    info_path = directory / "object.json"
    info = json.loads(info_path.read_text(encoding="utf-8"))
    try:
        with resources.as_file(directory) as folder:
            mesh = load_mesh(folder / info["mesh"], scale=info["scale"], offset=info["offset"])
        return ObjectModel(
            name=name,
            mesh=mesh,
            diameter_m=float(info["diameter_m"]),
            extents_m=tuple(float(e) for e in info["extents_m"]),
        )
    except KeyError as exc:
        raise InputError(str(info_path), f"object description lacks key {exc.args[0]!r}") from None


def normalisation(path, diameter_m: float) -> dict:
    """The ``object.json`` geometry fields that make the mesh at ``path`` metric.

    ``offset`` (file units) centres the bounding box on the origin; ``scale``
    [m per file unit] makes the largest vertex-to-vertex distance
    ``diameter_m``. Returns ``{"scale", "offset", "diameter_m", "extents_m",
    "num_triangles"}``, the last three measured on the resulting mesh.
    """
    raw = load_mesh(path, scale=1.0)
    # Bounds from the float64 file values, not the float32 mesh, so that the
    # centre is exact.
    import trimesh

    bounds = np.asarray(trimesh.load(path, force="mesh", process=False).bounds, dtype=np.float64)
    offset = -(bounds[0] + bounds[1]) / 2.0
    scale = float(diameter_m) / raw.diameter
    mesh = load_mesh(path, scale=scale, offset=offset)
    return {
        "scale": scale,
        "offset": offset.tolist(),
        "diameter_m": mesh.diameter,
        "extents_m": mesh.extents.tolist(),
        "num_triangles": mesh.num_triangles,
    }


def background_photos() -> list[str]:
    """Names of the bundled background photos, in a fixed order."""
    return list(_PHOTOS)


def background_photo(name_or_index: str | int) -> np.ndarray:
    """One background photo as an (H, W, 3) uint8 RGB array (a fresh copy).

    Args:
        name_or_index: a name from ``background_photos()`` or its index.
    """
    names = background_photos()
    if isinstance(name_or_index, (int, np.integer)):
        if not 0 <= name_or_index < len(names):
            raise InputError("name_or_index", f"photo index {name_or_index} out of range [0, {len(names)})")
        name = names[int(name_or_index)]
    else:
        name = str(name_or_index)
        if name not in _PHOTOS:
            raise InputError("name_or_index", f"unknown photo {name!r}; available: {names}")
    return _rgb_uint8(_load_photo(name))


def _load_photo(name: str) -> np.ndarray:
    import skimage.data

    function, index = _PHOTOS[name]
    image = getattr(skimage.data, function)()
    return image if index is None else image[index]


def _rgb_uint8(image: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3|4) uint8 -> (H, W, 3) uint8 copy."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise InputError("photo", f"expected uint8 pixels, got {image.dtype}")
    if image.ndim == 2:
        return np.repeat(image[:, :, None], 3, axis=2)
    return np.array(image[:, :, :3], copy=True)
