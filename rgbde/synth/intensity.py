"""What the event camera's pixels see: the luminance of a colour render, and between renders.

The simulators work on linear intensity in [0, 1]: ``luminance`` turns a
render into it (Rec. 601 weights, the renders being near-linear Lambertian
shading), ``interpolated_luminance`` gives it at a time between two renders
(linear in time, ESIM's interpolation), which the flicker samples need.
"""

from __future__ import annotations

import numpy as np


def luminance(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W) float32 linear-ish intensity in [0, 1] (Rec. 601 weights)."""
    return (rgb.astype(np.float32) @ np.array([0.299, 0.587, 0.114], np.float32)) / 255.0


def interpolated_luminance(lum: dict, render_times: np.ndarray, t_us: int) -> np.ndarray:
    """The luminance at ``t_us`` linearly interpolated between the bracketing renders (``lum[t]``).

    ``render_times``: (K,) increasing int64 times [us] of the renders in ``lum``.
    """
    if t_us in lum:
        return lum[t_us]
    k = int(np.searchsorted(render_times, t_us))
    a, b = int(render_times[k - 1]), int(render_times[k])
    w = np.float32((t_us - a) / (b - a))
    return (1 - w) * lum[a] + w * lum[b]
