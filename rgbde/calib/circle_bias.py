"""The perspective bias of circle centres, and the calibration that takes it out.

A circle's image is (close to) an ellipse, and its detected centre is the centroid
of that ellipse's area (``rgbde.calib.corners.refine_circle_centres``). Under
perspective (and the lens) that centroid is not the image of the circle's centre:
the half of the circle nearer the camera images larger. The difference grows as
``f (r / Z)^2`` times the tilt: on the DAVIS346 views of ``simulate calibration``
(20 mm circles at 0.28-0.5 m) 0.06 px RMS, 0.2 px at most; on a Kinect IR or
colour camera of twice the focal length, twice that, which moves their focal
lengths by 0.1% and the rig's translations by 0.7 mm.

``calibrate_intrinsics_target`` calibrates, then moves every detected centre by
``project(centre) - centroid(projected rim)`` computed with the fitted camera and
that view's fitted pose, and calibrates again (twice: the bias depends little on
the parameters, so the second round changes the result by a small fraction of the
first). For chessboards it is ``calibrate_intrinsics``.

Convention: pixel (0, 0) is the centre of the top-left pixel; poses ``T_cam_board``
map board points [m] into the camera frame.
"""

from __future__ import annotations

import numpy as np

from rgbde.calib.boards import CircleGrid, Target
from rgbde.calib.detection import Observation
from rgbde.calib.intrinsics import IntrinsicsResult, calibrate_intrinsics
from rgbde.geometry import CameraModel, transform_points

#: Points on each circle's rim whose projections bound the imaged area.
RIM_POINTS = 128


def circle_image_centroids(camera: CameraModel, T_cam_board: np.ndarray, centres_m: np.ndarray, radius_m: float,
                           *, rim_points: int = RIM_POINTS) -> np.ndarray:
    """(N, 2) area centroids [px] of the images of circles of ``radius_m`` about ``centres_m`` (N, 3) [m] (board z = 0).

    Each rim is projected through ``camera`` (with its distortion) at ``T_cam_board`` (4, 4); the centroid is
    that polygon's (the shoelace formula).

    Example:
        >>> cam = CameraModel(200, 200, 100.0, 100.0, 99.5, 99.5)
        >>> T = np.eye(4); T[2, 3] = 1.0
        >>> circle_image_centroids(cam, T, np.zeros((1, 3)), 0.05).round(6).tolist()
        [[99.5, 99.5]]
    """
    a = np.linspace(0.0, 2.0 * np.pi, rim_points, endpoint=False)
    c = np.asarray(centres_m, np.float64).reshape(-1, 3)
    rim = np.zeros((c.shape[0], rim_points, 3))
    rim[..., 0] = c[:, None, 0] + radius_m * np.cos(a)[None, :]
    rim[..., 1] = c[:, None, 1] + radius_m * np.sin(a)[None, :]
    q = camera.project(transform_points(T_cam_board, rim.reshape(-1, 3))).reshape(c.shape[0], rim_points, 2)
    x, y = q[..., 0], q[..., 1]
    x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
    cross = x * y1 - x1 * y
    area = cross.sum(axis=1) / 2.0
    return np.stack([((x + x1) * cross).sum(axis=1), ((y + y1) * cross).sum(axis=1)], axis=1) / (6.0 * area[:, None])


def perspective_bias_px(camera: CameraModel, T_cam_board: np.ndarray, grid: CircleGrid,
                        centres_m: np.ndarray | None = None) -> np.ndarray:
    """(N, 2) [px]: the imaged circles' area centroids minus the images of their centres (``centres_m`` (N, 3) [m],
    default all of ``grid``'s)."""
    c = grid.object_points() if centres_m is None else np.asarray(centres_m, np.float64).reshape(-1, 3)
    return circle_image_centroids(camera, T_cam_board, c, grid.radius_m) - camera.project(transform_points(T_cam_board, c))


def corrected_observation(obs: Observation, camera: CameraModel, T_cam_board: np.ndarray,
                          grid: CircleGrid) -> Observation:
    """``obs`` with each centre moved by minus its perspective bias (``perspective_bias_px``) at this pose."""
    bias = perspective_bias_px(camera, T_cam_board, grid, obs.object_points)
    return Observation(obs.name, obs.image_size, obs.object_points, obs.image_points - bias, obs.ids)


def calibrate_intrinsics_target(observations: list[Observation], target: Target, *, rounds: int = 2,
                                **kwargs) -> tuple[IntrinsicsResult, list[Observation]]:
    """``calibrate_intrinsics(observations, **kwargs)``; for a ``CircleGrid`` with the perspective bias taken out
    (the module docstring) over ``rounds`` recalibrations. Returns the result and the observations it used."""
    result = calibrate_intrinsics(observations, **kwargs)
    if not isinstance(target, CircleGrid):
        return result, observations
    used = observations
    for _ in range(max(0, int(rounds))):
        used = [corrected_observation(o, result.camera, T, target)
                for o, T in zip(observations, result.fit.T_cam_board)]
        result = calibrate_intrinsics(used, **kwargs)
    return result, used


__all__ = ["RIM_POINTS", "calibrate_intrinsics_target", "circle_image_centroids", "corrected_observation",
           "perspective_bias_px"]
