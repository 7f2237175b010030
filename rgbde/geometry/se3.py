"""Rigid transforms as 4x4 homogeneous matrices, numpy or torch alike.

Convention: ``T_a_b`` maps points from frame b into frame a,
``p_a = T_a_b @ p_b``. Names chain: ``compose(T_a_b, T_b_c)`` is ``T_a_c`` and
``invert(T_a_b)`` is ``T_b_a``. All functions accept numpy arrays or torch
tensors of shape (..., 4, 4) and return the same kind.
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError, check_shape
from rgbde.geometry.rotations import matrix_from_rotvec, rotvec_from_matrix


def _is_torch(x) -> bool:
    return type(x).__module__.startswith("torch")


def _transpose(x):
    return x.transpose(-1, -2) if _is_torch(x) else np.swapaxes(x, -1, -2)


def compose(T_a_b, T_b_c):
    """``T_a_c = T_a_b @ T_b_c``; shapes (..., 4, 4), broadcasting."""
    return T_a_b @ T_b_c


def invert(T_a_b):
    """``T_b_a`` from ``T_a_b`` (..., 4, 4), exactly: ``[R^T, -R^T t]``."""
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., :3, 3:]
    Rt = _transpose(R)
    if _is_torch(T_a_b):
        import torch

        out = torch.zeros_like(T_a_b)
    else:
        T_a_b = np.asarray(T_a_b)
        out = np.zeros_like(T_a_b, dtype=np.result_type(T_a_b.dtype, np.float32))
    out[..., :3, :3] = Rt
    out[..., :3, 3:] = -(Rt @ t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T_a_b, points_b):
    """Points (..., N, 3) in frame b -> (..., N, 3) in frame a."""
    R = T_a_b[..., :3, :3]
    t = T_a_b[..., :3, 3]
    return points_b @ _transpose(R) + t[..., None, :]


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotation (..., 3, 3) and translation (..., 3) [m] -> pose (..., 4, 4), float64."""
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    check_shape("R", R, (..., 3, 3))
    check_shape("t", t, (..., 3))
    shape = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(shape + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def pose_from_rotvec_translation(rotvec: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Rotation vector (..., 3) [rad] and translation (..., 3) [m] -> (..., 4, 4)."""
    return make_pose(matrix_from_rotvec(rotvec), t)


def rotvec_translation_from_pose(T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pose (..., 4, 4) -> (rotation vector (..., 3) [rad], translation (..., 3) [m])."""
    T = np.asarray(T, dtype=np.float64)
    check_shape("T", T, (..., 4, 4))
    return rotvec_from_matrix(T[..., :3, :3]), T[..., :3, 3].copy()


def make_pose_torch(R, t):
    """torch: rotation (..., 3, 3) and translation (..., 3) -> pose (..., 4, 4)."""
    import torch

    shape = torch.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = torch.zeros(shape + (4, 4), dtype=R.dtype, device=R.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def validate_pose(T: np.ndarray, where: str, *, atol: float = 1e-5) -> np.ndarray:
    """Check poses (..., 4, 4): finite, last row [0 0 0 1], orthonormal rotation.

    Returns the poses as float64; raises ``InputError`` naming ``where``.
    """
    T = np.asarray(T, dtype=np.float64)
    if T.ndim < 2 or T.shape[-2:] != (4, 4):
        raise InputError(where, f"poses must have shape (..., 4, 4), got {T.shape}")
    if not np.all(np.isfinite(T)):
        bad = np.argwhere(~np.isfinite(T).all(axis=(-2, -1)))
        raise InputError(where, f"poses contain NaN or inf (first bad pose index {bad[0].tolist()})")
    last = np.zeros(4)
    last[3] = 1.0
    if not np.allclose(T[..., 3, :], last, atol=atol):
        raise InputError(where, "poses' last row must be [0, 0, 0, 1]")
    R = T[..., :3, :3]
    err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max() if R.size else 0.0
    if err > 1e-3:
        raise InputError(where, f"rotation part is not orthonormal (max |R R^T - I| = {err:.2e})")
    return T
