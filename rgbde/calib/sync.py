"""Temporal synchronisation of the RGB-D camera and the event camera.

The paper (section 3.3): the Kinect (master) emits sync pulses at its frame
rate, a variable number of them before its first RGB-D frame; the DAVIS starts
on the first pulse, so the offset in frames is

    delta = floor(t0_rgbd * fps)

with ``t0_rgbd`` the first frame's timestamp (Kinect clock, from its first
pulse), and frames pair as ``(RGBD_i, E_{i + delta})``, where ``E_k`` holds the
events between pulses k and k + 1.

Beyond the paper, ``estimate_offset`` finds ``delta`` from the data alone: the
event rate per pulse interval rises and falls with the motion in the scene, and
so does the energy of the difference between consecutive RGB-D frames; the
offset is the shift that correlates them best. ``synchronise`` does both and
says whether they agree.

Times are integer microseconds (``docs/conventions.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import US_PER_S


def paper_offset(t0_rgbd_us: int, fps: float) -> int:
    """``floor(t0 * fps)`` in exact arithmetic (t0 in integer microseconds).

    Example:
        >>> paper_offset(233_400, 30)   # first frame 233.4 ms after the first pulse
        7
    """
    t0 = int(t0_rgbd_us)
    if t0 < 0:
        raise InputError("t0", f"the first RGB-D timestamp must be >= 0 us, got {t0}")
    f = Fraction(str(fps)) if not isinstance(fps, Fraction) else fps
    if f <= 0:
        raise InputError("--fps", f"frame rate must be positive, got {fps}")
    return int((t0 * f) // US_PER_S)


def pair_frames(n_rgbd: int, n_event_windows: int, delta: int) -> np.ndarray:
    """(M, 2) int pairs ``(i, i + delta)`` with both indices valid."""
    i = np.arange(int(n_rgbd))
    j = i + int(delta)
    ok = (j >= 0) & (j < int(n_event_windows))
    return np.stack([i[ok], j[ok]], axis=1)


def frame_difference_energy(frames: np.ndarray) -> np.ndarray:
    """(N - 1,) mean absolute grey-level difference between consecutive frames (N, H, W[, C])."""
    f = np.asarray(frames)
    if f.ndim not in (3, 4) or f.shape[0] < 2:
        raise InputError("frames", f"expected (N >= 2, H, W[, C]) frames, got shape {f.shape}")
    out = np.empty(f.shape[0] - 1)
    for i in range(f.shape[0] - 1):  # frame by frame: no (N, H, W) float copy
        out[i] = np.mean(np.abs(f[i + 1].astype(np.float32) - f[i].astype(np.float32)))
    return out


def window_event_counts(events_t_us: np.ndarray, window_start_us: np.ndarray) -> np.ndarray:
    """(K,) number of events in ``[start_k, start_{k+1})``; the last window is as
    long as the median window."""
    t = np.asarray(events_t_us, dtype=np.int64)
    s = np.asarray(window_start_us, dtype=np.int64)
    if s.ndim != 1 or s.size < 2 or np.any(np.diff(s) <= 0):
        raise InputError("window starts", "need at least 2 increasing window start times [us]")
    edges = np.append(s, s[-1] + int(np.median(np.diff(s))))
    return np.diff(np.searchsorted(np.sort(t), edges, side="left"))


def default_window_starts(fps: float, n_windows: int, t0_us: int = 0) -> np.ndarray:
    """Pulse times ``t0 + k / fps`` [us] for k = 0 .. n_windows - 1 (the DAVIS clock)."""
    k = np.arange(int(n_windows))
    return int(t0_us) + np.rint(k * (US_PER_S / float(fps))).astype(np.int64)


@dataclass(frozen=True)
class OffsetEstimate:
    """Result of ``estimate_offset``: the best offset and the correlation of every candidate."""

    delta: int
    correlation: float
    candidates: np.ndarray  # (C,) offsets tried
    correlations: np.ndarray  # (C,) Pearson correlation (NaN: too little overlap)
    runner_up: int | None
    margin: float  # best minus second best correlation

    def to_dict(self) -> dict:
        return {"delta": self.delta, "correlation": self.correlation, "runner_up": self.runner_up,
                "margin": self.margin, "candidates": [int(c) for c in self.candidates],
                "correlations": [None if not np.isfinite(c) else float(c) for c in self.correlations]}


def estimate_offset(frame_energy: np.ndarray, window_counts: np.ndarray, *, max_offset: int | None = None,
                    min_offset: int = 0, min_overlap: int | None = None) -> OffsetEstimate:
    """Offset ``delta`` maximising the correlation of ``frame_energy[i]`` (motion between
    RGB-D frames i and i + 1) with ``window_counts[i + delta]`` (events in that interval).

    Each candidate must overlap at least ``min_overlap`` frame intervals (default:
    half of them, and 10), so that a short overlap cannot correlate by chance.
    """
    e = np.asarray(frame_energy, dtype=np.float64)
    c = np.asarray(window_counts, dtype=np.float64)
    if min_overlap is None:
        min_overlap = max(10, len(e) // 2)
    hi = len(c) - min_overlap if max_offset is None else int(max_offset)
    cands = np.arange(int(min_offset), max(int(min_offset), hi) + 1)
    corr = np.full(len(cands), np.nan)
    for n, d in enumerate(cands):
        m = min(len(e), len(c) - d)
        if m < min_overlap:
            continue
        a, b = e[:m], c[d:d + m]
        if a.std() == 0 or b.std() == 0:
            continue
        corr[n] = float(np.corrcoef(a, b)[0, 1])
    if not np.any(np.isfinite(corr)):
        raise InputError("sync", f"no offset in {int(min_offset)}..{hi} leaves {min_overlap} frames of overlap with "
                                 "motion in both streams; record a moving target")
    order = np.argsort(np.where(np.isfinite(corr), -corr, np.inf))
    best = int(order[0])
    second = int(order[1]) if len(order) > 1 and np.isfinite(corr[order[1]]) else None
    margin = float(corr[best] - corr[second]) if second is not None else float("nan")
    return OffsetEstimate(int(cands[best]), float(corr[best]), cands, corr,
                          None if second is None else int(cands[second]), margin)


@dataclass(frozen=True)
class SyncResult:
    """The paper's offset, the one estimated from the data, and the frame pairs."""

    paper_delta: int
    estimate: OffsetEstimate | None
    pairs: np.ndarray  # (M, 2) (rgbd index, event window index) with the paper's delta
    fps: float
    t0_rgbd_us: int

    @property
    def agree(self) -> bool | None:
        return None if self.estimate is None else self.estimate.delta == self.paper_delta

    def to_dict(self) -> dict:
        d = {"fps": self.fps, "t0_rgbd_us": self.t0_rgbd_us, "paper_delta": self.paper_delta,
             "pairs_first": self.pairs[:3].tolist(), "n_pairs": int(len(self.pairs))}
        if self.estimate is not None:
            d["estimated"] = self.estimate.to_dict()
            d["agree"] = self.agree
        return d


