"""Run trackers over sequences with the paper's protocol; collect failures and errors.

``evaluate_sequences`` is the library form of ``rgbde evaluate``: for every
sequence, tracker and frame rate it runs ``rgbde.track.protocol.run_protocol``
(failures with resets), and once per tracker at the sequence's own rate with a
reset to ground truth before every frame (per-frame errors vs speed, the
paper's Fig. 4).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from tqdm import tqdm

from rgbde.errors import InputError
from rgbde.geometry import delta_between
from rgbde.geometry.conventions import US_PER_S, deg_from_rad, mm_from_m
from rgbde.track.base import Observation
from rgbde.track.protocol import Protocol, TrackingRun, event_windows, kept_frames, run_protocol

TrackerFactory = Callable[[object], object]  # sequence -> tracker

#: The issue's / paper's "fast" frames: more than this true translation since the previous frame [mm].
FAST_MM_PER_FRAME = 20.0


@dataclass
class SequenceResult:
    """Everything measured on one sequence."""

    name: str
    num_frames: int
    runs: dict = field(default_factory=dict)  # runs[tracker][fps] -> TrackingRun
    per_frame: dict = field(default_factory=dict)  # per_frame[tracker] -> TrackingRun (reset every frame)
    speed_mm_per_frame: np.ndarray | None = None  # (N,) translation of the truth since the previous frame
    speed_deg_per_frame: np.ndarray | None = None


def source_fps(seq) -> float:
    """The sequence's frame rate [Hz] from its timestamps (median interval)."""
    t = np.asarray(seq.frame_t_us, dtype=np.float64)
    if len(t) < 2:
        raise InputError("sequence", "needs at least two frames to track")
    return float(np.round(US_PER_S / np.median(np.diff(t)), 3))


def make_step(tracker, seq, windows: np.ndarray, kept: np.ndarray, *, before_step=None):
    """The protocol's ``step`` for a tracker on a sequence: builds each frame's observation."""

    def step(k: int, i: int, prev: np.ndarray) -> np.ndarray:
        rgb, depth = seq.frame(i)
        t0, t1 = int(windows[k, 0]), int(windows[k, 1])
        obs = Observation(np.asarray(rgb), np.asarray(depth), seq.events_between(t0, t1), t0, t1, i)
        if before_step is not None:
            before_step(i)
        return tracker.step(obs)

    return step


def track_sequence(tracker, seq, *, fps: float | None = None, protocol: Protocol = Protocol(),
                   reset_every_frame: bool = False, before_step=None) -> TrackingRun:
    """Run one tracker over one sequence at ``fps`` (default: the sequence's rate)."""
    if seq.T_rgb_obj is None:
        raise InputError("sequence", "has no ground-truth poses; evaluation needs them")
    src = source_fps(seq)
    kept = kept_frames(seq.num_frames, src, src if fps is None else fps)
    windows = event_windows(seq.frame_t_us, kept, protocol)
    step = make_step(tracker, seq, windows, kept, before_step=before_step)
    return run_protocol(step, tracker.reset, seq.T_rgb_obj, kept, protocol=protocol,
                        fps=src if fps is None else fps, reset_every_frame=reset_every_frame,
                        clock=time.perf_counter)


def evaluate_sequences(sequences: dict, factories: dict[str, TrackerFactory], fps_list=(30, 15, 10), *,
                       protocol: Protocol = Protocol(), per_frame: bool = True,
                       progress: bool = True) -> list[SequenceResult]:
    """Evaluate trackers on sequences.

    Args:
        sequences: name -> loaded ``rgbde.io.Sequence``.
        factories: tracker name -> ``factory(seq)`` building a fresh tracker for a sequence.
        fps_list: frame rates to evaluate at (down-sampling the sequence's frames).
    """
    results = []
    jobs = [(n, t, f) for n in sequences for t in factories for f in fps_list]
    bar = tqdm(total=len(jobs) + (len(sequences) * len(factories) if per_frame else 0), desc="evaluating",
               unit="run", disable=not progress)
    for name, seq in sequences.items():
        res = SequenceResult(name, seq.num_frames)
        t_d, r_d = delta_between(seq.T_rgb_obj[:-1], seq.T_rgb_obj[1:])
        res.speed_mm_per_frame = np.concatenate([[0.0], mm_from_m(np.linalg.norm(t_d, axis=1))])
        res.speed_deg_per_frame = np.concatenate([[0.0], deg_from_rad(np.linalg.norm(r_d, axis=1))])
        for tname, factory in factories.items():
            res.runs[tname] = {}
            for fps in fps_list:
                bar.set_postfix_str(f"{name} {tname} {fps} fps")
                tracker = factory(seq)
                res.runs[tname][fps] = track_sequence(tracker, seq, fps=fps, protocol=protocol,
                                                      before_step=getattr(tracker, "before_step", None))
                bar.update()
            if per_frame:
                tracker = factory(seq)
                res.per_frame[tname] = track_sequence(tracker, seq, protocol=protocol, reset_every_frame=True,
                                                      before_step=getattr(tracker, "before_step", None))
                bar.update()
        results.append(res)
    bar.close()
    return results


