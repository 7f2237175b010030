"""What a time-of-flight depth camera registered to a colour camera gets wrong, beyond noise.

Applied to the depth map registered to the colour camera (metres, 0 =
missing), knowing the true scene depth and the colour image:

- **Parallax holes**: the depth camera sits beside the colour camera (the
  Azure Kinect's depth camera is 32 mm from its colour camera: the factory
  calibration in ``tests/data/kinect``), so it does not see some surfaces the
  colour camera sees, just beside foreground edges. After registration those
  colour pixels have no depth. A colour pixel is a hole when the depth camera's
  view of the same ray, rendered from its own centre, meets a surface more than
  ``occlusion_tol_m`` in front of the pixel's point.
- **Flying pixels**: a ToF pixel straddling a depth edge averages the two
  surfaces' returns and reports a depth in between (Hansard et al., "Time of
  Flight Cameras", Springer 2013, ch. 1: mixed pixels). The Kinect filters most
  of them; ``flying_prob`` of the edge pixels survive, at a random mix of the
  near and far depths.
- **Dark and grazing surfaces**: too little infrared returns from
  low-albedo surfaces and from surfaces seen at grazing angles, and the sensor
  invalidates those pixels (Azure Kinect DK documentation, "Azure Kinect depth
  camera": invalidation of low-signal and multipath pixels). Pixels darker than
  ``dark_level`` (colour luminance in [0, 1], a proxy for the infrared albedo)
  are dropped with probability ``dark_drop_prob``; pixels whose surface is
  tilted more than ``grazing_deg`` from the viewing ray (from the depth map's
  gradient) are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.geometry import CameraModel, transform_points
from rgbde.geometry.conventions import rad_from_deg

#: The Azure Kinect depth camera's centre in its colour camera frame [m]
#: (the factory calibration shipped in tests/data/kinect/pyk4a_calibration.json).
KINECT_DEPTH_CENTRE_IN_RGB_M = (-0.0321, -0.0022, 0.0039)


@dataclass(frozen=True)
class DepthArtifacts:
    """Which artifacts, and how strong (see the module docstring)."""

    parallax: bool = False
    depth_centre_in_rgb_m: tuple[float, float, float] = KINECT_DEPTH_CENTRE_IN_RGB_M
    occlusion_tol_m: float = 0.01
    flying_prob: float = 0.0
    edge_jump_m: float = 0.03
    dark_level: float = 0.0
    dark_drop_prob: float = 0.7
    grazing_deg: float = 90.0

    @property
    def any(self) -> bool:
        return self.parallax or self.flying_prob > 0 or self.dark_level > 0 or self.grazing_deg < 90


def T_depth_rgb(artifacts: DepthArtifacts) -> np.ndarray:
    """(4, 4) colour frame -> depth camera frame (axes parallel; the SDK's ~0.1 deg tilt is ignored)."""
    T = np.eye(4)
    T[:3, 3] = -np.asarray(artifacts.depth_centre_in_rgb_m, dtype=np.float64)
    return T


def parallax_holes(depth_rgb: np.ndarray, depth_seen: np.ndarray, camera: CameraModel, T_dep_rgb: np.ndarray,
                   tol_m: float) -> np.ndarray:
    """(H, W) bool: colour pixels whose surface point the depth camera cannot see.

    ``depth_rgb``: true depth in the colour camera (H, W) [m]; ``depth_seen``:
    true depth rendered from the depth camera's centre with the colour
    camera's intrinsics (H, W) [m].
    """
    valid = depth_rgb > 0
    v, u = np.nonzero(valid)
    pts = camera.unproject(np.stack([u, v], axis=1).astype(np.float64), depth_rgb[v, u].astype(np.float64))
    pts_dep = transform_points(T_dep_rgb, pts)
    uv = camera.project(pts_dep)
    ui, vi = np.rint(uv[:, 0]).astype(np.int64), np.rint(uv[:, 1]).astype(np.int64)
    inside = (ui >= 0) & (ui < camera.width) & (vi >= 0) & (vi < camera.height)
    hole = np.ones(u.size, bool)  # outside the depth camera's view: no depth either
    seen = depth_seen[vi[inside], ui[inside]]
    hole[inside] = (seen > 0) & (seen < pts_dep[inside, 2] - tol_m)
    out = np.zeros(depth_rgb.shape, bool)
    out[v, u] = hole
    return out


def depth_edges(z: np.ndarray, jump_m: float) -> np.ndarray:
    """(H, W) bool: pixels with a 4-neighbour more than ``jump_m`` away in depth (or missing beside valid)."""
    e = np.zeros(z.shape, bool)
    dx = np.abs(np.diff(z, axis=1)) > jump_m
    dy = np.abs(np.diff(z, axis=0)) > jump_m
    e[:, 1:] |= dx
    e[:, :-1] |= dx
    e[1:, :] |= dy
    e[:-1, :] |= dy
    return e


def flying_pixel_values(z_true: np.ndarray, rng: np.random.Generator, prob: float, jump_m: float):
    """``(where (H, W) bool, value (H, W) float32)``: edge pixels that report a mix of the two sides."""
    import cv2

    edges = depth_edges(z_true, jump_m) & (z_true > 0)
    where = edges & (rng.random(z_true.shape) < prob)
    kernel = np.ones((3, 3), np.uint8)
    z = z_true.astype(np.float32)
    near = cv2.erode(np.where(z > 0, z, 1e3).astype(np.float32), kernel)
    far = cv2.dilate(z, kernel)
    a = rng.random(z.shape).astype(np.float32)
    return where, np.where(where, a * near + (1 - a) * far, 0.0).astype(np.float32)


def grazing_mask(z_true: np.ndarray, camera: CameraModel, grazing_deg: float) -> np.ndarray:
    """(H, W) bool: surfaces tilted more than ``grazing_deg`` from the viewing direction."""
    if grazing_deg >= 90:
        return np.zeros(z_true.shape, bool)
    z = z_true.astype(np.float64)
    gy, gx = np.gradient(z)
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = np.hypot(gx * camera.fx, gy * camera.fy) / np.where(z > 0, z, np.inf)  # tan of the tilt
    edges = depth_edges(z, 0.03)  # depth edges are not surfaces: the flying-pixel rule covers them
    return (slope > np.tan(rad_from_deg(grazing_deg))) & (z > 0) & ~edges


def apply_depth_artifacts(measured: np.ndarray, z_true: np.ndarray, luminance: np.ndarray, camera: CameraModel,
                          rng: np.random.Generator, artifacts: DepthArtifacts,
                          depth_seen: np.ndarray | None = None) -> np.ndarray:
    """(H, W) float32 measured depth with the artifacts (``measured`` is not modified).

    ``measured``: the sensor model's depth [m]; ``z_true``: the true depth [m];
    ``luminance``: (H, W) colour luminance in [0, 1]; ``depth_seen``: true
    depth rendered from the depth camera's centre (needed for parallax).
    """
    out = np.array(measured, dtype=np.float32, copy=True)
    if artifacts.flying_prob > 0:
        where, value = flying_pixel_values(z_true, rng, artifacts.flying_prob, artifacts.edge_jump_m)
        out[where] = value[where]
    if artifacts.dark_level > 0:
        dark = (luminance < artifacts.dark_level) & (rng.random(out.shape) < artifacts.dark_drop_prob)
        out[dark] = 0.0
    out[grazing_mask(z_true, camera, artifacts.grazing_deg)] = 0.0
    if artifacts.parallax and depth_seen is not None:
        out[parallax_holes(z_true, depth_seen, camera, T_depth_rgb(artifacts), artifacts.occlusion_tol_m)] = 0.0
    return out
