"""Triangle meshes for rendering: one immutable container and its loader.

Convention: vertices are in the object frame, in metres. Texture coordinates are
OpenGL-style, as in OBJ files: ``uv = (0, 0)`` is the bottom-left corner of the
texture image and ``(1, 1)`` the top-right, while ``texture`` itself is stored
as an ordinary image (row 0 at the top). Normals are unit vectors consistent
with the winding: a triangle whose vertices run counter-clockwise when seen
from outside has its normal pointing outside.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rgbde.errors import InputError, check_shape


@dataclass(frozen=True, eq=False)
class Mesh:
    """An indexed triangle mesh with optional UV texture or vertex colours.

    Arrays are copied to read-only arrays on construction, so a mesh can be
    cached (e.g. uploaded to the GPU once) by identity. Build one with
    ``make_mesh`` (which computes normals) or ``load_mesh``.

    Attributes:
        vertices: (N, 3) float32 positions [m] in the object frame.
        normals: (N, 3) float32 unit normals in the object frame.
        uv: (N, 2) float32 texture coordinates (OpenGL-style, v up) or None.
        colors: (N, 3) float32 vertex colours in [0, 1] or None.
        faces: (M, 3) uint32 vertex indices, counter-clockwise seen from outside.
        texture: (H, W, 3) uint8 texture image (row 0 at the top) or None; used
            only together with ``uv``.
    """

    vertices: np.ndarray
    normals: np.ndarray
    uv: np.ndarray | None
    colors: np.ndarray | None
    faces: np.ndarray
    texture: np.ndarray | None

    def __post_init__(self):
        n = _frozen(self, "vertices", np.float32, (None, 3)).shape[0]
        _frozen(self, "normals", np.float32, (n, 3))
        faces = _frozen(self, "faces", np.uint32, (None, 3))
        if faces.size and faces.max() >= n:
            raise InputError("faces", f"face index {int(faces.max())} out of range for {n} vertices")
        if self.uv is not None:
            _frozen(self, "uv", np.float32, (n, 2))
        if self.colors is not None:
            _frozen(self, "colors", np.float32, (n, 3))
        if self.texture is not None:
            _frozen(self, "texture", np.uint8, (None, None, 3))
            if self.uv is None:
                raise InputError("texture", "a texture needs per-vertex uv coordinates")

    @property
    def num_triangles(self) -> int:
        """Number of triangles M."""
        return int(self.faces.shape[0])

    @cached_property
    def extents(self) -> np.ndarray:
        """(3,) float64 size of the axis-aligned bounding box [m]."""
        v = self.vertices.astype(np.float64)
        return v.max(axis=0) - v.min(axis=0)

    @cached_property
    def diameter(self) -> float:
        """Largest vertex-to-vertex distance [m] (exact, over the convex hull)."""
        from scipy.spatial.distance import pdist

        hull = _hull_points(self.vertices.astype(np.float64))
        return float(pdist(hull).max()) if len(hull) > 1 else 0.0

    @cached_property
    def is_closed(self) -> bool:
        """True if the triangles bound a solid with outward winding.

        That is: once vertices at the same position are merged (OBJ splits them
        at texture seams), every edge is shared by exactly two triangles that
        run along it in opposite directions, and the enclosed signed volume is
        positive. Such a surface is only ever seen from outside through front
        faces (counter-clockwise on screen), so a renderer may skip its back
        faces; a plane or an open box is not closed.
        """
        v = self.vertices.astype(np.float64)
        f = self.faces.astype(np.int64)
        if len(f) < 4:
            return False
        _, position_id = np.unique(v, axis=0, return_inverse=True)
        f = position_id.ravel()[f]
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        if np.any(directed[:, 0] == directed[:, 1]):
            return False  # a degenerate triangle (two corners merged)
        # Closed and consistently wound <=> each directed edge appears once and its reverse once.
        forward = np.unique(directed, axis=0, return_counts=True)
        if forward[1].max() != 1:
            return False
        reverse = np.unique(directed[:, ::-1], axis=0)
        if len(reverse) != len(forward[0]) or not np.array_equal(reverse, forward[0]):
            return False
        a, b, c = v[self.faces[:, 0]], v[self.faces[:, 1]], v[self.faces[:, 2]]
        return bool(np.einsum("ij,ij->", a, np.cross(b, c)) > 0.0)  # six times the signed volume

    @cached_property
    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """``(centre (3,) float64 [m], radius [m])``: the bounding box centre and the farthest vertex from it."""
        v = self.vertices.astype(np.float64)
        if len(v) == 0:
            return np.zeros(3), 0.0
        centre = 0.5 * (v.min(axis=0) + v.max(axis=0))
        return centre, float(np.linalg.norm(v - centre, axis=1).max())


def make_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    normals: np.ndarray | None = None,
    uv: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    texture: np.ndarray | None = None,
) -> Mesh:
    """Build a ``Mesh``; normals default to ``smooth_normals(vertices, faces)``.

    Args:
        vertices: (N, 3) positions [m]. faces: (M, 3) vertex indices.
        normals: (N, 3) or None. uv: (N, 2) or None. colors: (N, 3) in [0, 1]
            or None. texture: (H, W, 3) uint8 or None.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    if normals is None:
        check_shape("vertices", vertices, (None, 3))
        check_shape("faces", faces, (None, 3))
        normals = smooth_normals(vertices, faces)
    return Mesh(vertices=vertices, normals=normals, uv=uv, colors=colors, faces=faces, texture=texture)


def smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area-weighted vertex normals (N, 3) float32, shared across UV seams.

    Vertices at the same position (an OBJ vertex split because it has two
    texture coordinates) get the same normal, so seams do not show in the
    shading. Each normal is the normalised sum of the cross products of the
    triangles touching its position; the cross product's length is twice the
    triangle's area, hence the area weighting. A vertex in no triangle gets 0.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    _, position_id = np.unique(v, axis=0, return_inverse=True)
    position_id = position_id.ravel()
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    acc = np.zeros((position_id.max() + 1 if v.size else 0, 3))
    for k in range(3):
        np.add.at(acc, position_id[f[:, k]], cross)
    n = acc[position_id]
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0).astype(np.float32)


def load_mesh(path: str | os.PathLike, *, scale: float = 1.0, offset=(0.0, 0.0, 0.0)) -> Mesh:
    """Read an OBJ/PLY (or any format trimesh reads) into a ``Mesh``.

    Vertices become ``(v + offset) * scale``, so ``offset`` is in file units and
    the result in metres. UVs with the material's texture image are kept (the
    material's diffuse colour is ignored: the texture is the albedo); otherwise
    per-vertex colours are kept; face colours are ignored. The file's normals
    are ignored: normals are recomputed with ``smooth_normals``, which keeps
    them consistent with the winding.

    Raises:
        InputError: naming ``path`` if the file is missing, unreadable or has
            no triangles.
    """
    import trimesh

    path = os.fspath(path)
    if not os.path.isfile(path):
        raise InputError(path, "mesh file not found")
    try:
        tm = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many types; name the file instead
        raise InputError(path, f"cannot read mesh: {type(exc).__name__}: {exc}") from exc
    if not isinstance(tm, trimesh.Trimesh) or len(tm.faces) == 0:
        raise InputError(path, "mesh has no triangles")
    offset = np.asarray(offset, dtype=np.float64)
    check_shape("offset", offset, (3,))
    vertices = (np.asarray(tm.vertices, dtype=np.float64) + offset) * float(scale)
    uv, texture, colors = _visuals(tm)
    return make_mesh(vertices, tm.faces, uv=uv, colors=colors, texture=texture)


def _visuals(tm) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """(uv, texture, colors) of a trimesh mesh; each may be None."""
    visual = tm.visual
    if visual.kind == "texture":
        image = getattr(visual.material, "image", None)
        if visual.uv is not None and image is not None:
            texture = np.asarray(image.convert("RGB"), dtype=np.uint8)
            return np.asarray(visual.uv, dtype=np.float32), texture, None
    if visual.kind == "vertex":
        colors = np.asarray(visual.vertex_colors, dtype=np.float32)[:, :3] / 255.0
        return None, None, colors
    return None, None, None


def _frozen(mesh: Mesh, name: str, dtype, shape: tuple) -> np.ndarray:
    """Replace field ``name`` with a read-only copy of dtype ``dtype``; check its shape."""
    array = np.array(getattr(mesh, name), dtype=dtype, copy=True)
    check_shape(name, array, shape)
    array.setflags(write=False)
    object.__setattr__(mesh, name, array)
    return array


def _hull_points(points: np.ndarray) -> np.ndarray:
    """The points (K, 3) on the convex hull of ``points`` (N, 3).

    The largest pairwise distance is between two hull vertices, so this cuts
    pdist's O(N^2) work to O(K^2). Flat or collinear point sets, where a 3D hull
    does not exist, fall back to a 2D hull in their plane or the two extremes.
    """
    from scipy.spatial import ConvexHull, QhullError

    points = np.unique(points, axis=0)
    if len(points) <= 4:
        return points
    try:
        return points[ConvexHull(points).vertices]
    except QhullError:
        pass
    centred = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    try:
        return points[ConvexHull(centred @ axes[:2].T).vertices]
    except QhullError:
        along = centred @ axes[0]
        return points[[int(np.argmin(along)), int(np.argmax(along))]]
