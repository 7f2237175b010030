"""The default simulated rig: Kinect 720p colour camera and a DAVIS346 beside it.

Numbers are realistic, not a calibration: the colour intrinsics are close to
the Azure Kinect factory calibration in ``tests/data/kinect`` (4096x3072 native,
cropped to 16:9 and scaled to 1280x720); the DAVIS346 has 18.5 um pixels behind a
4.8 mm lens (fx ~ 260 px). The Kinect's depth camera (``default_depth_camera``,
``default_T_rgb_depth``) is not part of ``Rig`` (the simulated sequences carry depth
registered to the colour camera); the synthetic calibration rig
(``rgbde.calib.synthetic``) is this rig with its depth camera, plus a named build error.
Real rigs come from ``rgbde calibrate``.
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


def default_event_mount() -> tuple[np.ndarray, np.ndarray]:
    """Where the DAVIS sits on the rig: ``(centre_in_rgb, rotvec_rgb_event_deg)``.

    Returns:
        centre_in_rgb: (3,) the event camera's centre in the RGB frame [m]: 6 cm right, 4 cm up.
        rotvec_rgb_event_deg: (3,) rotation vector of ``R_rgb_event`` [deg]: toed in 2 deg about y.
    """
    return np.array([0.06, -0.04, 0.0]), np.array([0.0, -2.0, 0.0])


def default_T_event_rgb() -> np.ndarray:
    """The DAVIS mounted 6 cm right of and 4 cm above the colour camera, toed in 2 deg.

    Returns (4, 4) ``T_event_rgb``.
    """
    centre_in_rgb, rotvec_rgb_event_deg = default_event_mount()
    R_rgb_event = matrix_from_rotvec(rad_from_deg(rotvec_rgb_event_deg))
    T_rgb_event = make_pose(R_rgb_event, centre_in_rgb)
    R = T_rgb_event[:3, :3].T
    return make_pose(R, -R @ centre_in_rgb)


def default_depth_camera() -> CameraModel:
    """Azure Kinect depth camera, NFOV unbinned mode (640x576), pinhole part."""
    return CameraModel(width=640, height=576, fx=504.2, fy=504.3, cx=321.7, cy=329.4)


def default_T_rgb_depth() -> np.ndarray:
    """The Kinect colour camera about 32 mm beside the depth camera, tilted by 5 deg (like the Azure
    Kinect's factory calibration).

    Returns (4, 4) ``T_rgb_depth``: points in the depth frame -> colour frame [m].
    """
    return make_pose(matrix_from_rotvec(rad_from_deg(np.array([-4.94, 0.03, 0.07]))),
                     np.array([-0.03208, -0.00221, 0.00388]))


def default_rig() -> Rig:
    """The simulated RGB-D-E rig used by the demo and the synthetic sequences."""
    return Rig(default_rgb_camera(), default_event_camera(), default_T_event_rgb())
