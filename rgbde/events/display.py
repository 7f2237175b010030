"""Pictures of events for people: polarity images and last-timestamp images (paper Figs. 6-7).

Colours follow the paper's figures, whose captions all say "blue (positive) and red
(negative)", on a white background; pass ``pos_color``/``neg_color`` to change them.
This is a leaf module: nothing in the core imports it.
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError
from rgbde.events.array import validate_events
from rgbde.events.simulator import as_time_us

POSITIVE_RGB = (0, 0, 255)
NEGATIVE_RGB = (255, 0, 0)
BACKGROUND_RGB = (255, 255, 255)


def _valid(events, width, height) -> np.ndarray:
    if int(width) <= 0 or int(height) <= 0:
        raise InputError("width/height", f"sensor size must be positive, got {width}x{height}")
    return validate_events(events, "events", width=int(width), height=int(height))


def event_image(events: np.ndarray, width: int, height: int, *, saturation: int = 5,
                pos_color=POSITIVE_RGB, neg_color=NEGATIVE_RGB, background=BACKGROUND_RGB) -> np.ndarray:
    """(H, W, 3) uint8 RGB picture of events: net polarity per pixel, shaded by count.

    Each pixel's net count ``n = positives - negatives`` picks ``pos_color`` (n > 0) or
    ``neg_color`` (n < 0), blended over ``background`` by ``min(|n| / saturation, 1)``
    (the paper shows 0 to 5 events); pixels with ``n = 0`` stay background.
    """
    ev = _valid(events, width, height)
    if not saturation > 0:
        raise InputError("saturation", f"must be > 0, got {saturation}")
    net = np.zeros(int(width) * int(height), dtype=np.float64)
    np.add.at(net, ev["y"].astype(np.int64) * int(width) + ev["x"], ev["p"])
    net = net.reshape(int(height), int(width))
    alpha = np.minimum(np.abs(net) / saturation, 1.0)[..., None]
    colour = np.where((net > 0)[..., None], np.asarray(pos_color, float), np.asarray(neg_color, float))
    image = (1.0 - alpha) * np.asarray(background, float) + alpha * colour
    return np.rint(image).astype(np.uint8)


def last_timestamp_image(events: np.ndarray, width: int, height: int, t0_us: int, t1_us: int) -> np.ndarray:
    """(H, W) float32 in [0, 1]: each pixel's last event time in ``[t0_us, t1_us)``, as ``(t - t0) / (t1 - t0)``.

    Pixels without an event there are 0 (use ``last_timestamp_rgb`` to tell them apart).
    """
    image, _ = _last_timestamps(events, width, height, t0_us, t1_us)
    return image


def _last_timestamps(events, width, height, t0_us, t1_us):
    ev = _valid(events, width, height)
    t0, t1 = as_time_us(t0_us, "t0_us"), as_time_us(t1_us, "t1_us")
    if t1 <= t0:
        raise InputError("t1_us", f"must be after t0_us = {t0} us, got {t1} us")
    inside = ev[(ev["t"] >= t0) & (ev["t"] < t1)]
    none = np.iinfo(np.int64).min
    last = np.full(int(width) * int(height), none, dtype=np.int64)
    np.maximum.at(last, inside["y"].astype(np.int64) * int(width) + inside["x"], inside["t"])
    seen = (last != none).reshape(int(height), int(width))
    image = np.where(seen, (last.reshape(seen.shape) - t0) / (t1 - t0), 0.0).astype(np.float32)
    return image, seen


def last_timestamp_rgb(events: np.ndarray, width: int, height: int, t0_us: int, t1_us: int, *,
                       cmap: str = "viridis", background=BACKGROUND_RGB) -> np.ndarray:
    """(H, W, 3) uint8: ``last_timestamp_image`` through a matplotlib colormap; no event = ``background``."""
    from matplotlib import colormaps

    image, seen = _last_timestamps(events, width, height, t0_us, t1_us)
    try:
        mapper = colormaps[cmap]
    except KeyError:
        raise InputError("cmap", f"unknown matplotlib colormap {cmap!r}") from None
    rgb = np.rint(mapper(image)[..., :3] * 255.0).astype(np.uint8)
    rgb[~seen] = np.asarray(background, dtype=np.uint8)
    return rgb


__all__ = [
    "BACKGROUND_RGB",
    "NEGATIVE_RGB",
    "POSITIVE_RGB",
    "event_image",
    "last_timestamp_image",
    "last_timestamp_rgb",
]
