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
from rgbde.geometry.conventions import rad_from_deg, s_from_us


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
    ra, rf, rp = sinusoids(rad_from_deg(max_angular_speed_deg_s))
    R0 = Rotation.random(random_state=rng).as_matrix()
    centre = np.array([0.0, 0.0, distance_m])
    return SinusoidTrajectory(centre, ta, tf, tp, ra, rf, rp, R0)


@dataclass(frozen=True)
class InterpolatedTrajectory:
    """Poses given at key times, interpolated: linear translation, slerp rotation.

    Attributes:
        t_s: (K,) strictly increasing key times [s].
        T_cam_obj: (K, 4, 4) key poses. Outside the key times the end poses hold.
    """

    t_s: np.ndarray
    T_cam_obj: np.ndarray

    def poses(self, t_s) -> np.ndarray:
        """Poses (N, 4, 4) at times ``t_s`` (N,) [s]."""
        from scipy.spatial.transform import Slerp

        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=np.float64)), self.t_s[0], self.t_s[-1])
        slerp = Slerp(self.t_s, Rotation.from_matrix(self.T_cam_obj[:, :3, :3]))
        trans = np.stack([np.interp(t, self.t_s, self.T_cam_obj[:, k, 3]) for k in range(3)], axis=-1)
        return make_pose(slerp(t).as_matrix(), trans)

    def pose(self, t_s: float) -> np.ndarray:
        """Pose (4, 4) at time ``t_s`` [s]."""
        return self.poses(np.array([t_s]))[0]


def load_trajectory(path) -> InterpolatedTrajectory:
    """Read a trajectory file: ``.npz`` with ``t_us`` (K,) int64 and ``T_rgb_obj`` (K, 4, 4) [m].

    Raises ``InputError`` naming the file for missing keys, wrong shapes,
    non-increasing times or invalid poses.
    """
    from rgbde.errors import NUMPY_READ_ERRORS, InputError, exception_text
    from rgbde.geometry import validate_pose

    try:
        with np.load(path, allow_pickle=False) as data:
            if "t_us" not in data or "T_rgb_obj" not in data:
                raise InputError(path, f"needs arrays 't_us' and 'T_rgb_obj', found {sorted(data.files)}")
            t_us = np.asarray(data["t_us"])
            T = np.asarray(data["T_rgb_obj"], dtype=np.float64)
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError(path, "trajectory file not found") from None
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"not a readable .npz file ({exception_text(exc)})") from None
    if t_us.ndim != 1 or t_us.size < 2:
        raise InputError(path, f"'t_us' must be (K,) with K >= 2, got shape {t_us.shape}")
    if T.shape != (t_us.size, 4, 4):
        raise InputError(path, f"'T_rgb_obj' must be ({t_us.size}, 4, 4), got {T.shape}")
    if np.any(np.diff(t_us) <= 0):
        raise InputError(path, "'t_us' must be strictly increasing")
    validate_pose(T, f"{path}: T_rgb_obj")
    return InterpolatedTrajectory(s_from_us(t_us), T)


@dataclass(frozen=True)
class BurstTrajectory:
    """A smooth base trajectory plus out-and-back bursts, like a hand shaking an object.

    Each burst ``k`` adds ``a_k g_k(t)`` to the translation and ``r_k g_k(t)``
    to a rotation vector applied on the left, with ``g_k(t) = exp(-(t -
    c_k)^2 / (2 s_k^2))``: the object leaves and comes back, so it stays in
    view, and the peak speed is ``|a_k| e^{-1/2} / s_k``.

    Attributes:
        base: the slow underlying motion.
        centres_s, sigmas_s: (B,) burst centres and widths [s].
        trans_amp: (B, 3) translation amplitudes [m]; rot_amp: (B, 3) rotation amplitudes [rad].
    """

    base: SinusoidTrajectory
    centres_s: np.ndarray
    sigmas_s: np.ndarray
    trans_amp: np.ndarray
    rot_amp: np.ndarray

    def poses(self, t_s) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t_s, dtype=np.float64))
        T = self.base.poses(t)
        g = np.exp(-0.5 * ((t[:, None] - self.centres_s) / self.sigmas_s) ** 2)  # (N, B)
        T[:, :3, 3] += g @ self.trans_amp
        T[:, :3, :3] = matrix_from_rotvec(g @ self.rot_amp) @ T[:, :3, :3]
        return T

    def pose(self, t_s: float) -> np.ndarray:
        return self.poses(np.array([t_s]))[0]


#: Named motions: (base peak speed m/s, base peak angular speed deg/s, bursts per second,
#: burst peak speed range m/s, burst peak angular speed range deg/s).
MOTIONS = {
    "slow": (0.15, 45.0, 0.0, (0.0, 0.0), (0.0, 0.0)),
    "medium": (0.4, 120.0, 0.0, (0.0, 0.0), (0.0, 0.0)),
    "fast": (0.8, 240.0, 0.0, (0.0, 0.0), (0.0, 0.0)),
    # The paper's sequences: hand-held motion with bursts up to about 1 m/s and 360 deg/s.
    "paper": (0.2, 60.0, 1.2, (0.4, 1.0), (90.0, 360.0)),
}


def motion_trajectory(motion: str, seed: int, seconds: float, *, distance_m: float = 0.6):
    """The trajectory of a named motion (``MOTIONS``), deterministic by seed.

    ``slow``/``medium``/``fast`` are smooth sinusoid mixes with those peak speeds;
    ``paper`` adds bursts (Poisson, ``1.2`` per second, each 60-110 ms wide) whose
    peak speeds are drawn in 0.4-1.0 m/s and 90-360 deg/s.
    """
    from rgbde.errors import InputError

    if motion not in MOTIONS:
        raise InputError("motion", f"unknown motion {motion!r}; expected one of {sorted(MOTIONS)}")
    v, w, rate, v_burst, w_burst = MOTIONS[motion]
    base = random_trajectory(seed, distance_m=distance_m, max_speed_m_s=v, max_angular_speed_deg_s=w)
    if rate == 0:
        return base
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(2)[1])
    n = max(1, int(rng.poisson(rate * seconds)))
    centres = np.sort(rng.uniform(0.15, max(0.2, seconds - 0.15), n))
    sigmas = rng.uniform(0.06, 0.11, n)
    peak_v = rng.uniform(*v_burst, n)
    peak_w = rad_from_deg(rng.uniform(*w_burst, n))
    dirs_t = _unit_vectors(rng, n) * np.array([1.0, 1.0, 0.5])  # less motion in depth, like a hand
    dirs_t /= np.linalg.norm(dirs_t, axis=1, keepdims=True)
    dirs_r = _unit_vectors(rng, n)
    k = np.exp(0.5) * sigmas  # amplitude from peak speed: |a| = v_peak s e^{1/2}
    return BurstTrajectory(base, centres, sigmas, dirs_t * (peak_v * k)[:, None], dirs_r * (peak_w * k)[:, None])


def _unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)
