"""Tracking benchmark: median milliseconds per frame of the frame, event and cascade trackers.

Runs each tracker (shipped weights) over a short simulated fast-motion sequence
with the paper's protocol at 30 fps and reports the median wall time of a
tracker step, which includes everything a live tracker does per frame:
building the spike tensor, rendering r(P) into the crop, cropping the RGB-D
frame and the network passes (3 RGB-D iterations).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np


def bench_track(repeats: int = 1, *, seconds: float = 1.0, seed: int = 7) -> dict:
    """``{"cascade_ms", "frame_ms", "event_ms", "icp_ms", ...}`` medians per frame [ms]."""
    import torch

    from rgbde.io import load_sequence
    from rgbde.learn.weights import shipped_path
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence
    from rgbde.track.evaluate import track_sequence
    from rgbde.track.factory import tracker_factory

    out: dict = {"torch_threads": torch.get_num_threads(), "sequence_s": seconds}
    names = ["icp"]
    if shipped_path("event").exists() and shipped_path("frame").exists():
        names = ["event", "frame", "cascade", "icp"]
    else:
        out["note"] = "shipped weights missing: learned trackers not timed"
    with tempfile.TemporaryDirectory() as d:
        path = simulate_sequence(Path(d) / "bench.h5", SequenceConfig(seconds=seconds, seed=seed, motion="fast",
                                                                       rgb_scale=0.5, kinect_depth=True),
                                 progress=False)
        with load_sequence(path) as seq:
            for name in names:
                factory = tracker_factory(name)
                times = []
                for _ in range(max(1, repeats)):
                    run = track_sequence(factory(seq), seq)
                    times.append(run.step_ms[2:])  # the first steps warm up caches and JIT
                t = np.concatenate(times)
                out[f"{name}_ms"] = float(np.median(t))
                out[f"{name}_p90_ms"] = float(np.percentile(t, 90))
                out[f"{name}_failures_30fps"] = int(run.failures)
    return out
