"""Board poses from one view (PnP) and reprojection residuals.

Convention: ``T_cam_board`` maps board points [m] into the camera frame
(``docs/conventions.md``); residuals are ``projected - observed`` in pixels.
"""

from __future__ import annotations

import numpy as np

from rgbde.calib.targets import Observation
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, pose_from_rotvec_translation, rotvec_translation_from_pose, transform_points


def board_pose(camera: CameraModel, obs: Observation) -> np.ndarray:
    """(4, 4) ``T_cam_board`` of a planar board view by IPPE, refined by Levenberg-Marquardt."""
    import cv2

    if obs.n < 4:
        raise InputError(obs.name, f"{obs.n} corners are too few for a board pose (need 4)")
    obj = np.ascontiguousarray(obs.object_points, dtype=np.float64)
    img = np.ascontiguousarray(obs.image_points, dtype=np.float64)
    K, dist = camera.K, camera.opencv_distortion()
    planar = np.ptp(obj[:, 2]) < 1e-12
    flags = cv2.SOLVEPNP_IPPE if planar else cv2.SOLVEPNP_ITERATIVE
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=flags)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise InputError(obs.name, "no board pose fits these corners (PnP failed)")
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 50, 1e-12)
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec, crit)
    return pose_from_rotvec_translation(np.ravel(rvec), np.ravel(tvec))


def residuals_px(camera: CameraModel, T_cam_board: np.ndarray, obs: Observation) -> np.ndarray:
    """(N, 2) reprojection residuals [px]: ``project(T_cam_board @ X) - observed``."""
    pts = transform_points(np.asarray(T_cam_board), obs.object_points)
    return camera.project(pts) - obs.image_points


def rms_px(residuals: np.ndarray | list[np.ndarray]) -> float:
    """Root mean square of residual vector lengths [px] (OpenCV's RMS definition)."""
    if isinstance(residuals, list):
        residuals = np.concatenate([np.asarray(r).reshape(-1, 2) for r in residuals]) if residuals else np.zeros((0, 2))
    r = np.asarray(residuals, dtype=np.float64).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(r * r, axis=1)))) if len(r) else float("nan")


def rvec_tvec(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(4, 4) pose -> OpenCV's (rvec (3,), tvec (3,))."""
    return rotvec_translation_from_pose(T)


__all__ = ["board_pose", "residuals_px", "rms_px", "rvec_tvec"]
