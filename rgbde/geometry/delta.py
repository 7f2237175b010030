"""Pose deltas as the trackers' networks predict them (Garon et al.'s parameterisation).

A delta ``(t_d, rotvec_d)`` moves a pose ``T_cam_obj`` of an object seen by a
camera: the rotation is about the object's own centre, in camera axes, and the
translation is added in the camera frame::

    R_new = R_d @ R_prev,    t_new = t_prev + t_d

The paper writes this ``P_t = dP P_{t-1}`` (eq. 3). A delta estimated in one
camera's frame (the event camera) is brought into another's (the RGB camera)
by rotating both vectors into the other camera's axes (``rotate_delta``):
since both cameras see the same object centre, no translation of the rig
enters. Units: metres and radians.
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import check_shape
from rgbde.geometry.rotations import matrix_from_rotvec, rotvec_from_matrix


def delta_between(T_prev: np.ndarray, T_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The delta taking ``T_prev`` to ``T_next`` (both (..., 4, 4) in the same camera).

    Returns ``(t_d (..., 3) [m], rotvec_d (..., 3) [rad])``.
    """
    T_prev = np.asarray(T_prev, dtype=np.float64)
    T_next = np.asarray(T_next, dtype=np.float64)
    check_shape("T_prev", T_prev, (..., 4, 4))
    check_shape("T_next", T_next, (..., 4, 4))
    R_d = T_next[..., :3, :3] @ np.swapaxes(T_prev[..., :3, :3], -1, -2)
    return T_next[..., :3, 3] - T_prev[..., :3, 3], rotvec_from_matrix(R_d)


def apply_delta(T_prev: np.ndarray, t_d: np.ndarray, rotvec_d: np.ndarray) -> np.ndarray:
    """``T_next`` (..., 4, 4) from ``T_prev`` (..., 4, 4) and a delta ((..., 3) m, (..., 3) rad)."""
    T_prev = np.asarray(T_prev, dtype=np.float64)
    T = np.array(T_prev, copy=True)
    T[..., :3, :3] = matrix_from_rotvec(rotvec_d) @ T_prev[..., :3, :3]
    T[..., :3, 3] = T_prev[..., :3, 3] + np.asarray(t_d, dtype=np.float64)
    return T


def rotate_delta(T_b_a: np.ndarray, t_d: np.ndarray, rotvec_d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A delta expressed in camera a's axes -> the same motion in camera b's axes.

    ``T_b_a`` (4, 4) maps camera a's frame into camera b's (e.g. ``T_rgb_event``
    to bring the event net's delta into the RGB frame). Only its rotation is
    used: ``t_b = R_ba t_a`` and ``R_d,b = R_ba R_d,a R_ba^T``, which for a
    rotation vector is ``rotvec_b = R_ba rotvec_a``.
    """
    R = np.asarray(T_b_a, dtype=np.float64)[:3, :3]
    return np.asarray(t_d, dtype=np.float64) @ R.T, np.asarray(rotvec_d, dtype=np.float64) @ R.T


def view_rotation(t_cam_obj: np.ndarray) -> np.ndarray:
    """``R_cam_view`` (3, 3): the smallest rotation turning the optical axis onto the ray to the object.

    The view frame is the camera turned to look straight at the object centre
    ``t_cam_obj`` (3,) [m] (its z axis along the ray, no added roll). The
    networks are trained with the object on the optical axis, where the two
    frames coincide; an object seen off-axis shows in its crop roughly as the
    view camera would see it, so a delta the network predicts is a delta in
    the view frame: ``rotate_delta(make_pose(R_cam_view), t_d, rotvec_d)``
    brings it into the camera's axes. Identity for an object on the axis.
    """
    t = np.asarray(t_cam_obj, dtype=np.float64).reshape(3)
    n = np.linalg.norm(t)
    if not n > 0:
        return np.eye(3)
    d = t / n
    z = np.array([0.0, 0.0, 1.0])
    axis = np.cross(z, d)
    s, c = np.linalg.norm(axis), float(d[2])
    if s < 1e-12:
        return np.eye(3) if c > 0 else matrix_from_rotvec(np.array([np.pi, 0.0, 0.0]))
    return matrix_from_rotvec(axis / s * np.arctan2(s, c))
