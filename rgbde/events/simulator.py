"""Event camera simulator: ESIM's per-pixel threshold-crossing model, streaming and fast.

Model (Rebecq, Gehrig, Scaramuzza, "ESIM: an Open Event Camera Simulator", CoRL 2018):

- Each pixel sees the log intensity ``L = safe_log(I)`` of its linear intensity ``I``,
  sampled at the render times ``t_k`` [us] and linearly interpolated in between.
- Each pixel keeps a reference level ``ref``. While ``L`` rises, every level
  ``ref + C_pos`` it passes emits a positive event and becomes the new ``ref``; while
  it falls, every level ``ref - C_neg`` emits a negative event. A large change gives
  several events in one interval, each at its own interpolated time
  ``t = t_{k-1} + (level - L_{k-1}) / (L_k - L_{k-1}) * (t_k - t_{k-1})``.
- Timestamps are rounded to the nearest microsecond and kept inside the interval
  ``(t_{k-1}, t_k]``, so events of successive intervals never interleave and
  streaming frame by frame gives exactly the events of one long call.
- Thresholds: ``C_pos`` and ``C_neg`` [log units]; with ``sigma_mismatch > 0`` each
  pixel gets its own ``C + sigma * N(0, 1)`` (clamped at ``min_threshold``), drawn
  once per simulator from ``seed`` (v2e's per-pixel mismatch; ESIM instead redraws per
  event).
- Refractory period (ESIM's semantics): a crossing less than ``refractory_us`` after
  the pixel's last *emitted* event is dropped, but the reference still moves to the
  crossed level. The pixel therefore does not release a burst of stale events when the
  period ends (v2e keeps the reference, which delays events instead of dropping them).
- Optional random initial reference: ``ref = L_0 + u`` with ``u ~ U(-C_pos, C_neg)``
  per pixel (drawn once per simulator), the phase of a sensor that has been running.

Output: the event array of ``rgbde.events.array`` (x, y, t [us], p = +1/-1), ordered by
time; events at the same microsecond are ordered by pixel index ``y * width + x``
and, within a pixel, in crossing order.

Convention: frames are (height, width) arrays of linear intensity (any positive
scale, e.g. grey in [0, 1] or [0, 255]); pixel ``(x, y)`` is column ``x``, row ``y``.

Example:
    >>> sim = EventSimulator(4, 3, c_pos=0.2, c_neg=0.2)
    >>> sim.reset(np.full((3, 4), 0.5), 0)
    >>> ev = sim.step(np.full((3, 4), 0.5 * np.exp(0.5)), 1000)   # +0.5 log units
    >>> len(ev), ev["t"][:2].tolist()                              # 2 per pixel
    (24, [400, 400])
"""

from __future__ import annotations

from typing import Callable, Iterable

import numpy as np
from numba import njit

from rgbde.errors import InputError
from rgbde.events.array import EVENT_DTYPE

# "No event yet" for the refractory check; far from int64's edge so t - NO_EVENT cannot overflow.
NO_EVENT_US = -(2**62)

_MODE_EVENTS, _MODE_TENSOR = 1, 2


# ----------------------------------------------------------------------------- log


def safe_log(intensity: np.ndarray, eps: float, out: np.ndarray | None = None, *,
             minimum: float | None = None) -> np.ndarray:
    """Log intensity that stays finite at zero: (H, W) linear -> (H, W) float32 log units.

    ``L(I) = ln(I)`` for ``I >= eps`` and ``L(I) = ln(eps) + (I - eps) / eps`` below:
    the tangent of ``ln`` at ``eps``, so ``L`` is continuous and C1 (slope ``1/eps``
    on both sides) and ``L(0) = ln(eps) - 1``. Computed in float32 (numpy's SIMD log);
    ``eps`` is in the units of ``intensity``; ``minimum``, when the caller knows the
    smallest intensity, skips the search for dark pixels.
    """
    a = np.asarray(intensity, dtype=np.float32)
    e = np.float32(eps)
    if out is None:
        out = np.empty(a.shape, dtype=np.float32)
    np.maximum(a, e, out=out)
    np.log(out, out=out)
    if minimum is not None and minimum >= e:
        return out
    dark = a < e
    if dark.any():
        # Same expression as ln(max(I, eps)) + (min(I, eps) - eps) / eps, only where it matters.
        out[dark] += (a[dark] - e) / e
    return out


