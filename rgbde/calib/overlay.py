"""The check image of the paper's Fig. 3: events projected onto an RGB frame.

An event pixel is a ray of the event camera; it meets the scene on a plane
(the moving board's, found in the RGB frame by PnP, or a fronto-parallel plane
at a given distance), and that 3D point is projected into the RGB camera
through ``T_rgb_event``. If the calibration is right in space and time, the
events line up with the board's edges in the RGB frame.
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, transform_points


def project_events_on_plane(x: np.ndarray, y: np.ndarray, cam_event: CameraModel, cam_rgb: CameraModel,
                            T_rgb_event: np.ndarray, plane_rgb: tuple[np.ndarray, float]) -> np.ndarray:
    """Event pixels (N,) x, (N,) y -> RGB pixels (N, 2) (NaN where the ray misses the plane).

    ``plane_rgb = (n, d)``: the plane ``n . p = d`` in the RGB camera frame [m],
    ``n`` a unit normal.
    """
    n_rgb, d_rgb = np.asarray(plane_rgb[0], dtype=np.float64), float(plane_rgb[1])
    T = np.asarray(T_rgb_event, dtype=np.float64)
    R, t = T[:3, :3], T[:3, 3]
    # plane in the event frame: n_rgb . (R p + t) = d  ->  (R^T n_rgb) . p = d - n_rgb . t
    n_ev = R.T @ n_rgb
    d_ev = d_rgb - n_rgb @ t
    px = np.stack([np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)], axis=-1)
    xy = cam_event.undistort_points(px)
    rays = np.concatenate([xy, np.ones((len(xy), 1))], axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = d_ev / (rays @ n_ev)
    lam = np.where(lam > 0, lam, np.nan)
    p_rgb = transform_points(T, rays * lam[:, None])
    return cam_rgb.project(p_rgb)


def plane_from_pose(T_cam_board: np.ndarray) -> tuple[np.ndarray, float]:
    """The board's plane ``(n, d)`` in the camera frame from ``T_cam_board``."""
    T = np.asarray(T_cam_board, dtype=np.float64)
    n = T[:3, 2]
    return n, float(n @ T[:3, 3])


def fronto_parallel_plane(distance_m: float) -> tuple[np.ndarray, float]:
    """The plane z = distance in the camera frame."""
    if not distance_m > 0:
        raise InputError("distance_m", f"plane distance must be positive [m], got {distance_m}")
    return np.array([0.0, 0.0, 1.0]), float(distance_m)


def draw_events(rgb: np.ndarray, uv: np.ndarray, polarity: np.ndarray, *, min_count: int = 2) -> np.ndarray:
    """RGB image (H, W, 3) uint8 with events drawn: blue positive, red negative.

    As in the paper's figure, only pixels with at least ``min_count`` events (default:
    more than one) are drawn, which hides isolated noise events.
    """
    img = np.array(rgb, dtype=np.uint8, copy=True)
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    h, w = img.shape[:2]
    ok = np.all(np.isfinite(uv), axis=1)
    u = np.rint(uv[ok, 0]).astype(int)
    v = np.rint(uv[ok, 1]).astype(int)
    p = np.asarray(polarity)[ok]
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v, p = u[inside], v[inside], p[inside]
    for sign, colour in ((1, (40, 90, 255)), (-1, (255, 40, 40))):
        sel = p == sign
        counts = np.zeros((h, w), int)
        np.add.at(counts, (v[sel], u[sel]), 1)
        img[counts >= min_count] = colour
    return img


__all__ = ["draw_events", "fronto_parallel_plane", "plane_from_pose", "project_events_on_plane"]
