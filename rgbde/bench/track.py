"""Tracking benchmark: median milliseconds per frame of the trackers, and of each stage of the cascade.

A short simulated fast-motion sequence (640 x 360 RGB, the DAVIS346, Kinect
depth noise) is read into memory first, so the timings are the tracker's own
work per frame, as with a live camera: building the spike tensor of the last
33 ms, rendering r(P) into the crop, cropping the RGB-D frame and the network
passes (1 event net, 3 RGB-D iterations). Reading the frame from the file is
reported apart (``io_ms``).

Every learned tracker is timed on the fast path (ONNX Runtime, the default:
``cascade_ms``, ``frame_ms``, ``event_ms``) and on the reference path (eager
PyTorch: ``cascade_torch_ms``, ...), with its failures under the paper's
protocol at 30 fps on the same frames and the largest pose difference between
the paths with a reset to ground truth before every frame. ICP is the peer;
``cascade-dual`` (the RGB-D net also refines the previous pose; the depth
check picks) and ``frame+icp`` and ``cascade+icp`` (the learned step, then a
checked ICP correction) are timed on the fast path (``cascade_dual_ms``,
``frame_icp_ms``, ``cascade_icp_ms``, with the share of frames whose
correction was kept, ``..._accepted``).

Live (``rgbde track --live``, docs/live.md): ``live_cascade_ms`` is the
median step of the live cascade (``cascade-live``: the event net's single
view, 2 RGB-D iterations and a third where the second still moved the pose)
through the streaming tracker with ``--protocol continuous`` (every frame, as
fast as it goes),
``live_reference_cascade_ms`` the same for the reference cascade, and
``live_latency_p90_ms`` the 90th percentile of arrival -> pose when the same
sequence is replayed at its recorded rate (a producer thread, newest frame
first, overtaken frames dropped: ``live_dropped``). ``live_levers`` times the
cheaper live configurations the same way, with their failures at 30 fps:
the event net without test-time view averaging (one pass instead of the
file's), 2 or 1 RGB-D iterations after the event net's guess, and the live configuration (``live``).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from rgbde.bench.timing import median_ms
from rgbde.geometry.conventions import mm_from_m, ms_from_s
from rgbde.track.factory import LIVE_EARLY_EXIT, LIVE_EVENT_TEST_TIME, LIVE_RGBD_ITERATIONS


class _InMemory:
    """A sequence's frames and event windows held in memory (the bench times trackers, not disk)."""

    def __init__(self, seq):
        t0 = time.perf_counter()
        self.frames = [tuple(np.asarray(a) for a in seq.frame(i)) for i in range(seq.num_frames)]
        self.io_ms = float(ms_from_s((time.perf_counter() - t0) / max(1, seq.num_frames)))
        self.rgb_camera, self.event_camera, self.T_event_rgb = seq.rgb_camera, seq.event_camera, seq.T_event_rgb
        self.T_rgb_obj, self.frame_t_us, self.num_frames = seq.T_rgb_obj, seq.frame_t_us, seq.num_frames
        self.events = seq.events_between(int(seq.frame_t_us[0]) - 40_000, int(seq.frame_t_us[-1]) + 1)

    def frame(self, i):
        return self.frames[i]

    def events_between(self, t0_us, t1_us):
        lo, hi = np.searchsorted(self.events["t"], [t0_us, t1_us], side="left")
        return self.events[lo:hi]


def _stage_times(mem, repeats: int, backend: str) -> dict:
    """Per-stage medians of one cascade step at the ground-truth poses [ms]."""
    from rgbde.geometry import compose, crop_resize
    from rgbde.learn.frame_samples import prior_window, render_input, to_network_input
    from rgbde.track.predictors import load_event_predictor, load_frame_predictor

    ev = load_event_predictor(None, mem.event_camera, backend=backend)
    fr = load_frame_predictor(None, mem.rgb_camera, backend=backend)
    ks = np.linspace(1, mem.num_frames - 1, num=min(repeats, mem.num_frames - 1)).astype(int)
    obs = []
    for k in ks:
        t1 = int(mem.frame_t_us[k])
        obs.append((mem.events_between(t1 - ev.window_us, t1), t1, mem.T_rgb_obj[k], *mem.frame(k)))
    T_ev = [compose(mem.T_event_rgb, o[2]) for o in obs]
    x_ev = [ev.network_input(o[0], o[1] - ev.window_us, o[1], T) for o, T in zip(obs, T_ev)]
    out = {"events_per_window": float(np.median([len(o[0]) for o in obs]))}
    out["spike_tensor_ms"] = median_ms(lambda: [ev.network_input(o[0], o[1] - ev.window_us, o[1], T)
                                                 for o, T in zip(obs, T_ev)], 3) / len(obs)
    out["event_net_ms"] = median_ms(lambda: [ev.net(x[None]) for x in x_ev], 3) / len(obs)
    out["render_ms"] = median_ms(lambda: [render_input(fr.ctx, fr.camera, o[2], fr.size) for o in obs], 3) / len(obs)

    def crop_all():
        for o in obs:
            w = prior_window(fr.camera, o[2], fr.ctx)
            to_network_input(crop_resize(o[3], w, fr.size, interpolation="linear"),
                             crop_resize(o[4], w, fr.size, interpolation="nearest"), float(o[2][2, 3]))

    out["crop_ms"] = median_ms(crop_all, 3) / len(obs)
    a = np.zeros((1, 4, fr.size, fr.size), np.float32)
    out["frame_net_ms"] = median_ms(lambda: [fr.net(a, a) for _ in obs], 3) / len(obs)
    out["cascade_sum_ms"] = (out["spike_tensor_ms"] + out["event_net_ms"]
                             + 3 * (out["render_ms"] + out["crop_ms"] + out["frame_net_ms"]))
    return out


