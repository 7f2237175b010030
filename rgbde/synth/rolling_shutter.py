"""The colour camera's rolling shutter: each row exposed at its own time.

The Azure Kinect colour camera (an OmniVision OV12A10, Azure-Kinect-Sensor-SDK
issue #1062) has a rolling shutter: rows are read one after the other, so row
``r`` of an ``H``-row frame is exposed around::

    t_r = t_frame + ((r + 0.5) / H - 0.5) readout_s

(the frame's timestamp is the exposure centre of its middle row; the SDK
defines its device timestamps at the centre of exposure). A fast object is
sheared: its top and bottom are seen up to ``readout_s / 2`` apart. Rows are
rendered in ``bands`` groups of consecutive rows, each band at its rows' mean
time, each as the mean of ``subframes`` renders over the exposure (motion
blur); ``row_times_s`` gives the time each row was rendered at. Times in
seconds.
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry.conventions import S_PER_US, US_PER_S


def band_edges(height: int, bands: int) -> np.ndarray:
    """(bands + 1,) row indices splitting ``height`` rows into ``bands`` nearly equal bands."""
    return np.rint(np.linspace(0, int(height), int(bands) + 1)).astype(np.int64)


def exact_row_times_s(t_frame_s: float, height: int, readout_s: float) -> np.ndarray:
    """(H,) exposure-centre time of each row [s] (continuous, before banding)."""
    r = np.arange(int(height), dtype=np.float64)
    return float(t_frame_s) + ((r + 0.5) / height - 0.5) * float(readout_s)


def row_times_s(t_frame_s: float, height: int, readout_s: float, bands: int) -> np.ndarray:
    """(H,) the time each row is rendered at: its band's mean exposure-centre time [s]."""
    exact = exact_row_times_s(t_frame_s, height, readout_s)
    edges = band_edges(height, bands)
    out = np.empty(int(height))
    for a, b in zip(edges[:-1], edges[1:]):
        out[a:b] = exact[a:b].mean()
    return out


def rolling_shutter_image(render_rgb, t_frame_s: float, height: int, readout_s: float, bands: int,
                          exposure_s: float = 0.0, subframes: int = 1) -> np.ndarray:
    """(H, W, 3) float32 frame whose rows come from renders at their own times.

    ``render_rgb(t_s) -> (H, W, 3)`` renders the whole view at ``t_s``; renders
    are cached by time (microsecond), so bands sharing sub-frame times share
    renders. Band ``b`` averages ``subframes`` renders spread over
    ``[t_b - exposure_s / 2, t_b + exposure_s / 2]`` (one render at ``t_b`` when
    either is 0 or 1).
    """
    edges = band_edges(height, bands)
    times = row_times_s(t_frame_s, height, readout_s, bands)
    cache: dict[int, np.ndarray] = {}

    def at(t_s: float) -> np.ndarray:
        key = int(round(t_s * US_PER_S))
        if key not in cache:
            cache[key] = np.asarray(render_rgb(key * S_PER_US), dtype=np.float32)
        return cache[key]

    out = None
    for a, b in zip(edges[:-1], edges[1:]):
        if b <= a:
            continue
        t_b = times[a]
        if exposure_s > 0 and subframes > 1:
            subs = np.linspace(t_b - 0.5 * exposure_s, t_b + 0.5 * exposure_s, int(subframes))
            band = sum(at(t)[a:b] for t in subs) / len(subs)
        else:
            band = at(t_b)[a:b]
        if out is None:
            first = at(t_b)
            out = np.empty(first.shape, np.float32)
        out[a:b] = band
    return out
