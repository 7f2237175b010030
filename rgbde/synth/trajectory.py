"""Smooth random object trajectories in front of a camera, with known velocity.

A trajectory is a sum of sinusoids per axis for the translation and for a
rotation vector applied on top of a random initial orientation; it is smooth
(C-infinity), deterministic by seed, and cheap to evaluate at any time, which
the event simulator's adaptive sampling needs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from rgbde.geometry import make_pose, matrix_from_rotvec


@dataclass(frozen=True)
class SinusoidTrajectory:
    """``T_cam_obj(t)`` = translation ``centre + sum_k a_k sin(2 pi f_k t + phi_k)``, rotation likewise.

    Attributes (all float64):
        centre: (3,) mean object position in the camera frame [m].
        trans_amp, trans_freq, trans_phase: (K, 3) amplitudes [m], frequencies [Hz], phases [rad].
        rot_amp, rot_freq, rot_phase: (K, 3) amplitudes [rad], frequencies [Hz], phases [rad].
        R0: (3, 3) initial orientation of the object in the camera frame.
    """

    centre: np.ndarray
    trans_amp: np.ndarray
    trans_freq: np.ndarray
    trans_phase: np.ndarray
    rot_amp: np.ndarray
    rot_freq: np.ndarray
    rot_phase: np.ndarray
    R0: np.ndarray

    def poses(self, t_s) -> np.ndarray:
        """Poses ``T_cam_obj`` (N, 4, 4) at times ``t_s`` (N,) [s]."""
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))[:, None, None]
        trans = self.centre + (self.trans_amp * np.sin(2 * np.pi * self.trans_freq * t + self.trans_phase)).sum(1)
        rotvec = (self.rot_amp * np.sin(2 * np.pi * self.rot_freq * t + self.rot_phase)).sum(1)
        R = matrix_from_rotvec(rotvec) @ self.R0
        return make_pose(R, trans)

    def pose(self, t_s: float) -> np.ndarray:
        """Pose ``T_cam_obj`` (4, 4) at time ``t_s`` [s]."""
        return self.poses(np.array([t_s]))[0]


def random_trajectory(
    seed: int,
    *,
    distance_m: float = 0.6,
    max_speed_m_s: float = 0.3,
    max_angular_speed_deg_s: float = 90.0,
    components: int = 3,
) -> SinusoidTrajectory:
    """A random smooth trajectory around ``(0, 0, distance_m)`` in the camera frame.

    Frequencies are drawn in [0.2, 1.0] Hz and amplitudes scaled so that the
    peak speed bound ``sum_k 2 pi f_k a_k`` of each axis is ``max_speed_m_s /
    sqrt(3)`` (so the speed never exceeds ``max_speed_m_s``), likewise for the
    rotation (an upper bound on the angular speed for small rotations).
    """
    rng = np.random.default_rng(seed)

    def sinusoids(peak_rate: float):
        freq = rng.uniform(0.2, 1.0, size=(components, 3))
        weights = rng.uniform(0.3, 1.0, size=(components, 3))
        rate = (2 * np.pi * freq * weights).sum(0)  # peak rate per unit amplitude
        amp = weights * (peak_rate / np.sqrt(3) / rate)
        phase = rng.uniform(0, 2 * np.pi, size=(components, 3))
        return amp, freq, phase

    ta, tf, tp = sinusoids(max_speed_m_s)
    ra, rf, rp = sinusoids(np.deg2rad(max_angular_speed_deg_s))
    R0 = Rotation.random(random_state=rng).as_matrix()
    centre = np.array([0.0, 0.0, distance_m])
    return SinusoidTrajectory(centre, ta, tf, tp, ra, rf, rp, R0)
