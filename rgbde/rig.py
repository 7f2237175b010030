"""The default simulated rig: Kinect 720p colour camera and a DAVIS346 beside it.

Numbers are realistic, not a calibration: the colour intrinsics are close to
the Azure Kinect factory calibration in ``tests/data/kinect`` (4096x3072 native,
cropped to 16:9 and scaled to 1280x720); the DAVIS346 has 18.5 um pixels behind a
4.8 mm lens (fx ~ 260 px). Real rigs come from ``rgbde calibrate``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.geometry import CameraModel, matrix_from_rotvec, make_pose, rad_from_deg


@dataclass(frozen=True)
class Rig:
    """Cameras of an RGB-D-E rig and the event camera's pose relative to the RGB one."""

    rgb_camera: CameraModel
    event_camera: CameraModel
    T_event_rgb: np.ndarray  # (4, 4): points in the RGB frame -> event frame [m]


def default_rgb_camera() -> CameraModel:
    """Azure Kinect colour camera, 1280x720 mode, pinhole part."""
    return CameraModel(width=1280, height=720, fx=611.8, fy=611.9, cx=639.3, cy=366.0)


def default_event_camera() -> CameraModel:
    """DAVIS346 (346x260) with a 4.8 mm lens, pinhole part."""
    return CameraModel(width=346, height=260, fx=260.0, fy=260.0, cx=172.5, cy=129.5)


def default_T_event_rgb() -> np.ndarray:
    """The DAVIS mounted 6 cm right of and 4 cm above the colour camera, toed in 2 deg.

    Returns (4, 4) ``T_event_rgb``.
    """
    centre_in_rgb = np.array([0.06, -0.04, 0.0])  # event camera centre in the RGB frame [m]
    R_rgb_event = matrix_from_rotvec(rad_from_deg(np.array([0.0, -2.0, 0.0])))
    T_rgb_event = make_pose(R_rgb_event, centre_in_rgb)
    R = T_rgb_event[:3, :3].T
    return make_pose(R, -R @ centre_in_rgb)


def default_rig() -> Rig:
    """The simulated RGB-D-E rig used by the demo and the synthetic sequences."""
    return Rig(default_rgb_camera(), default_event_camera(), default_T_event_rgb())