def summarise(results: list[SequenceResult]) -> dict:
    """JSON-able summary: ``failures[tracker][fps]``, ``frames[fps]``, mean errors, step times."""
    trackers = list(results[0].runs) if results else []
    fps_list = list(results[0].runs[trackers[0]]) if trackers else []
    out = {"sequences": [r.name for r in results], "frames": {}, "failures": {}, "mean_trans_err_mm": {},
           "mean_rot_err_deg": {}, "median_step_ms": {}, "per_sequence": {}}
    for fps in fps_list:
        out["frames"][str(fps)] = int(sum(len(r.runs[trackers[0]][fps].kept) - 1 for r in results))
    for t in trackers:
        out["failures"][t] = {}
        out["mean_trans_err_mm"][t] = {}
        out["mean_rot_err_deg"][t] = {}
        out["median_step_ms"][t] = {}
        for fps in fps_list:
            runs = [r.runs[t][fps] for r in results]
            out["failures"][t][str(fps)] = int(sum(run.failures for run in runs))
            te = np.concatenate([run.trans_err_m[1:] for run in runs])
            re = np.concatenate([run.rot_err_deg[1:] for run in runs])
            ms = np.concatenate([run.step_ms[1:] for run in runs])
            out["mean_trans_err_mm"][t][str(fps)] = float(mm_from_m(te.mean())) if te.size else None
            out["mean_rot_err_deg"][t][str(fps)] = float(re.mean()) if re.size else None
            out["median_step_ms"][t][str(fps)] = float(np.median(ms)) if ms.size else None
    for r in results:
        out["per_sequence"][r.name] = {t: {str(f): r.runs[t][f].failures for f in fps_list} for t in trackers}
    out["per_frame_errors"] = per_frame_errors(results)
    return out


def per_frame_errors(results: list[SequenceResult], fast_mm: float = FAST_MM_PER_FRAME) -> dict:
    """Mean per-frame errors (reset every frame) below and above ``fast_mm`` of true motion per frame.

    ``{tracker: {"slow"|"fast": {"frames", "trans_err_mm", "rot_err_deg"}}}`` (means; None without frames).
    """
    out: dict = {}
    trackers = list(results[0].per_frame) if results else []
    for t in trackers:
        speed = np.concatenate([r.speed_mm_per_frame[r.per_frame[t].kept[1:]] for r in results])
        te = mm_from_m(np.concatenate([r.per_frame[t].trans_err_m[1:] for r in results]))
        re = np.concatenate([r.per_frame[t].rot_err_deg[1:] for r in results])
        out[t] = {}
        for name, sel in (("slow", speed < fast_mm), ("fast", speed >= fast_mm)):
            n = int(sel.sum())
            out[t][name] = {"frames": n, "trans_err_mm": float(te[sel].mean()) if n else None,
                            "rot_err_deg": float(re[sel].mean()) if n else None}
    return out


def failure_table(summary: dict) -> str:
    """The paper's Table 1 as text: failures per tracker and frame rate."""
    fps_list = list(summary["frames"])
    lines = ["| method | " + " | ".join(f"{f} fps" for f in fps_list) + " |",
             "|---|" + "---|" * len(fps_list),
             "| frames | " + " | ".join(str(summary["frames"][f]) for f in fps_list) + " |"]
    for t, row in summary["failures"].items():
        lines.append(f"| {t} | " + " | ".join(str(row[f]) for f in fps_list) + " |")
    return "\n".join(lines)
