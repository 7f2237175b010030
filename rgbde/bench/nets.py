"""Network timings at batch 1: eager PyTorch (the reference) against ONNX Runtime (the trackers' fast path).

For each shipped net (event, RGB-D) and each backend of ``rgbde.track.backends``,
the median wall time of one forward pass on fixed random inputs of the
weights' input size after a warm-up, at 1 intra-op thread and at the
trackers' default (``min(2, cores)``), plus the largest output difference
between the backends (the fast path must agree with the reference).
"""

from __future__ import annotations

import numpy as np

from rgbde.bench.timing import median_ms


def _inputs(meta: dict, seed: int = 0) -> list[np.ndarray]:
    """Inputs like the trackers': sparse signed event counts; colour in [0, 1] and relative depth near 0."""
    rng = np.random.default_rng(seed)
    size = int(meta["input_size"])
    bins = int(meta["data_config"].get("bins", 9))
    out = []
    for key in meta["input_keys"]:
        if key == "spikes":
            x = rng.poisson(0.2, (1, bins, size, size)) * rng.choice([-1, 1], (1, bins, size, size))
        else:
            x = np.concatenate([rng.uniform(0, 1, (1, 3, size, size)), rng.normal(0, 0.05, (1, 1, size, size))], 1)
        out.append(x.astype(np.float32))
    return out


def bench_nets(repeats: int = 30, warmup: int = 5) -> dict:
    """``{"event": {...}, "frame": {...}}`` with ``torch_ms``, ``onnx_ms`` (default threads),
    ``torch_1t_ms``, ``onnx_1t_ms`` (one thread), ``speedup`` and ``max_abs_diff``."""
    from rgbde.learn.weights import shipped_path
    from rgbde.track.backends import default_threads, load_net

    out: dict = {"threads": default_threads()}
    for kind in ("event", "frame"):
        path = shipped_path(kind)
        if not path.exists():
            out[kind] = {"note": "shipped weights missing"}
            continue
        row: dict = {}
        ys = {}
        for backend in ("torch", "onnx"):
            for threads, suffix in ((None, ""), (1, "_1t")):
                net, meta = load_net(path, kind, backend=backend, threads=threads)
                xs = _inputs(meta)
                row[f"{backend}{suffix}_ms"] = median_ms(lambda: net(*xs), repeats, warmup)
                ys[backend] = net(*xs)
        row["input_size"] = int(meta["input_size"])
        row["speedup"] = row["torch_ms"] / row["onnx_ms"]
        row["max_abs_diff"] = float(np.max(np.abs(ys["torch"] - ys["onnx"])))
        out[kind] = row
    return out