def bench_track(repeats: int = 1, *, seconds: float = 1.0, seed: int = 7, backends=("onnx", "torch")) -> dict:
    """``{"cascade_ms", "frame_ms", "event_ms", "icp_ms", ...}`` medians per frame [ms]."""
    from rgbde.io import load_sequence
    from rgbde.learn.weights import shipped_path
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence
    from rgbde.track.backends import default_threads
    from rgbde.track.evaluate import track_sequence
    from rgbde.track.factory import tracker_factory
    from rgbde.track.stream import peak_rss_mb

    out: dict = {"threads": default_threads(), "sequence_s": seconds}
    learned = shipped_path("event").exists() and shipped_path("frame").exists()
    if not learned:
        out["note"] = "shipped weights missing: learned trackers not timed"
    with tempfile.TemporaryDirectory() as d:
        path = simulate_sequence(Path(d) / "bench.h5", SequenceConfig(seconds=seconds, seed=seed, motion="fast",
                                                                       rgb_scale=0.5, kinect_depth=True),
                                 progress=False)
        with load_sequence(path) as seq:
            mem = _InMemory(seq)
    out["frames"] = mem.num_frames
    out["io_ms"] = mem.io_ms
    runs = {}
    jobs = [("icp", "onnx")]
    if learned:
        jobs = ([(n, b) for b in backends for n in ("event", "frame", "cascade")] + jobs
                + [(n, "onnx") for n in ("cascade-dual", "frame+icp", "cascade+icp")])
    for name, backend in jobs:
        key = name.replace("+", "_").replace("-", "_")
        key = key if backend == "onnx" or name == "icp" else f"{key}_{backend}"
        factory = tracker_factory(name, backend=backend)
        times = []
        for _ in range(max(1, repeats)):
            tracker = factory(mem)
            run = track_sequence(tracker, mem)
            times.append(run.step_ms[2:])  # the first steps warm up caches
        t = np.concatenate(times)
        out[f"{key}_ms"] = float(np.median(t))
        out[f"{key}_p90_ms"] = float(np.percentile(t, 90))
        out[f"{key}_failures_30fps"] = int(run.failures)
        if hasattr(tracker, "reasons"):  # an ICP-refined tracker: how often its correction was kept
            out[f"{key}_accepted"] = tracker.reasons["accepted"] / max(1, sum(tracker.reasons.values()))
        if name in ("event", "frame", "cascade"):
            runs[(name, backend)] = track_sequence(factory(mem), mem, reset_every_frame=True)
    if learned and len(backends) > 1:
        for name in ("event", "frame", "cascade"):
            a, b = runs[(name, backends[0])], runs[(name, backends[1])]
            dt = np.linalg.norm(a.T_est[:, :3, 3] - b.T_est[:, :3, 3], axis=1)
            out[f"{name}_path_max_diff_mm"] = float(mm_from_m(dt.max()))
        out["stages"] = {b: _stage_times(mem, 10, b) for b in backends}
    if learned:
        out.update(_live_times(mem))
    out["peak_rss_mb"] = peak_rss_mb()
    return out


def _live_times(mem) -> dict:
    """``live_cascade_ms``, ``live_latency_p90_ms``, ``live_dropped`` and ``live_levers`` (module docstring)."""
    from rgbde.track.evaluate import track_sequence
    from rgbde.track.learned import CascadeTracker
    from rgbde.track.predictors import load_event_predictor, load_frame_predictor
    from rgbde.track.stream import replay

    def cascade(test_time=None, iterations=3, early_exit=None):
        return CascadeTracker(load_event_predictor(None, mem.event_camera, test_time=test_time),
                              load_frame_predictor(None, mem.rgb_camera), mem.rgb_camera, mem.T_event_rgb,
                              iterations=iterations, early_exit=early_exit)

    def step_ms(tracker) -> float:
        return float(np.median(replay(tracker, mem, continuous=True).latency_ms[2:]))

    live = {"test_time": LIVE_EVENT_TEST_TIME, "iterations": LIVE_RGBD_ITERATIONS, "early_exit": LIVE_EARLY_EXIT}
    out = {"live_cascade_ms": step_ms(cascade(**live)), "live_reference_cascade_ms": step_ms(cascade())}
    rt = replay(cascade(**live), mem, realtime=True, continuous=True)
    out["live_latency_p90_ms"] = float(np.percentile(rt.latency_ms[1:], 90)) if len(rt.latency_ms) > 1 else None
    out["live_dropped"] = len(rt.dropped)
    levers = {}
    for name, kwargs in (("reference", {}), ("single_view_event_net", {"test_time": "none"}),
                         ("rgbd_iterations_2", {"iterations": 2}), ("rgbd_iterations_1", {"iterations": 1}),
                         ("single_view_and_iterations_2", {"test_time": "none", "iterations": 2}),
                         ("live", live)):
        levers[name] = {"ms": step_ms(cascade(**kwargs)), "failures_30fps": int(track_sequence(cascade(**kwargs),
                                                                                                 mem).failures)}
    out["live_levers"] = levers
    return out
