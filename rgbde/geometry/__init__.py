"""Geometry: poses, rotations, cameras, crops, errors and the one axis flip.

Everything else in rgbde may import from here; this package imports nothing
from the rest of rgbde except its errors.
"""

from rgbde.geometry.camera import DISTORTION_MODELS, CameraModel
from rgbde.geometry.conventions import (
    CV_GL_FLIP,
    conjugate_cv_gl,
    deg_from_rad,
    flip_cv_gl,
    m_from_mm,
    mm_from_m,
    rad_from_deg,
    s_from_us,
    us_from_s,
)
from rgbde.geometry.crop import CropWindow, box_crop, crop_resize
from rgbde.geometry.pose_errors import rotation_error_deg, translation_error_m
from rgbde.geometry.rotations import (
    matrix_from_quat_wxyz,
    matrix_from_rotvec,
    matrix_from_rotvec_torch,
    quat_wxyz_from_matrix,
    quat_wxyz_from_matrix_torch,
    rotation_angle,
    rotvec_from_matrix,
    rotvec_from_matrix_torch,
)
from rgbde.geometry.se3 import (
    compose,
    invert,
    make_pose,
    make_pose_torch,
    pose_from_rotvec_translation,
    rotvec_translation_from_pose,
    transform_points,
    validate_pose,
)

__all__ = [
    "CV_GL_FLIP",
    "DISTORTION_MODELS",
    "CameraModel",
    "CropWindow",
    "box_crop",
    "compose",
    "conjugate_cv_gl",
    "crop_resize",
    "deg_from_rad",
    "flip_cv_gl",
    "invert",
    "m_from_mm",
    "make_pose",
    "make_pose_torch",
    "matrix_from_quat_wxyz",
    "matrix_from_rotvec",
    "matrix_from_rotvec_torch",
    "mm_from_m",
    "pose_from_rotvec_translation",
    "quat_wxyz_from_matrix",
    "quat_wxyz_from_matrix_torch",
    "rad_from_deg",
    "rotation_angle",
    "rotation_error_deg",
    "rotvec_from_matrix",
    "rotvec_from_matrix_torch",
    "rotvec_translation_from_pose",
    "s_from_us",
    "transform_points",
    "translation_error_m",
    "us_from_s",
    "validate_pose",
]

from rgbde.geometry.delta import apply_delta, delta_between, rotate_delta, view_rotation  # noqa: E402

__all__ += ["apply_delta", "delta_between", "rotate_delta", "view_rotation"]
