"""Event Spike Tensor (Gehrig et al., ICCV 2019, as the RGB-D-E paper uses it) and its crop.

The tensor of a window ``[t0, t0 + window)`` [us] has ``bins`` equal time bins; voxel
``(b, y, x)`` holds the number of positive minus negative events of pixel ``(x, y)``
in bin ``b = floor((t - t0) * bins / window)`` (integer arithmetic, clamped to
``bins - 1``). Every event of the half-open window counts: ``t0`` and
``t0 + window - 1`` are in, ``t0 + window`` is not (the authors' code silently dropped
the last ~3 ms; tonic's ``ToFrame`` takes its bins from the first and last event).
The paper uses 9 bins over 33 ms, crops the sensor to the projected 0.207 m box,
resizes bilinearly to 150 x 150 and divides by the largest voxel seen in training
(``normalise_by``).

Convention (``rgbde.geometry.crop``): pixel ``i`` is centred on coordinate ``i``; a crop
window's ``left``/``top`` are outer edges; output pixel ``u'`` samples input position
``left + (u' + 0.5) * side / out_size``; outside the sensor is 0.

Example:
    >>> from rgbde.events.array import make_events
    >>> ev = make_events([1, 1, 2], [0, 0, 1], [0, 10, 33_332], [1, -1, 1])
    >>> est = spike_tensor(ev, 4, 3, t0_us=0)
    >>> est.shape, float(est[0, 0, 1]), float(est[8, 1, 2])
    ((9, 3, 4), 0.0, 1.0)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rgbde.errors import InputError
from rgbde.events.array import EVENT_DTYPE, validate_events
from rgbde.events.simulator import as_time_us
from rgbde.geometry.crop import CropWindow

PAPER_WINDOW_US = 33_333
PAPER_BINS = 9
PAPER_CROP_SIZE = 150


# ------------------------------------------------------------------------ kernels


@njit(cache=True, nogil=True)
def _first_at_or_after(t, value):  # pragma: no cover - numba
    """Index of the first ``t[i] >= value`` in sorted ``t`` (binary search, no copy of a strided view)."""
    lo, hi = 0, t.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if t[mid] < value:
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(cache=True, nogil=True, inline="always")
def _bin_views(x, y, p, t, t0, window, bins, b):  # pragma: no cover - numba
    """The columns cut to the events of bin ``b``: ``d = t - t0`` with ``d * bins // window == b``.

    For integer ``d`` that is ``ceil(b * window / bins) <= d < ceil((b + 1) * window / bins)``;
    events are sorted, so two binary searches find them. Loops then run over ``range(n)``,
    for which numba drops its negative-index check (3x faster than ``range(lo, hi)``).
    """
    lo = _first_at_or_after(t, t0 + (b * window + bins - 1) // bins)
    hi = _first_at_or_after(t, t0 + ((b + 1) * window + bins - 1) // bins)
    return x[lo:hi], y[lo:hi], p[lo:hi]


# Explicit signatures with any-layout ("A") columns: fields of a structured array are
# strided, except for 0 or 1 events, which numpy calls contiguous; one compiled version
# serves both instead of two.
_COLS = "uint16[:], uint16[:], int64[:]"


@njit(f"UniTuple(int64, 2)({_COLS}, int64, int64)", cache=True, nogil=True)
def _check_events(x, y, t, width, height):  # pragma: no cover - numba
    """First problem as (code, index): 0 ok, 1 unsorted time, 2 x outside, 3 y outside."""
    for i in range(t.shape[0]):
        if i > 0 and t[i] < t[i - 1]:
            return 1, i
        if x[i] >= width:
            return 2, i
        if y[i] >= height:
            return 3, i
    return np.int64(0), np.int64(-1)


@njit(f"int64({_COLS}, int8[:], int64, int64, float32[:, :, ::1])", cache=True, nogil=True)
def _bin_events(x, y, t, p, t0, window, tensor):  # pragma: no cover - numba
    """Add the polarities of events in ``[t0, t0 + window)`` to ``tensor`` (bins, H, W), bin by bin.

    Events must be sorted by ``t`` and inside the tensor (checked by the caller).
    """
    n = 0
    bins = tensor.shape[0]
    for b in range(bins):
        xb, yb, pb = _bin_views(x, y, p, t, t0, window, bins, b)
        plane = tensor[b]
        for i in range(xb.shape[0]):
            plane[yb[i], xb[i]] += pb[i]
        n += xb.shape[0]
    return n


@njit(cache=True, nogil=True)
def _resample(src, ix, wx, iy, wy, out):  # pragma: no cover - numba
    """Bilinear resampling: ``out[b, v, u] = sum_a wy[v, a] sum_c wx[u, c] src[b, iy[v, a], ix[u, c]]``.

    ``ix``/``iy`` (n, 2) hold the two source pixels of each output column/row and
    ``wx``/``wy`` their weights (0 outside the sensor; such taps are skipped). Rows then
    columns, in float64.
    """
    bins = src.shape[0]
    n_v, n_u = out.shape[1], out.shape[2]
    # The source rows the output uses.
    r_lo, r_hi = src.shape[1], -1
    for v in range(n_v):
        for a in range(2):
            if wy[v, a] != 0.0:
                r_lo = min(r_lo, iy[v, a])
                r_hi = max(r_hi, iy[v, a])
    if r_hi < r_lo:
        out[:] = 0.0
        return
    rows = np.zeros((r_hi - r_lo + 1, n_u))
    for b in range(bins):
        for r in range(r_hi - r_lo + 1):
            for u in range(n_u):
                part = 0.0
                for c in range(2):
                    if wx[u, c] != 0.0:
                        part += wx[u, c] * src[b, r_lo + r, ix[u, c]]
                rows[r, u] = part
        for v in range(n_v):
            for u in range(n_u):
                acc = 0.0
                for a in range(2):
                    if wy[v, a] != 0.0:
                        acc += wy[v, a] * rows[iy[v, a] - r_lo, u]
                out[b, v, u] = acc


# --------------------------------------------------------------------- public API


def _columns(events: np.ndarray, where: str):
    """Field views (x, y, t, p) of an event array; converts other dtypes once."""
    events = np.asarray(events)
    if events.dtype != EVENT_DTYPE:
        events = validate_events(events, where)
    return events["x"], events["y"], events["t"], events["p"]


def _check(events_cols, width: int, height: int, where: str) -> None:
    x, y, t, _ = events_cols
    code, i = _check_events(x, y, t, int(width), int(height))
    if code == 1:
        raise InputError(where, f"event timestamps are not sorted: event {i} has t = {t[i]} us < {t[i - 1]} us")
    if code == 2:
        raise InputError(where, f"event {i} has x = {x[i]} outside the sensor width {width}")
    if code == 3:
        raise InputError(where, f"event {i} has y = {y[i]} outside the sensor height {height}")


def _window_args(t0_us, window_us, bins):
    t0 = as_time_us(t0_us, "t0_us")
    window = as_time_us(window_us, "window_us")
    if window <= 0:
        raise InputError("window_us", f"must be > 0, got {window_us}")
    if int(bins) != bins or bins <= 0:
        raise InputError("bins", f"must be a positive integer, got {bins}")
    return t0, window, int(bins)


def _normalise(tensor: np.ndarray, normalise_by) -> np.ndarray:
    if normalise_by is not None:
        if not normalise_by > 0:
            raise InputError("normalise_by", f"must be > 0, got {normalise_by}")
        tensor /= np.float32(normalise_by)
    return tensor


def spike_tensor(events: np.ndarray, width: int, height: int, *, t0_us: int, window_us: int = PAPER_WINDOW_US,
                 bins: int = PAPER_BINS, normalise_by: float | None = None,
                 out: np.ndarray | None = None) -> np.ndarray:
    """Event Spike Tensor (bins, height, width) float32 of the events in ``[t0_us, t0_us + window_us)``.

    Args:
        events: (N,) event array sorted by ``t`` (checked), inside the sensor (checked).
        width, height: sensor size [px].
        t0_us, window_us: the window [us]; bin ``b`` covers
            ``[t0 + b * window / bins, t0 + (b + 1) * window / bins)``.
        bins: number of time bins (the paper: 9).
        normalise_by: divide the counts by this (the paper: the largest voxel seen in
            training); None keeps raw counts.
        out: add into this C-contiguous (bins, height, width) float32 array instead of a
            new one (e.g. noise events into a simulated tensor); it is returned, and
            ``normalise_by`` then divides all of it.

    Returns:
        (bins, height, width) float32: positive minus negative counts (then normalised).
    """
    t0, window, bins = _window_args(t0_us, window_us, bins)
    cols = _columns(events, "events")
    _check(cols, width, height, "events")
    if out is None:
        out = np.zeros((bins, int(height), int(width)), dtype=np.float32)
    elif not (isinstance(out, np.ndarray) and out.dtype == np.float32 and out.shape == (bins, height, width)
              and out.flags.c_contiguous):
        raise InputError("out", f"expected a C-contiguous float32 ({bins}, {height}, {width}) array, "
                         f"got {getattr(out, 'dtype', type(out))} {getattr(out, 'shape', '')}")
    _bin_events(*cols, t0, window, out)
    return _normalise(out, normalise_by)


def _axis_taps(start: float, side: float, out_size: int, size: int):
    """Source pixels (out_size, 2) int64 and bilinear weights (out_size, 2) float64 along one axis."""
    pos = start + (np.arange(out_size) + 0.5) * (side / out_size)
    i0 = np.floor(pos).astype(np.int64)
    f = pos - i0
    idx = np.stack([i0, i0 + 1], axis=1)
    w = np.stack([1.0 - f, f], axis=1)
    inside = (idx >= 0) & (idx < size)
    w = np.where(inside, w, 0.0)
    idx = np.clip(idx, 0, size - 1)
    return idx, w


def _crop_taps(window: CropWindow, out_size: int, width: int, height: int):
    if not isinstance(window, CropWindow):
        raise InputError("window", f"expected a rgbde.geometry.CropWindow, got {type(window).__name__}")
    if not (np.isfinite([window.left, window.top, window.side]).all() and window.side > 0):
        raise InputError("window", f"crop window must be finite with a positive side, got {window}")
    if int(out_size) != out_size or out_size <= 0:
        raise InputError("out_size", f"must be a positive integer, got {out_size}")
    ix, wx = _axis_taps(window.left, window.side, int(out_size), width)
    iy, wy = _axis_taps(window.top, window.side, int(out_size), height)
    return ix, wx, iy, wy


def crop_tensor(tensor: np.ndarray, window: CropWindow, out_size: int = PAPER_CROP_SIZE) -> np.ndarray:
    """Bilinear crop-and-resize of a (bins, H, W) tensor to (bins, out_size, out_size) float32.

    Same convention as ``rgbde.geometry.crop_resize`` (output pixel ``u'`` samples input
    position ``window.left + (u' + 0.5) * window.side / out_size``, 0 outside the
    sensor), with exact float weights where OpenCV rounds sample positions to 1/32 px.
    """
    t = np.asarray(tensor)
    if t.ndim != 3:
        raise InputError("tensor", f"expected a (bins, H, W) array, got shape {t.shape}")
    t = np.ascontiguousarray(t, dtype=np.float32)
    ix, wx, iy, wy = _crop_taps(window, out_size, t.shape[2], t.shape[1])
    out = np.empty((t.shape[0], int(out_size), int(out_size)), dtype=np.float32)
    _resample(t, ix, wx, iy, wy, out)
    return out


def cropped_spike_tensor(events: np.ndarray, width: int, height: int, window: CropWindow, *, t0_us: int,
                         window_us: int = PAPER_WINDOW_US, bins: int = PAPER_BINS,
                         out_size: int = PAPER_CROP_SIZE, normalise_by: float | None = None) -> np.ndarray:
    """Events -> cropped (bins, out_size, out_size) float32 tensor: ``crop_tensor(spike_tensor(...))``.

    Binning the whole sensor bin by bin (about 1 ns per event) then resampling the
    crop beats binning only the crop's pixels, whose per-event test of the crop bounds
    costs more than it saves; so this is exactly full-then-crop, then normalised.
    """
    full = spike_tensor(events, width, height, t0_us=t0_us, window_us=window_us, bins=bins)
    return _normalise(crop_tensor(full, window, out_size), normalise_by)


def random_crop_offset(rng: np.random.Generator, sigma_px: float = 25.0) -> tuple[float, float]:
    """The paper's crop-centre augmentation: an offset (du, dv) [px] to apply as ``window.shifted(du, dv)``.

    The paper gives the displacement's *magnitude* as N(0, 25) px; we take
    ``|N(0, sigma_px)|`` (a half-normal, mean ~0.8 sigma) in a direction uniform on the
    circle, i.e. two draws from ``rng``: magnitude then angle.
    """
    magnitude = abs(float(rng.normal(0.0, sigma_px)))
    angle = float(rng.uniform(0.0, 2.0 * np.pi))
    return magnitude * np.cos(angle), magnitude * np.sin(angle)


__all__ = [
    "PAPER_BINS",
    "PAPER_CROP_SIZE",
    "PAPER_WINDOW_US",
    "crop_tensor",
    "cropped_spike_tensor",
    "random_crop_offset",
    "spike_tensor",
]
