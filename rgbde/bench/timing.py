"""The one timing rule of every benchmark: the median wall time after a warm-up."""

from __future__ import annotations

import time

import numpy as np

from rgbde.geometry.conventions import ms_from_s


def median_ms(fn, repeats: int, warmup: int = 1) -> float:
    """Median milliseconds of ``fn()`` over ``repeats`` calls after ``warmup`` untimed ones."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, int(repeats))):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return float(ms_from_s(np.median(times)))
