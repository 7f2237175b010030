"""Rotation conversions: matrix, rotation vector (axis * angle, radians), quaternion.

Names carry the format: ``matrix_from_rotvec``, ``quat_wxyz_from_matrix``.
Quaternions are scalar-first ``(w, x, y, z)``, unit norm, with ``w >= 0`` on
output. numpy versions use scipy's ``Rotation`` (well-tested); torch versions
are differentiable and batch over leading dimensions.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from rgbde.errors import check_shape

# ----------------------------------------------------------------------- numpy


def matrix_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Rotation vectors (..., 3) [rad] -> rotation matrices (..., 3, 3)."""
    rotvec = np.asarray(rotvec, dtype=np.float64)
    check_shape("rotvec", rotvec, (..., 3))
    flat = rotvec.reshape(-1, 3)
    return Rotation.from_rotvec(flat).as_matrix().reshape(rotvec.shape[:-1] + (3, 3))


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> rotation vectors (..., 3) [rad], angle in [0, pi]."""
    R = np.asarray(R, dtype=np.float64)
    check_shape("R", R, (..., 3, 3))
    flat = R.reshape(-1, 3, 3)
    return Rotation.from_matrix(flat).as_rotvec().reshape(R.shape[:-2] + (3,))


def quat_wxyz_from_matrix(R: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) -> unit quaternions (..., 4), (w, x, y, z), w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    check_shape("R", R, (..., 3, 3))
    xyzw = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    wxyz = np.concatenate([xyzw[:, 3:], xyzw[:, :3]], axis=1)
    wxyz *= np.where(wxyz[:, :1] < 0, -1.0, 1.0)
    return wxyz.reshape(R.shape[:-2] + (4,))


def matrix_from_quat_wxyz(q: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4), (w, x, y, z), normalised here -> matrices (..., 3, 3)."""
    q = np.asarray(q, dtype=np.float64)
    check_shape("q", q, (..., 4))
    flat = q.reshape(-1, 4)
    xyzw = np.concatenate([flat[:, 1:], flat[:, :1]], axis=1)
    return Rotation.from_quat(xyzw).as_matrix().reshape(q.shape[:-1] + (3, 3))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (...) [rad] of rotation matrices (..., 3, 3), accurate near 0 and pi.

    Uses ``atan2(sin, cos)`` with ``cos = (tr R - 1) / 2`` and ``sin`` from the
    skew part, which equals ``arccos((tr R - 1) / 2)`` without its loss of
    precision for small angles and its domain errors from rounding.
    """
    R = np.asarray(R, dtype=np.float64)
    cos = (np.trace(R, axis1=-2, axis2=-1) - 1.0) / 2.0
    skew = np.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1
    )
    sin = np.linalg.norm(skew, axis=-1) / 2.0
    return np.arctan2(sin, cos)


# ----------------------------------------------------------------------- torch


def matrix_from_rotvec_torch(rotvec):
    """Rotation vectors (..., 3) [rad] -> matrices (..., 3, 3); torch, differentiable.

    Rodrigues' formula with Taylor expansions below 1e-4 rad so gradients stay
    finite at the identity.
    """
    import torch

    theta2 = (rotvec * rotvec).sum(-1, keepdim=True)
    theta = torch.sqrt(theta2.clamp_min(1e-24))
    small = theta2 < 1e-8
    a = torch.where(small, 1.0 - theta2 / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta2 / 24.0, (1.0 - torch.cos(theta)) / theta2.clamp_min(1e-24))
    K = _skew_torch(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device).expand(K.shape)
    return eye + a[..., None] * K + b[..., None] * (K @ K)


def quat_wxyz_from_matrix_torch(R):
    """Matrices (..., 3, 3) -> quaternions (..., 4) (w, x, y, z), w >= 0; torch.

    Shepperd's method: picks the largest of w, x, y, z to divide by, so it is
    stable for every rotation.
    """
    import torch

    m00, m01, m02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    m10, m11, m12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    m20, m21, m22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    candidates = torch.stack(
        [
            torch.stack([1 + m00 + m11 + m22, m21 - m12, m02 - m20, m10 - m01], -1),
            torch.stack([m21 - m12, 1 + m00 - m11 - m22, m01 + m10, m02 + m20], -1),
            torch.stack([m02 - m20, m01 + m10, 1 - m00 + m11 - m22, m12 + m21], -1),
            torch.stack([m10 - m01, m02 + m20, m12 + m21, 1 - m00 - m11 + m22], -1),
        ],
        -2,
    )  # (..., 4, 4): row i is 4 * q_i * q
    diag = torch.stack([candidates[..., i, i] for i in range(4)], -1)
    best = diag.argmax(-1, keepdim=True)
    row = torch.gather(candidates, -2, best[..., None].expand(best.shape[:-1] + (1, 4))).squeeze(-2)
    q = row / torch.linalg.norm(row, dim=-1, keepdim=True)
    return torch.where(q[..., :1] < 0, -q, q)


def rotvec_from_matrix_torch(R):
    """Matrices (..., 3, 3) -> rotation vectors (..., 3) [rad]; torch."""
    import torch

    q = quat_wxyz_from_matrix_torch(R)
    v = q[..., 1:]
    s = torch.linalg.norm(v, dim=-1, keepdim=True)
    angle = 2.0 * torch.atan2(s, q[..., :1])
    # angle / s -> 2 / w as s -> 0
    scale = torch.where(s < 1e-12, 2.0 / q[..., :1].clamp_min(1e-12), angle / s.clamp_min(1e-24))
    return v * scale


def _skew_torch(v):
    import torch

    zero = torch.zeros_like(v[..., 0])
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    return torch.stack(
        [torch.stack([zero, -z, y], -1), torch.stack([z, zero, -x], -1), torch.stack([-y, x, zero], -1)], -2
    )
