"""The paper's pose errors (RGB-D-E, Dubeau et al., section 5).

One signature for both: ``(T_est, T_gt)`` poses (..., 4, 4) of the object in
the same camera frame.
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry.conventions import deg_from_rad
from rgbde.geometry.rotations import rotation_angle


def translation_error_m(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """``||t* - t||_2`` in metres, shape (...)."""
    T_est = np.asarray(T_est, dtype=np.float64)
    T_gt = np.asarray(T_gt, dtype=np.float64)
    return np.linalg.norm(T_est[..., :3, 3] - T_gt[..., :3, 3], axis=-1)


def rotation_error_deg(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """``arccos((tr(R^T R*) - 1) / 2)`` in degrees, shape (...).

    Computed with ``atan2`` (see ``rotation_angle``): the same value, but safe
    when rounding pushes the cosine past 1 and accurate for tiny errors.
    Accepts (..., 3, 3) rotations as well as poses.
    """
    R_est = np.asarray(T_est, dtype=np.float64)[..., :3, :3]
    R_gt = np.asarray(T_gt, dtype=np.float64)[..., :3, :3]
    return deg_from_rad(rotation_angle(np.swapaxes(R_est, -1, -2) @ R_gt))
