"""Pose-delta errors of normalised network outputs (millimetres and degrees, for people)."""

from __future__ import annotations

import numpy as np

from rgbde.geometry import matrix_from_rotvec, mm_from_m, rotation_error_deg


def delta_errors(pred: np.ndarray, label: np.ndarray, trans_range_m: float, rot_range_rad: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample translation error [mm] and rotation error [deg] of (N, 6) normalised deltas.

    Translation: ``||t_pred - t_gt||``; rotation: the angle of ``R_pred^T R_gt``
    (``rgbde.geometry.rotation_error_deg``). Both (N,) float64.
    """
    pred = np.asarray(pred, dtype=np.float64).reshape(-1, 6)
    label = np.asarray(label, dtype=np.float64).reshape(-1, 6)
    trans_mm = mm_from_m(np.linalg.norm((pred[:, :3] - label[:, :3]) * trans_range_m, axis=1))
    R_pred = matrix_from_rotvec(pred[:, 3:] * rot_range_rad)
    R_gt = matrix_from_rotvec(label[:, 3:] * rot_range_rad)
    return trans_mm, rotation_error_deg(R_pred, R_gt)