# -------------------------------------------------------------------------- kernel


@njit(cache=True, nogil=True)
def _interval_kernel(l_cur, l_prev, ref, band_hi, band_lo, last_t, c_pos, c_neg, t_prev, dt, refractory, mode,
                     start, n_start, flags, active, out_x, out_y, out_t, out_p, tensor, bins, t0, window,
                     width):  # pragma: no cover - numba
    """Threshold crossings of pixels ``start..`` between two samples (see the module docstring).

    Pixels are flat indices ``y * width + x``; ``band_hi``/``band_lo`` are float32 edges
    just inside ``ref + c_pos`` / ``ref - c_neg``; ``flags`` (N rounded up to 8,) uint8
    and ``active`` (N,) int32 are scratch. ``mode`` 1 writes the events to
    ``out_*[n_start:]`` in pixel order; 2 adds their polarity to ``tensor`` (the flat
    view of a (bins, H, W) array) at bin ``(t - t0) * bins // window`` for
    ``t0 <= t < t0 + window``. Both update ``ref``, the band edges and ``last_t``.
    Returns ``(n, stop)``: the events written so far and the pixel where the output
    buffers ran out (``stop == len(l_cur)`` when all fit; pixel ``stop``'s state is
    untouched, so a call with ``start=stop`` resumes exactly).
    """
    n = n_start
    cap = out_x.shape[0]
    n_pixels = l_cur.shape[0]
    t_hi = t_prev + dt
    bin_scale = bins / window
    inv_width = 1.0 / width
    # Pass 1: flag the pixels that leave the band (ref - C_neg, ref + C_pos), in a float32
    # loop the compiler vectorises over the band edges kept a little wide (never too
    # narrow, so no crossing is missed); the others cannot cross a level either way, and
    # they are most of the image. Then list the flagged ones, skipping 8 clear flags at a time.
    # (All pixels even when resuming: a loop starting at `start` does not vectorise, and the
    # flags before `start` are never read.)
    for i in range(n_pixels):
        flags[i] = (l_cur[i] >= band_hi[i]) | (l_cur[i] <= band_lo[i])
    words = flags.view(np.uint64)
    m = 0
    for w in range(start // 8, words.shape[0]):
        if words[w] != 0:
            for i in range(max(w * 8, start), min(w * 8 + 8, n_pixels)):
                active[m] = i
                m += flags[i]
    # Pass 2: the crossings of those pixels.
    for j in range(m):
        # An unsigned index spares numba's negative-index check on every array access.
        i = np.uint64(active[j])
        ii = np.int64(active[j])
        lc = np.float64(l_cur[i])
        lp = np.float64(l_prev[i])
        if lc == lp:
            continue
        span = lc - lp
        # Selects, not a branch: the sign of a change is a coin flip the CPU cannot predict.
        rising = span > 0.0
        pol = 1 if rising else -1
        cp = c_pos[i]
        cn = c_neg[i]
        c = cp if rising else -cn
        r = ref[i]
        le = last_t[i]
        n_pixel = n
        # y = i // width without a slow integer division.
        y = np.int64(ii * inv_width)
        if y * width > ii:
            y -= 1
        elif (y + 1) * width <= ii:
            y += 1
        x = ii - y * width
        lev = r + c
        while (lc - lev) * pol >= 0.0:
            # A level exactly at the previous sample was crossed then, not now.
            if (lev - lp) * pol > 0.0:
                te = t_prev + np.int64(np.floor((lev - lp) / span * dt + 0.5))
                if te <= t_prev:
                    te = t_prev + 1
                if te > t_hi:
                    te = t_hi
                if te - le >= refractory:
                    le = te
                    if mode == 1:
                        if n < cap:
                            out_x[n] = x
                            out_y[n] = y
                            out_t[n] = te
                            out_p[n] = pol
                    elif te >= t0 and te - t0 < window:
                        # bin = d * bins // window, without a slow integer division.
                        d = te - t0
                        b = min(np.int64(d * bin_scale), bins - 1)
                        if b * window > d * bins:
                            b -= 1
                        elif (b + 1) * window <= d * bins:
                            b += 1
                        tensor[np.uint64(b * n_pixels + ii)] += pol
                    n += 1
            r = lev
            lev = r + c
        if mode == 1 and n > cap:
            return n_pixel, ii
        ref[i] = r
        last_t[i] = le
        band_hi[i], band_lo[i] = _band_edges(r, cp, cn)
    return n, n_pixels


@njit(cache=True, nogil=True, inline="always")
def _band_edges(r, c_pos, c_neg):  # pragma: no cover - numba
    """float32 edges at or just beyond ``r + c_pos`` and ``r - c_neg``.

    The margin 1e-5 (1 + |x|) exceeds float32's rounding error (6e-8 |x|), so a log value
    that reaches an exact level always reaches its edge too.
    """
    hi = r + c_pos
    lo = r - c_neg
    return np.float32(hi - 1e-5 * (1.0 + abs(hi))), np.float32(lo + 1e-5 * (1.0 + abs(lo)))


@njit(cache=True, nogil=True)
def _all_band_edges(ref, c_pos, c_neg, band_hi, band_lo):  # pragma: no cover - numba
    """``_band_edges`` of every pixel (after a reset)."""
    for i in range(ref.shape[0]):
        band_hi[i], band_lo[i] = _band_edges(ref[i], c_pos[i], c_neg[i])


@njit(cache=True, nogil=True)
def _sort_events_by_time(x, y, t, p, n, t_base, span, out_x, out_y, out_t, out_p):  # pragma: no cover
    """Stable counting sort of ``n`` events (times in ``[t_base, t_base + span]``) into the output fields."""
    counts = np.zeros(span + 2, dtype=np.int64)
    for k in range(n):
        counts[t[k] - t_base + 1] += 1
    for j in range(1, span + 2):
        counts[j] += counts[j - 1]
    for k in range(n):
        j = counts[t[k] - t_base]
        counts[t[k] - t_base] += 1
        out_x[j] = x[k]
        out_y[j] = y[k]
        out_t[j] = t[k]
        out_p[j] = p[k]


_EMPTY_U16 = np.zeros(0, dtype=np.uint16)
_EMPTY_I64 = np.zeros(0, dtype=np.int64)
_EMPTY_I8 = np.zeros(0, dtype=np.int8)
_DUMMY_TENSOR = np.zeros(1, dtype=np.float32)
# Above this many microseconds per interval the counting sort's table gets big: use argsort.
_COUNTING_SORT_MAX_US = 1 << 22


# ------------------------------------------------------------------------ checks


def as_time_us(t, name: str) -> int:
    """An integer microsecond timestamp from an int (or an integral float)."""
    if isinstance(t, (bool, np.bool_)):
        raise InputError(name, f"timestamp must be an integer number of microseconds, got {t!r}")
    if isinstance(t, (int, np.integer)):
        return int(t)
    if isinstance(t, (float, np.floating)) and np.isfinite(t) and float(t).is_integer():
        return int(t)
    raise InputError(name, f"timestamp must be an integer number of microseconds, got {t!r}")


def _check_frame(frame, width: int, height: int, name: str) -> tuple[np.ndarray, float]:
    """(H, W) non-negative finite intensities -> (float32 view or copy, smallest value)."""
    a = np.asarray(frame)
    if a.shape != (height, width):
        hint = " (convert colour to grey first)" if a.ndim == 3 and a.shape[:2] == (height, width) else ""
        raise InputError(name, f"expected a ({height}, {width}) intensity frame (height, width), "
                         f"got shape {a.shape}{hint}")
    if a.dtype.kind not in "uif":
        raise InputError(name, f"intensities must be real numbers, got dtype {a.dtype}")
    a = a.astype(np.float32, copy=False)
    lo = a.min()
    if not lo >= 0:
        if np.isnan(lo) or np.isnan(a).any():
            y, x = np.argwhere(np.isnan(a))[0]
            raise InputError(name, f"intensity is NaN at pixel (x={x}, y={y})")
        y, x = np.unravel_index(int(np.argmin(a)), a.shape)
        raise InputError(name, f"intensity must be >= 0 (linear, not log), got {lo} at pixel (x={x}, y={y})")
    if not np.isfinite(a.max()):
        y, x = np.argwhere(~np.isfinite(a))[0]
        raise InputError(name, f"intensity is infinite at pixel (x={x}, y={y})")
    return a, float(lo)


# --------------------------------------------------------------------- simulator


class EventSimulator:
    """Streaming ESIM simulator for a ``width`` x ``height`` sensor (see module docstring).

    Args:
        width, height: sensor size [px].
        c_pos, c_neg: contrast thresholds for positive / negative events [log units].
        sigma_mismatch: std of the per-pixel threshold mismatch [log units], 0 = none.
        refractory_us: refractory period [us], 0 = none.
        log_eps: intensity below which the log becomes linear (see ``safe_log``),
            in the frames' units: 1e-3 suits frames in [0, 1]; scale it with them
            (e.g. 0.255 for [0, 255]).
        random_initial_reference: start each pixel's reference at a random phase.
        min_threshold: lower clamp of per-pixel thresholds [log units].
        seed: seeds the per-pixel draws (mismatch, initial phase); same seed, same events.

    Call ``reset(frame, t_us)`` once, then ``step(frame, t_us)`` (events) or
    ``step_to_tensor`` (spike tensor, no event list) per new frame; state carries across
    calls, so a long sequence can be fed chunk by chunk in bounded memory.
    """

    def __init__(self, width: int, height: int, *, c_pos: float = 0.18, c_neg: float = 0.18,
                 sigma_mismatch: float = 0.0, refractory_us: int = 0, log_eps: float = 1e-3,
                 random_initial_reference: bool = False, min_threshold: float = 0.01, seed: int = 0):
        self.width, self.height = int(width), int(height)
        if self.width <= 0 or self.height <= 0:
            raise InputError("width/height", f"sensor size must be positive, got {width}x{height}")
        for name, value in (("c_pos", c_pos), ("c_neg", c_neg), ("min_threshold", min_threshold), ("log_eps", log_eps)):
            if not (np.isfinite(value) and value > 0):
                raise InputError(name, f"must be a positive number, got {value}")
        if not (np.isfinite(sigma_mismatch) and sigma_mismatch >= 0):
            raise InputError("sigma_mismatch", f"must be >= 0, got {sigma_mismatch}")
        self.refractory_us = as_time_us(refractory_us, "refractory_us")
        if self.refractory_us < 0:
            raise InputError("refractory_us", f"must be >= 0, got {refractory_us}")
        self.c_pos, self.c_neg = float(c_pos), float(c_neg)
        self.sigma_mismatch = float(sigma_mismatch)
        self.log_eps = float(log_eps)
        self.random_initial_reference = bool(random_initial_reference)
        self.min_threshold = float(min_threshold)
        self.seed = seed
        n = self.width * self.height
        # One child stream per purpose: enabling one option does not change another's draws.
        g_mismatch, g_phase = (np.random.default_rng(s) for s in np.random.SeedSequence(seed).spawn(2))
        self._c_pos = np.full(n, self.c_pos)
        self._c_neg = np.full(n, self.c_neg)
        if self.sigma_mismatch > 0:
            z = g_mismatch.standard_normal((2, n))
            self._c_pos = np.maximum(self.c_pos + self.sigma_mismatch * z[0], self.min_threshold)
            self._c_neg = np.maximum(self.c_neg + self.sigma_mismatch * z[1], self.min_threshold)
        if self.min_threshold > min(self.c_pos, self.c_neg):
            self._c_pos = np.maximum(self._c_pos, self.min_threshold)
            self._c_neg = np.maximum(self._c_neg, self.min_threshold)
        self._phase = g_phase.random(n) if self.random_initial_reference else None
        self._ref = np.zeros(n)
        # float32 edges of each pixel's band (ref - C_neg, ref + C_pos), for a fast first pass.
        self._band_hi = np.zeros(n, dtype=np.float32)
        self._band_lo = np.zeros(n, dtype=np.float32)
        self._l_prev = np.zeros(n, dtype=np.float32)
        self._last_t = np.full(n, NO_EVENT_US, dtype=np.int64)
        self._t_prev: int | None = None
        # Scratch: flags and list of the pixels that may cross a level, the events of one step.
        self._active = np.empty(n, dtype=np.int32)
        self._flags = np.zeros((n + 7) // 8 * 8, dtype=np.uint8)
        self._buffers = _event_buffers(4096)

    # ---------------------------------------------------------------- views

    @property
    def t_us(self) -> int | None:
        """Time of the last sample [us] (None before ``reset``)."""
        return self._t_prev

    @property
    def c_pos_map(self) -> np.ndarray:
        """(H, W) per-pixel positive thresholds [log units] (a copy)."""
        return self._c_pos.reshape(self.height, self.width).copy()

    @property
    def c_neg_map(self) -> np.ndarray:
        """(H, W) per-pixel negative thresholds [log units] (a copy)."""
        return self._c_neg.reshape(self.height, self.width).copy()

    @property
    def reference_levels(self) -> np.ndarray:
        """(H, W) current reference log levels (a copy)."""
        return self._ref.reshape(self.height, self.width).copy()

    @property
    def min_thresholds(self) -> float:
        """The smallest per-pixel threshold of either polarity [log units]."""
        return float(min(self._c_pos.min(), self._c_neg.min()))

    # ------------------------------------------------------------- stepping

    def log_intensity(self, frame: np.ndarray, name: str = "frame") -> np.ndarray:
        """Validated (H, W) intensity frame -> (H, W) float32 ``safe_log`` of it."""
        a, lo = _check_frame(frame, self.width, self.height, name)
        return safe_log(a, self.log_eps, minimum=lo)

    def reset(self, frame: np.ndarray, t_us: int) -> None:
        """Start (or restart) at ``frame`` (H, W) sampled at ``t_us``; no events."""
        self._reset_log(self.log_intensity(frame), as_time_us(t_us, "t_us"))

    def step(self, frame: np.ndarray, t_us: int) -> np.ndarray:
        """Events between the previous sample and ``frame`` (H, W) at ``t_us`` (> previous).

        Returns the (N,) event array, time-ordered, all with ``t`` in ``(t_prev, t_us]``.
        """
        return self._step_log(self.log_intensity(frame), self._next_time(t_us))

    def step_to_tensor(self, frame: np.ndarray, t_us: int, tensor: np.ndarray, *, t0_us: int,
                       window_us: int = 33_333) -> int:
        """Like ``step`` but adds the events straight into ``tensor`` (bins, H, W) float32.

        An event at ``t`` with ``t0_us <= t < t0_us + window_us`` adds its polarity to
        ``tensor[(t - t0_us) * bins // window_us, y, x]``: the same numbers as
        ``rgbde.events.spike_tensor.spike_tensor`` of ``step``'s events. Returns the
        number of events emitted (inside the window or not).
        """
        t_us = self._next_time(t_us)
        log_frame = self.log_intensity(frame)
        t0_us = as_time_us(t0_us, "t0_us")
        window_us = as_time_us(window_us, "window_us")
        if window_us <= 0:
            raise InputError("window_us", f"must be > 0, got {window_us}")
        if not (isinstance(tensor, np.ndarray) and tensor.dtype == np.float32 and tensor.ndim == 3
                and tensor.shape[1:] == (self.height, self.width) and tensor.flags.c_contiguous):
            raise InputError("tensor", f"expected a C-contiguous float32 (bins, {self.height}, {self.width}) array, "
                             f"got {getattr(tensor, 'dtype', type(tensor))} {getattr(tensor, 'shape', '')}")
        n, _ = self._run(log_frame, t_us, _MODE_TENSOR, tensor=tensor, t0=t0_us, window=window_us)
        self._advance(log_frame, t_us)
        return n

    # ------------------------------------------------------------- internals

    def _reset_log(self, log_frame: np.ndarray, t_us: int) -> None:
        flat = log_frame.reshape(-1)
        self._l_prev = flat.copy()
        self._ref[:] = flat
        if self._phase is not None:
            # u ~ U(-C_pos, C_neg) keeps L_0 strictly between ref - C_neg and ref + C_pos.
            self._ref += -self._c_pos + self._phase * (self._c_pos + self._c_neg)
        _all_band_edges(self._ref, self._c_pos, self._c_neg, self._band_hi, self._band_lo)
        self._last_t.fill(NO_EVENT_US)
        self._t_prev = t_us

    def _next_time(self, t_us) -> int:
        if self._t_prev is None:
            raise InputError("step", "call reset(frame, t_us) before stepping the simulator")
        t_us = as_time_us(t_us, "t_us")
        if t_us <= self._t_prev:
            raise InputError("t_us", f"timestamps must strictly increase: got {t_us} us after {self._t_prev} us")
        return t_us

    def _run(self, log_frame, t_us, mode, *, out=(_EMPTY_U16, _EMPTY_U16, _EMPTY_I64, _EMPTY_I8), start=0,
             n_start=0, tensor=_DUMMY_TENSOR, t0=0, window=1) -> tuple[int, int]:
        bins = tensor.shape[0] if tensor.ndim == 3 else 1
        n, stop = _interval_kernel(log_frame.reshape(-1), self._l_prev, self._ref, self._band_hi,
                                   self._band_lo, self._last_t, self._c_pos,
                                   self._c_neg, self._t_prev, t_us - self._t_prev, self.refractory_us, mode,
                                   start, n_start, self._flags, self._active, *out, tensor.reshape(-1),
                                   bins, t0, window, self.width)
        return int(n), int(stop)

    def _advance(self, log_frame: np.ndarray, t_us: int) -> None:
        # The log frame is ours (made by log_intensity) and nobody writes to it: keep it, no copy.
        self._l_prev = log_frame.reshape(-1)
        self._t_prev = t_us

    def _grow(self, capacity: int, keep: int) -> None:
        """Scratch buffers for at least ``capacity`` events, keeping the first ``keep``."""
        old = self._buffers
        self._buffers = _event_buffers(capacity)
        for new, prev in zip(self._buffers, old):
            new[:keep] = prev[:keep]

    def _step_log(self, log_frame: np.ndarray, t_us: int) -> np.ndarray:
        """Events up to ``t_us`` given the validated log frame, time-ordered."""
        n_pixels = self.width * self.height
        start, n = 0, 0
        while True:
            n, stop = self._run(log_frame, t_us, _MODE_EVENTS, out=self._buffers, start=start, n_start=n)
            if stop == n_pixels:
                break
            # Out of room at pixel `stop`: grow by the rate seen so far and resume there.
            estimate = int(n / max(stop, 1) * n_pixels * 1.25) + 1024
            self._grow(max(estimate, 2 * len(self._buffers[0])), keep=n)
            start = stop
        t_base = self._t_prev
        self._advance(log_frame, t_us)
        x, y, t, p = (b[:n] for b in self._buffers)
        ev = np.empty(n, dtype=EVENT_DTYPE)
        span = t_us - t_base
        if 1 < n and span <= _COUNTING_SORT_MAX_US:  # (0 or 1 event: fields are contiguous, a second compile)
            _sort_events_by_time(x, y, t, p, n, t_base, span, ev["x"], ev["y"], ev["t"], ev["p"])
        else:
            # Written in pixel order, so a stable sort by time gives (t, pixel, crossing) order.
            order = np.argsort(t, kind="stable")
            for name, column in zip("xytp", (x, y, t, p)):
                ev[name] = column[order]
        return ev


def _event_buffers(capacity: int) -> tuple[np.ndarray, ...]:
    """Scratch columns x, y, t, p for ``capacity`` events."""
    return (np.empty(capacity, np.uint16), np.empty(capacity, np.uint16), np.empty(capacity, np.int64),
            np.empty(capacity, np.int8))


# --------------------------------------------------------------------- sequences


def _frames_and_times(frames, times_us) -> list[tuple[np.ndarray, int]]:
    times = [as_time_us(t, f"times_us[{i}]") for i, t in enumerate(times_us)]
    frames = list(frames) if not isinstance(frames, np.ndarray) else frames
    if len(frames) != len(times):
        raise InputError("times_us", f"need one timestamp per frame: {len(frames)} frames, {len(times)} timestamps")
    for i in range(1, len(times)):
        if times[i] <= times[i - 1]:
            raise InputError("times_us", f"timestamps must strictly increase: times_us[{i}] = {times[i]} us "
                             f"after times_us[{i - 1}] = {times[i - 1]} us")
    return list(zip(frames, times))


def simulate(frames: Iterable[np.ndarray] | np.ndarray, times_us, simulator: EventSimulator, *,
             reset: bool = True) -> np.ndarray:
    """Events of a frame sequence: (N, H, W) frames at ``times_us`` (N,) [us].

    With ``reset=True`` the first frame resets the simulator and the rest are stepped;
    with ``reset=False`` every frame is a step from the simulator's current state (feed a
    long sequence in chunks this way). Returns the time-ordered event array.
    """
    pairs = _frames_and_times(frames, times_us)
    chunks = []
    for k, (frame, t) in enumerate(pairs):
        if k == 0 and reset:
            simulator.reset(frame, t)
        else:
            chunks.append(simulator.step(frame, t))
    return np.concatenate(chunks) if chunks else np.zeros(0, dtype=EVENT_DTYPE)


def simulate_to_tensor(frames: Iterable[np.ndarray] | np.ndarray, times_us, simulator: EventSimulator, *,
                       t0_us: int, window_us: int = 33_333, bins: int = 9, reset: bool = True,
                       normalise_by: float | None = None) -> np.ndarray:
    """Spike tensor (bins, H, W) float32 of a frame sequence, without an event list.

    Equal to ``spike_tensor(simulate(frames, times_us, simulator), W, H, t0_us=t0_us,
    window_us=window_us, bins=bins)``; ``normalise_by`` divides the counts (None = raw).
    """
    if int(bins) <= 0:
        raise InputError("bins", f"must be > 0, got {bins}")
    tensor = np.zeros((int(bins), simulator.height, simulator.width), dtype=np.float32)
    for k, (frame, t) in enumerate(_frames_and_times(frames, times_us)):
        if k == 0 and reset:
            simulator.reset(frame, t)
        else:
            simulator.step_to_tensor(frame, t, tensor, t0_us=t0_us, window_us=window_us)
    if normalise_by is not None:
        if not normalise_by > 0:
            raise InputError("normalise_by", f"must be > 0, got {normalise_by}")
        tensor /= np.float32(normalise_by)
    return tensor


def simulate_adaptive(render_fn: Callable[[int], np.ndarray], t0_us: int, t1_us: int, simulator: EventSimulator, *,
                      max_log_change: float | None = None, min_dt_us: int = 1, max_dt_us: int = 10_000,
                      max_frames: int = 10_000, return_times: bool = False, reset: bool = True):
    """Events over ``[t0_us, t1_us]`` with ESIM's adaptive sampling of ``render_fn(t_us) -> (H, W)``.

    The next sample time is predicted so that no pixel's log intensity changes by more
    than ``max_log_change`` [log units] (default: half the smallest threshold): with
    ``rate = max |L_k - L_{k-1}| / (t_k - t_{k-1})`` from the last two samples, the next
    step is ``floor(max_log_change / rate)`` us, clamped to ``[min_dt_us, max_dt_us]``
    (``max_dt_us`` for the first step or a static image). A sample that overshoots the
    bound is rejected and the step halved (bisection) until it fits or reaches
    ``min_dt_us``, where it is accepted. The last sample is at ``t1_us``. With
    ``reset=True`` the simulator is reset at ``t0_us``; with ``reset=False`` it must already
    be at ``t0_us`` (its last sample) and carries on from its state, so consecutive calls
    over ``[t0, t1]``, ``[t1, t2]``, ... make one continuous event stream. Raises ``InputError`` if more than ``max_frames`` renders would be
    needed.

    Returns the events, or ``(events, times_us)`` with the accepted sample times (K,)
    when ``return_times`` is set.
    """
    t0_us, t1_us = as_time_us(t0_us, "t0_us"), as_time_us(t1_us, "t1_us")
    min_dt_us, max_dt_us = as_time_us(min_dt_us, "min_dt_us"), as_time_us(max_dt_us, "max_dt_us")
    if t1_us <= t0_us:
        raise InputError("t1_us", f"must be after t0_us = {t0_us} us, got {t1_us} us")
    if not 1 <= min_dt_us <= max_dt_us:
        raise InputError("min_dt_us/max_dt_us", f"need 1 <= min_dt_us <= max_dt_us, got {min_dt_us}, {max_dt_us}")
    bound = 0.5 * simulator.min_thresholds if max_log_change is None else float(max_log_change)
    if not bound > 0:
        raise InputError("max_log_change", f"must be > 0, got {max_log_change}")
    renders = 0

    def render(t):
        nonlocal renders
        renders += 1
        if renders > max_frames:
            raise InputError("max_frames", f"adaptive sampling needs more than {max_frames} renders over "
                             f"[{t0_us}, {t1_us}] us; raise max_frames or min_dt_us")
        return simulator.log_intensity(render_fn(t), name=f"render_fn({t})")

    if reset:
        l_prev = render(t0_us)
        simulator._reset_log(l_prev, t0_us)
    else:
        if simulator.t_us != t0_us:
            raise InputError("t0_us", f"reset=False needs the simulator at t0_us = {t0_us} us; "
                             f"its last sample is at {simulator.t_us} us")
        l_prev = simulator._l_prev.reshape(simulator.height, simulator.width)
    t, rate, times, chunks = t0_us, 0.0, [t0_us], []
    while t < t1_us:
        dt = max_dt_us if rate <= 0 else int(min(max(np.floor(bound / rate), min_dt_us), max_dt_us))
        dt = min(dt, t1_us - t)
        while True:
            l_new = render(t + dt)
            change = float(np.max(np.abs(l_new - l_prev)))
            if change <= bound or dt <= min_dt_us:
                break
            dt = max(min_dt_us, dt // 2)
        chunks.append(simulator._step_log(l_new, t + dt))
        rate = change / dt
        t += dt
        l_prev = l_new
        times.append(t)
    events = np.concatenate(chunks)
    return (events, np.asarray(times, dtype=np.int64)) if return_times else events


__all__ = [
    "EventSimulator",
    "NO_EVENT_US",
    "as_time_us",
    "safe_log",
    "simulate",
    "simulate_adaptive",
    "simulate_to_tensor",
]
