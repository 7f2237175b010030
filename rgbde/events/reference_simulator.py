"""Slow, plain-Python reference of the simulator's algorithm, for tests on tiny images.

It follows the model written in ``rgbde.events.simulator``'s docstring literally, one
pixel and one crossing at a time, with no filtering pass, no buffers and no sorting
tricks, so the fast path can be checked event for event against it. It shares only
the inputs: the log frames (``EventSimulator.log_intensity``), the per-pixel
thresholds and the initial reference levels.
"""

from __future__ import annotations

import math

import numpy as np

from rgbde.events.array import EVENT_DTYPE


def reference_simulate(log_frames, times_us, c_pos_map: np.ndarray, c_neg_map: np.ndarray, *,
                       refractory_us: int = 0, initial_reference: np.ndarray | None = None) -> np.ndarray:
    """Events of log frames (K, H, W) at ``times_us`` (K,) [us], one Python loop per pixel.

    Args:
        log_frames: log intensities, e.g. ``[sim.log_intensity(f) for f in frames]``.
        times_us: strictly increasing sample times [us].
        c_pos_map, c_neg_map: (H, W) per-pixel thresholds [log units].
        refractory_us: refractory period [us] (ESIM's semantics: a dropped crossing still
            moves the reference).
        initial_reference: (H, W) reference levels at ``times_us[0]`` (default: the first
            log frame).

    Returns:
        The event array ordered by (t, pixel index y * W + x, crossing order).
    """
    frames = [np.asarray(f, dtype=np.float32) for f in log_frames]
    height, width = frames[0].shape
    ref = [float(v) for v in (frames[0] if initial_reference is None else initial_reference).reshape(-1)]
    c_pos = [float(v) for v in np.asarray(c_pos_map).reshape(-1)]
    c_neg = [float(v) for v in np.asarray(c_neg_map).reshape(-1)]
    last = [None] * (width * height)
    rows = []  # (t, pixel, crossing number, polarity)
    for k in range(1, len(frames)):
        t_prev, t_cur = int(times_us[k - 1]), int(times_us[k])
        dt = t_cur - t_prev
        prev, cur = frames[k - 1].reshape(-1), frames[k].reshape(-1)
        for i in range(width * height):
            lp, lc = float(prev[i]), float(cur[i])
            if lc == lp:
                continue
            rising = lc > lp
            step = c_pos[i] if rising else -c_neg[i]
            crossing = 0
            level = ref[i] + step
            while (level <= lc) if rising else (level >= lc):
                if (level > lp) if rising else (level < lp):
                    # Linear interpolation of L between the samples, rounded to the microsecond
                    # and kept inside (t_prev, t_cur].
                    t = t_prev + math.floor((level - lp) / (lc - lp) * dt + 0.5)
                    t = min(max(t, t_prev + 1), t_cur)
                    if last[i] is None or t - last[i] >= refractory_us:
                        rows.append((t, i, crossing, 1 if rising else -1))
                        last[i] = t
                        crossing += 1
                ref[i] = level
                level = ref[i] + step
    rows.sort()
    ev = np.empty(len(rows), dtype=EVENT_DTYPE)
    for j, (t, i, _, p) in enumerate(rows):
        ev[j] = (i % width, i // width, t, p)
    return ev


__all__ = ["reference_simulate"]
