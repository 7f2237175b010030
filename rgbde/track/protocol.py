"""The paper's evaluation protocol (RGB-D-E, section 5) and the authors' released variant.

Frames and events pair like this (``pairing``): a sequence recorded at 30 fps
is evaluated at 30, 15 and 10 fps by keeping every 1st, 2nd or 3rd frame; the
tracker steps once per kept frame ``i`` at time ``t_i`` and sees the events of
the 33 ms *before* that frame, ``[t_i - 33_333 us, t_i)``, whatever the frame
rate (the event net was trained on 33 ms windows). The released evaluation
script instead took ``[t_i, t_{i+1})`` of consecutive frames: ``--protocol
released`` reproduces it. Beyond the paper, ``--protocol continuous`` gives the
trackers every event since the previous kept frame, ``[t_{i-1}, t_i)``, as a
running event camera would: at 15 or 10 fps that is 67 or 100 ms, which the
event-based trackers step through in consecutive 33 ms pieces
(``rgbde.track.learned.event_pieces``; at most three, longer ones at lower
rates), so the motion between frames is not left to the RGB-D net alone.
The failure thresholds are the paper's.

Failures (paper): after each step, a translation error above 3 cm or a
rotation error above 20 deg counts as one failure and the tracker is reset to
the ground truth of that frame. The released script's variant: a 0.3 m
translation threshold and a reset only after 7 consecutive failing frames
(each of those frames counts as a failure; the count restarts after a reset).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import rotation_error_deg, translation_error_m
from rgbde.geometry.conventions import ms_from_s

WINDOW_US = 33_333
PROTOCOLS = ("paper", "released", "continuous")


@dataclass(frozen=True)
class Protocol:
    """How failures are counted. Units: metres, degrees, frames."""

    name: str = "paper"
    max_translation_m: float = 0.03
    max_rotation_deg: float = 20.0
    consecutive_failures_to_reset: int = 1
    event_window: str = "before"  # "before": [t_i - 33 ms, t_i); "between": [t_i, t_{i+1});
    # "since_previous": [t_{i-1}, t_i) (every event since the previous kept frame)

    @classmethod
    def named(cls, name: str) -> "Protocol":
        """``"paper"`` (the default), ``"released"`` (the authors' evaluation script) or
        ``"continuous"`` (the paper's thresholds, every event since the previous kept frame)."""
        if name == "paper":
            return cls()
        if name == "released":
            return cls(name="released", max_translation_m=0.3, consecutive_failures_to_reset=7,
                       event_window="between")
        if name == "continuous":
            return cls(name="continuous", event_window="since_previous")
        raise InputError("protocol", f"unknown protocol {name!r}; expected one of {', '.join(PROTOCOLS)}")


def kept_frames(num_frames: int, source_fps: float, fps: float) -> np.ndarray:
    """Indices of the frames kept when down-sampling ``source_fps`` to ``fps`` (every k-th, from 0)."""
    ratio = source_fps / fps
    stride = int(round(ratio))
    if stride < 1 or abs(ratio - stride) > 1e-6:
        raise InputError("fps", f"{fps} Hz does not divide the sequence's {source_fps} Hz into whole frames")
    return np.arange(0, num_frames, stride)


def event_windows(frame_t_us: np.ndarray, kept: np.ndarray, protocol: Protocol = Protocol(),
                  window_us: int = WINDOW_US) -> np.ndarray:
    """(K, 2) int64 half-open event windows ``[t0, t1)`` for the kept frames.

    ``"before"``: ``[t_i - window_us, t_i)``. ``"between"``: ``[t_i, t_next)`` with
    ``t_next`` the next kept frame (the last frame gets ``window_us``).
    ``"since_previous"``: ``[t_prev, t_i)`` with ``t_prev`` the previous kept
    frame (the first frame, where tracking starts from the truth, gets ``window_us``).
    """
    t = np.asarray(frame_t_us, dtype=np.int64)[kept]
    if protocol.event_window == "before":
        return np.stack([t - window_us, t], axis=1)
    if protocol.event_window == "since_previous":
        prev = np.insert(t[:-1], 0, t[0] - window_us) if len(t) else t
        return np.stack([prev, t], axis=1)
    if protocol.event_window != "between":
        raise InputError("protocol", f"unknown event window {protocol.event_window!r}")
    nxt = np.append(t[1:], t[-1] + window_us)
    return np.stack([t, nxt], axis=1)


@dataclass
class TrackingRun:
    """The outcome of one tracker on one sequence at one frame rate."""

    fps: float
    kept: np.ndarray  # (K,) frame indices
    T_est: np.ndarray  # (K, 4, 4) estimates after each step (before any reset)
    trans_err_m: np.ndarray  # (K,)
    rot_err_deg: np.ndarray  # (K,)
    failed: np.ndarray  # (K,) bool: this frame counted as a failure
    reset: np.ndarray  # (K,) bool: the tracker was reset to ground truth after this frame
    step_ms: np.ndarray = field(default_factory=lambda: np.zeros(0))  # (K,) wall time per step

    @property
    def failures(self) -> int:
        return int(self.failed.sum())


def run_protocol(step: Callable[[int, int, np.ndarray], np.ndarray], reset: Callable[[np.ndarray], None],
                 T_gt: np.ndarray, kept: np.ndarray, *, protocol: Protocol = Protocol(), fps: float = 30.0,
                 reset_every_frame: bool = False, clock: Callable[[], float] | None = None) -> TrackingRun:
    """Run a tracker over the kept frames and count failures with resets to ground truth.

    Args:
        step: ``step(k, frame_index, T_prev_estimate) -> T_est`` for the k-th kept frame.
        reset: ``reset(T_gt)`` puts the tracker at a ground-truth pose.
        T_gt: (N, 4, 4) ground truth ``T_rgb_obj`` of every frame of the sequence.
        kept: (K,) frame indices to evaluate, in order; the tracker starts at the
            ground truth of ``kept[0]`` and steps from ``kept[1]`` on.
        reset_every_frame: reset to ground truth before every step (the paper's
            per-frame errors vs speed, Fig. 4); failures are still counted.
    """
    T_gt = np.asarray(T_gt, dtype=np.float64)
    kept = np.asarray(kept)
    K = len(kept)
    T_est = np.zeros((K, 4, 4))
    te = np.zeros(K)
    re = np.zeros(K)
    failed = np.zeros(K, bool)
    was_reset = np.zeros(K, bool)
    ms = np.zeros(K)
    T_est[0] = T_gt[kept[0]]
    reset(T_gt[kept[0]])
    prev = T_gt[kept[0]]
    streak = 0
    for k in range(1, K):
        i = int(kept[k])
        if reset_every_frame:
            prev = T_gt[int(kept[k - 1])]
            reset(prev)
        t0 = clock() if clock else 0.0
        est = np.asarray(step(k, i, prev), dtype=np.float64)
        ms[k] = float(ms_from_s(clock() - t0)) if clock else 0.0
        T_est[k] = est
        te[k] = translation_error_m(est, T_gt[i])
        re[k] = rotation_error_deg(est, T_gt[i])
        bad = bool(te[k] > protocol.max_translation_m or re[k] > protocol.max_rotation_deg
                   or not np.all(np.isfinite(est)))
        failed[k] = bad
        streak = streak + 1 if bad else 0
        if streak >= protocol.consecutive_failures_to_reset:
            reset(T_gt[i])
            prev = T_gt[i]
            was_reset[k] = True
            streak = 0
        else:
            prev = est
    return TrackingRun(fps, kept, T_est, te, re, failed, was_reset, ms)
