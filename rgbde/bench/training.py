"""Training-step throughput: float32 against bfloat16 autocast (``TrainConfig.precision``).

For each net at its ``cpu`` input size: samples per second of one full
training step (forward, MSE, backward, Adam) on a fixed random batch, the
median over repeated steps after a warm-up, in float32 and under bf16
autocast, timed alternately in the same run so machine noise hits both, and
their ratio. The batch and the layout (channels-last) are the ``cpu``
config's.
"""

from __future__ import annotations

import numpy as np

from rgbde.bench.timing import median_ms
from rgbde.geometry.conventions import s_from_ms


def _batch(kind: str, cfg, size: int, batch: int, seed: int = 0):
    import torch

    g = torch.Generator().manual_seed(seed)
    if kind == "event":
        bins = int(getattr(cfg, "bins", 9))
        xs = [torch.poisson(torch.full((batch, bins, size, size), 0.2), generator=g)]
    else:
        xs = [torch.rand(batch, 4, size, size, generator=g) for _ in range(2)]
    label = torch.rand(batch, 6, generator=g) * 2 - 1
    return [x.contiguous(memory_format=torch.channels_last) for x in xs], label


def bench_training(repeats: int = 8, warmup: int = 2, batch: int | None = None, threads: int | None = None) -> dict:
    """``{"threads", "batch", "event": {...}, "frame": {...}}``; per net ``input_size``,
    ``fp32_samples_per_s``, ``bf16_samples_per_s`` and ``bf16_speedup``."""
    import torch

    from rgbde.learn import registry
    from rgbde.learn.train import TRAIN_PRESETS
    from rgbde.track.backends import default_threads

    threads = int(threads or default_threads())
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    batch = int(batch or TRAIN_PRESETS["cpu"]["batch_size"])
    out: dict = {"threads": threads, "batch": batch}
    try:
        for kind in ("event", "frame"):
            cfg = registry.data_config(kind, "cpu")
            size = int(cfg.input_size)
            torch.manual_seed(0)
            net = registry.make_network(kind, size).train().to(memory_format=torch.channels_last)
            optimiser = torch.optim.Adam(net.parameters(), lr=1e-5)
            xs, label = _batch(kind, cfg, size, batch)

            def step(dtype):
                optimiser.zero_grad(set_to_none=True)
                with torch.autocast("cpu", dtype=dtype or torch.float32, enabled=dtype is not None):
                    prediction = net(*xs)
                torch.nn.functional.mse_loss(prediction.float(), label).backward()
                optimiser.step()

            times = {"fp32": [], "bf16": []}
            for _ in range(max(1, int(repeats))):  # alternate, so a burst of load hits both
                times["fp32"].append(median_ms(lambda: step(None), 1, warmup))
                times["bf16"].append(median_ms(lambda: step(torch.bfloat16), 1, warmup))
                warmup = 0
            row = {"input_size": size}
            for name, ms in times.items():
                row[f"{name}_samples_per_s"] = batch / float(s_from_ms(np.median(ms)))
            row["bf16_speedup"] = row["bf16_samples_per_s"] / row["fp32_samples_per_s"]
            out[kind] = row
    finally:
        torch.set_num_threads(previous)
    return out