def synchronise(frame_t_us: np.ndarray, fps: float, *, frames: np.ndarray | None = None,
                events_t_us: np.ndarray | None = None, window_start_us: np.ndarray | None = None,
                max_offset: int | None = None) -> SyncResult:
    """The paper's pairing from the first frame's timestamp, checked against the data
    when frames and events are given (``window_start_us`` defaults to pulses at
    ``k / fps`` from 0 on the DAVIS clock, covering the events)."""
    ts = np.asarray(frame_t_us, dtype=np.int64)
    if ts.ndim != 1 or ts.size == 0:
        raise InputError("timestamps", "need a 1-D array of RGB-D frame timestamps [us]")
    delta = paper_offset(int(ts[0]), fps)
    estimate = None
    n_windows = None
    if events_t_us is not None:
        t_ev = np.asarray(events_t_us, dtype=np.int64)
        if window_start_us is None:
            last = int(t_ev.max()) if t_ev.size else 0
            window_start_us = default_window_starts(fps, int(last * float(fps) // US_PER_S) + 1)
        counts = window_event_counts(t_ev, window_start_us)
        n_windows = len(counts)
        if frames is not None:
            if len(frames) != len(ts):
                raise InputError("frames", f"{len(frames)} frames for {len(ts)} timestamps")
            estimate = estimate_offset(frame_difference_energy(frames), counts, max_offset=max_offset)
    pairs = pair_frames(len(ts), n_windows if n_windows is not None else len(ts) + delta, delta)
    return SyncResult(delta, estimate, pairs, float(fps), int(ts[0]))


__all__ = [
    "OffsetEstimate",
    "SyncResult",
    "default_window_starts",
    "estimate_offset",
    "frame_difference_energy",
    "pair_frames",
    "paper_offset",
    "synchronise",
    "window_event_counts",
]
