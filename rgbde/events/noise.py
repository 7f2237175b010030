"""Event camera noise: the paper's DAVIS346 white noise, plus hot pixels and leak events.

White noise (RGB-D-E paper, section 4.1): in a recording of a static scene, count the
noise events of each polarity in every 33 ms window and fit a Gaussian to the counts;
at training time draw ``k`` from it and add ``k`` events spread uniformly over
(t, x, y), separately for each polarity. The defaults are the authors' fit: means 262
and 417, standard deviations 21.9 and 39.7 events per 33 ms window over the full
346 x 260 sensor. **The paper does not say which polarity has which pair**; we assume
positive = (262, 21.9) and negative = (417, 39.7). Fit your own sensor with
``fit_noise``.

Other windows and sensor sizes: noise is taken as independent over time and pixels,
so the expected count scales with window length x sensor area (factor ``s``) and the
variance too, i.e. mean ``s * mean`` and std ``sqrt(s) * std``. A long span is cut into
windows of ``params.window_us``, one draw each, so sub-windows of one draw are not
independent: fit with the window the parameters were made for. The paper added ``k``
drawn from the full-sensor fit straight into its 150 x 150 crop volume; to do the same,
pass ``dataclasses.replace(params, width=150, height=150)``.

All randomness comes from the ``numpy.random.Generator`` passed in, drawn in one place
(``noise_events``), so the same generator state gives the same noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rgbde.errors import InputError
from rgbde.events.array import EVENT_DTYPE, validate_events
from rgbde.events.simulator import as_time_us
from rgbde.geometry.conventions import S_PER_US

DAVIS346_WIDTH, DAVIS346_HEIGHT = 346, 260


@dataclass(frozen=True)
class NoiseParams:
    """Noise model; counts are per ``window_us`` over a ``width`` x ``height`` sensor.

    Attributes:
        mean_pos, std_pos: Gaussian of positive white-noise events per window.
        mean_neg, std_neg: Gaussian of negative white-noise events per window.
        window_us: the window the counts refer to [us] (the paper: 33 ms).
        width, height: the sensor the counts refer to [px] (the paper: DAVIS346).
        hot_pixels: number of hot pixels, placed uniformly at random on each call,
            or once for good with ``hot_pixel_seed`` (a real sensor's hot pixels stay put).
        hot_pixel_rate_hz: event rate of each hot pixel [Hz] (Poisson; one random
            polarity per hot pixel).
        leak_rate_hz: leak events per pixel [Hz] (Poisson, positive polarity, uniform
            over time: at rates of a few Hz a pixel leaks at most about once per window,
            so their periodicity does not show).
    """

    mean_pos: float = 262.0
    std_pos: float = 21.9
    mean_neg: float = 417.0
    std_neg: float = 39.7
    window_us: int = 33_333
    width: int = DAVIS346_WIDTH
    height: int = DAVIS346_HEIGHT
    hot_pixels: int = 0
    hot_pixel_rate_hz: float = 0.0
    leak_rate_hz: float = 0.0
    hot_pixel_seed: int | None = None

    def __post_init__(self):
        for name in ("mean_pos", "std_pos", "mean_neg", "std_neg", "hot_pixel_rate_hz", "leak_rate_hz"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise InputError(name, f"must be a finite number >= 0, got {value}")
        for name in ("window_us", "width", "height"):
            if not int(getattr(self, name)) > 0:
                raise InputError(name, f"must be > 0, got {getattr(self, name)}")
        if int(self.hot_pixels) < 0:
            raise InputError("hot_pixels", f"must be >= 0, got {self.hot_pixels}")

    def scaled(self, window_us, width: int, height: int) -> tuple:
        """(mean_pos, std_pos, mean_neg, std_neg) for windows of ``window_us`` (scalar or (K,))
        on a ``width`` x ``height`` sensor."""
        window_us = np.asarray(window_us, dtype=np.float64)
        s = (window_us / self.window_us) * (width * height) / (self.width * self.height)
        r = np.sqrt(s)
        return self.mean_pos * s, self.std_pos * r, self.mean_neg * s, self.std_neg * r


def _check_span(t0_us, t1_us, width, height):
    t0, t1 = as_time_us(t0_us, "t0_us"), as_time_us(t1_us, "t1_us")
    if t1 <= t0:
        raise InputError("t1_us", f"must be after t0_us = {t0} us, got {t1} us")
    if int(width) <= 0 or int(height) <= 0:
        raise InputError("width/height", f"sensor size must be positive, got {width}x{height}")
    return t0, t1, int(width), int(height)


def _windows(t0: int, t1: int, window_us: int) -> tuple[np.ndarray, np.ndarray]:
    """Consecutive windows [start, end) of ``window_us`` tiling [t0, t1), the last one shorter."""
    starts = np.arange(t0, t1, window_us, dtype=np.int64)
    return starts, np.minimum(starts + window_us, t1)


def noise_events(t0_us: int, t1_us: int, width: int, height: int, rng: np.random.Generator,
                 params: NoiseParams = NoiseParams()) -> np.ndarray:
    """Noise events over ``[t0_us, t1_us)`` on a ``width`` x ``height`` sensor, time-ordered.

    White noise: ``[t0, t1)`` is cut into windows of ``params.window_us`` (the last one
    shorter); in each, ``k ~ round(N(mean, std))`` (scaled to the window and sensor,
    clipped at 0) events per polarity at uniform integer times and pixels. Then hot
    pixels and leak events if their rates are non-zero.
    """
    t0, t1, width, height = _check_span(t0_us, t1_us, width, height)
    starts, ends = _windows(t0, t1, int(params.window_us))
    chunks_t, chunks_p = [], []
    mean_pos, std_pos, mean_neg, std_neg = params.scaled(ends - starts, width, height)
    for polarity, m, s in ((1, mean_pos, std_pos), (-1, mean_neg, std_neg)):
        counts = np.maximum(np.rint(rng.normal(m, s)), 0).astype(np.int64)
        which = np.repeat(np.arange(starts.size), counts)
        chunks_t.append(rng.integers(starts[which], ends[which]))
        chunks_p.append(np.full(which.size, polarity, dtype=np.int8))
    t = np.concatenate(chunks_t)
    p = np.concatenate(chunks_p)
    x = rng.integers(0, width, t.size)
    y = rng.integers(0, height, t.size)
    extra = [_hot_pixel_events(t0, t1, width, height, rng, params), _leak_events(t0, t1, width, height, rng, params)]
    ev = np.empty(t.size, dtype=EVENT_DTYPE)
    ev["x"], ev["y"], ev["t"], ev["p"] = x, y, t, p
    ev = np.concatenate([ev, *extra])
    return ev[np.argsort(ev["t"], kind="stable")]


def _hot_pixel_events(t0, t1, width, height, rng, params) -> np.ndarray:
    n_hot = int(params.hot_pixels)
    if n_hot == 0 or params.hot_pixel_rate_hz == 0:
        return np.zeros(0, dtype=EVENT_DTYPE)
    where = rng if params.hot_pixel_seed is None else np.random.default_rng(int(params.hot_pixel_seed))
    flat = where.choice(width * height, size=min(n_hot, width * height), replace=False)
    polarity = where.choice(np.array([1, -1], dtype=np.int8), size=flat.size)
    counts = rng.poisson(params.hot_pixel_rate_hz * (t1 - t0) * S_PER_US, size=flat.size)
    which = np.repeat(np.arange(flat.size), counts)
    ev = np.empty(which.size, dtype=EVENT_DTYPE)
    ev["x"], ev["y"] = flat[which] % width, flat[which] // width
    ev["t"] = rng.integers(t0, t1, which.size)
    ev["p"] = polarity[which]
    return ev


def _leak_events(t0, t1, width, height, rng, params) -> np.ndarray:
    if params.leak_rate_hz == 0:
        return np.zeros(0, dtype=EVENT_DTYPE)
    n = int(rng.poisson(params.leak_rate_hz * (t1 - t0) * S_PER_US * width * height))
    ev = np.empty(n, dtype=EVENT_DTYPE)
    ev["x"] = rng.integers(0, width, n)
    ev["y"] = rng.integers(0, height, n)
    ev["t"] = rng.integers(t0, t1, n)
    ev["p"] = 1
    return ev


def add_white_noise(events: np.ndarray, t0_us: int, t1_us: int, width: int, height: int, rng: np.random.Generator,
                    params: NoiseParams = NoiseParams()) -> tuple[np.ndarray, np.ndarray]:
    """Signal events plus noise over ``[t0_us, t1_us)`` (see ``noise_events``).

    The input is not modified. Returns ``(events, is_noise)``: the merged (N + K,) event
    array sorted by time (a signal event before a noise event of the same microsecond)
    and a (N + K,) bool mask of the noise events.
    """
    signal = validate_events(events, "events", width=width, height=height)
    noise = noise_events(t0_us, t1_us, width, height, rng, params)
    merged = np.concatenate([signal, noise])
    is_noise = np.concatenate([np.zeros(signal.size, bool), np.ones(noise.size, bool)])
    order = np.argsort(merged["t"], kind="stable")
    return merged[order], is_noise[order]


def window_counts(events: np.ndarray, t0_us: int, t1_us: int, window_us: int = 33_333) -> tuple[np.ndarray, np.ndarray]:
    """Positive and negative event counts (K,) in each whole window of ``[t0_us, t1_us)``."""
    ev = validate_events(events, "events")
    t0, t1, window = as_time_us(t0_us, "t0_us"), as_time_us(t1_us, "t1_us"), as_time_us(window_us, "window_us")
    if window <= 0:
        raise InputError("window_us", f"must be > 0, got {window_us}")
    k = (t1 - t0) // window
    edges = t0 + window * np.arange(k + 1, dtype=np.int64)
    counts = []
    for positive in (True, False):
        t = ev["t"][(ev["p"] > 0) == positive]
        counts.append(np.diff(np.searchsorted(t, edges, side="left")))
    return counts[0], counts[1]


def fit_noise(events: np.ndarray, t0_us: int, t1_us: int, window_us: int = 33_333, *,
              width: int = DAVIS346_WIDTH, height: int = DAVIS346_HEIGHT) -> NoiseParams:
    """Fit the white-noise Gaussians to a recording of a static scene (the paper's procedure).

    ``[t0_us, t1_us)`` is cut into whole windows of ``window_us`` (a trailing partial
    window is ignored); the mean and standard deviation (ddof = 1) of each polarity's
    per-window count form the returned ``NoiseParams`` for this window and a ``width`` x
    ``height`` sensor. Needs at least two windows.
    """
    pos, neg = window_counts(events, t0_us, t1_us, window_us)
    if pos.size < 2:
        raise InputError("t0_us/t1_us", f"need at least 2 whole windows of {window_us} us to fit noise, got {pos.size}")
    return NoiseParams(mean_pos=float(pos.mean()), std_pos=float(pos.std(ddof=1)),
                       mean_neg=float(neg.mean()), std_neg=float(neg.std(ddof=1)),
                       window_us=int(window_us), width=int(width), height=int(height))


__all__ = [
    "DAVIS346_HEIGHT",
    "DAVIS346_WIDTH",
    "NoiseParams",
    "add_white_noise",
    "fit_noise",
    "noise_events",
    "window_counts",
]
