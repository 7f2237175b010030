"""A person (or an object) passing behind the tracked object.

Real recordings have people walking behind the user: large textured surfaces
that move across the view, fire events everywhere they pass, and change the
depth behind the object. Here a textured vertical rectangle (``width_m`` x
``height_m``, a person's shoulders and height by default) moves laterally at
``speed_m_s`` (a person walks at about 1.2-1.5 m/s) at depth ``depth_m`` in the
colour camera frame, between the object and the background plane, crossing
the colour camera's view once during the sequence. Lengths in metres, times
in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.geometry import make_pose
from rgbde.render.mesh import Mesh, make_mesh


@dataclass(frozen=True)
class Distractor:
    """One pass: the rectangle's centre is at ``(x0 + v (t - t0), y, z)`` in the colour camera frame."""

    t_start_s: float
    x_start_m: float
    speed_m_s: float  # signed: + moves to the image right
    y_m: float
    depth_m: float
    width_m: float
    height_m: float

    def pose_rgb(self, t_s: float) -> np.ndarray:
        """(4, 4) the rectangle in the colour camera frame at ``t_s``."""
        x = self.x_start_m + self.speed_m_s * (t_s - self.t_start_s)
        return make_pose(np.eye(3), np.array([x, self.y_m, self.depth_m]))

    def to_dict(self) -> dict:
        return {k: float(getattr(self, k)) for k in self.__dataclass_fields__}


def rectangle_mesh(width_m: float, height_m: float, texture: np.ndarray) -> Mesh:
    """A textured rectangle in the z = 0 plane facing -z (toward a camera looking along +z)."""
    w, h = 0.5 * width_m, 0.5 * height_m
    vertices = np.array([[-w, -h, 0.0], [w, -h, 0.0], [w, h, 0.0], [-w, h, 0.0]])
    uv = np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]], np.float32)  # image row 0 at the top (y down)
    faces = np.array([[0, 2, 1], [0, 3, 2]])
    normals = np.tile([0.0, 0.0, -1.0], (4, 1))
    return make_mesh(vertices, faces, normals=normals, uv=uv, texture=texture)


def draw_distractor(rng: np.random.Generator, seconds: float, half_fov_tan: float, *, depth_range_m=(0.85, 1.1),
                    speed_range_m_s=(0.9, 1.5), width_m: float = 0.45, height_m: float = 1.7) -> Distractor:
    """A random pass that crosses the view (``half_fov_tan``: tan of the half horizontal field of view).

    The crossing starts at a random time in the first half of the sequence (or
    at its start for short ones) from a random side, just outside the view.
    """
    depth = float(rng.uniform(*depth_range_m))
    speed = float(rng.uniform(*speed_range_m_s)) * (1.0 if rng.random() < 0.5 else -1.0)
    edge = depth * half_fov_tan + 0.5 * width_m
    t_start = float(rng.uniform(0.0, max(0.0, 0.5 * seconds - 0.5)))
    y = float(rng.uniform(-0.15, 0.25))  # torso height around the optical axis
    return Distractor(t_start, -edge if speed > 0 else edge, speed, y, depth, width_m, height_m)
