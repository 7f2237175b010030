"""Device clocks mapped onto the host clock, online: a robust linear fit (offset and drift).

Every packet a live source delivers carries a **device timestamp** (the
Kinect's device clock, the DAVIS's event clock) and is stamped with its
**arrival time** on the host (``host_now_us``: ``time.monotonic_ns``, which
never jumps). Arrival = device time mapped to the host + transport latency,
and the latency is jittered and sometimes much longer (a USB transfer that
waited, a scheduler that did not wake the reader). ``OnlineClockFit`` fits

    host_us = device_us + offset_us + drift * (device_us - ref_device_us)

to the pairs it is given: an initial resistant line (the medians of the first
and last thirds), then least squares on the pairs whose residual is within
``reject_sigma`` robust standard deviations (1.4826 MAD), repeated until the
inliers do not change. ``drift`` is dimensionless (50 ppm = 5e-5: the device
clock runs 50 us per second slow against the host). The offset includes the
median transport latency: a mapped time is when the host typically *receives*
what the device stamped, which is what a live consumer waits for.

Long runs keep their span: when ``max_samples`` pairs are held, every other
one is let go (the density halves, the first and the newest pairs stay), so
the drift is measured over the whole run at a bounded cost per refit.

``RigClock`` relates the two devices: a frame's time on the **event clock**
(the time base of tracking and of ``rgbde convert``, ``docs/recordings.md``)
is ``device_t_us + offset_us`` when the rig file gives a calibrated
``sync.offset_us`` (plus its drift term when it also gives ``sync.drift_ppm``,
``rgbde calibrate sync --imu``: ``SyncSpec.event_time_us``), else the Kinect
time carried through the host clock to the event clock by the two fits.
"""

from __future__ import annotations

import threading
import time
from dataclasses import asdict, dataclass

import numpy as np

from rgbde.errors import InputError

#: Residuals beyond this many robust standard deviations are outliers of the fit.
REJECT_SIGMA = 3.0
#: Floor of the robust standard deviation [us]: below it the arrival jitter is not measurable.
MIN_SIGMA_US = 1.0
MAD_TO_SIGMA = 1.4826


def host_now_us() -> int:
    """The host clock [us]: monotonic, never adjusted; what arrivals are stamped with."""
    return time.monotonic_ns() // 1000


@dataclass(frozen=True)
class ClockMapping:
    """``host_us = device_us + offset_us + drift * (device_us - ref_device_us)``; times [us], drift unitless."""

    offset_us: float
    drift: float
    ref_device_us: int
    residual_sigma_us: float  # robust standard deviation of the inliers' residuals
    num_samples: int
    num_inliers: int

    def host_us(self, device_us):
        """Device time(s) [us] -> host time(s) [us] (int64)."""
        d = np.asarray(device_us, dtype=np.int64)
        rel = (d - self.ref_device_us).astype(np.float64)
        return d + np.rint(self.offset_us + self.drift * rel).astype(np.int64)

    def device_us(self, host_us):
        """Host time(s) [us] -> device time(s) [us] (int64), the inverse of ``host_us``."""
        h = np.asarray(host_us, dtype=np.int64)
        rel = (h - self.ref_device_us).astype(np.float64) - self.offset_us
        return self.ref_device_us + np.rint(rel / (1.0 + self.drift)).astype(np.int64)

    @property
    def drift_ppm(self) -> float:
        return float(self.drift * 1e6)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["drift_ppm"] = self.drift_ppm
        return d

    @classmethod
    def from_dict(cls, d: dict, where: str = "clock mapping") -> ClockMapping:
        try:
            return cls(float(d["offset_us"]), float(d["drift"]), int(d["ref_device_us"]),
                       float(d["residual_sigma_us"]), int(d["num_samples"]), int(d["num_inliers"]))
        except (KeyError, TypeError, ValueError) as exc:
            raise InputError(where, f"is not a clock mapping ({exc})") from None


def fit_clock(device_us, host_us, *, reject_sigma: float = REJECT_SIGMA, max_iter: int = 10) -> ClockMapping:
    """Robust linear fit of ``host_us`` against ``device_us`` (both (N,) [us], N >= 1); see the module docstring.

    One pair gives the offset alone (drift 0); two or more the offset and drift.

    Example:
        >>> d = np.arange(0, 10_000_000, 33_333)
        >>> m = fit_clock(d, d + 5_000 + np.rint(d * 50e-6).astype(np.int64))   # 5 ms offset, 50 ppm
        >>> round(m.offset_us), round(m.drift_ppm)
        (5000, 50)
    """
    d = np.asarray(device_us, dtype=np.int64)
    h = np.asarray(host_us, dtype=np.int64)
    if d.shape != h.shape or d.ndim != 1 or d.size == 0:
        raise InputError("clock samples", f"need matching (N,) device and host times, got {d.shape} and {h.shape}")
    ref = int(d[0])
    x = (d - ref).astype(np.float64)
    base = int(np.median(h - d))  # offsets between clocks reach 1e15 us: fit about an integer base
    y = (h - d - base).astype(np.float64)  # offset - base + drift * x + latency
    n = d.size
    if n < 3 or np.ptp(x) == 0:
        med = float(np.median(y))
        sigma = max(MIN_SIGMA_US, MAD_TO_SIGMA * float(np.median(np.abs(y - med))))
        return ClockMapping(base + med, 0.0, ref, sigma, n, n)
    # Resistant start: a line through the medians of the first and the last third (by device time).
    order = np.argsort(x, kind="stable")
    k = max(1, n // 3)
    lo, hi = order[:k], order[-k:]
    x_lo, x_hi = np.median(x[lo]), np.median(x[hi])
    slope = 0.0 if x_hi == x_lo else (np.median(y[hi]) - np.median(y[lo])) / (x_hi - x_lo)
    icept = float(np.median(y - slope * x))
    inliers = np.ones(n, dtype=bool)
    sigma = MIN_SIGMA_US
    for _ in range(max_iter):
        r = y - (icept + slope * x)
        sigma = max(MIN_SIGMA_US, MAD_TO_SIGMA * float(np.median(np.abs(r - np.median(r)))))
        new = np.abs(r) <= reject_sigma * sigma
        if new.sum() < 2:
            break
        slope, icept = np.polyfit(x[new], y[new], 1)
        if np.array_equal(new, inliers):
            break
        inliers = new
    return ClockMapping(base + float(icept), float(slope), ref, float(sigma), int(n), int(inliers.sum()))


class OnlineClockFit:
    """Device/host time pairs as they arrive; ``mapping`` is the fit of the pairs so far (refit when asked).

    Thread-safe: a source thread ``add``s while the consumer reads ``mapping``.
    """

    def __init__(self, name: str, *, max_samples: int = 4096, reject_sigma: float = REJECT_SIGMA):
        if max_samples < 8:
            raise InputError("max_samples", f"must be at least 8, got {max_samples}")
        self.name = name
        self.max_samples = int(max_samples)
        self.reject_sigma = float(reject_sigma)
        self._device = np.zeros(self.max_samples, dtype=np.int64)
        self._host = np.zeros(self.max_samples, dtype=np.int64)
        self._n = 0
        self.total = 0  # pairs ever added
        self._mapping: ClockMapping | None = None
        self._lock = threading.Lock()

    def add(self, device_us: int, host_us: int) -> None:
        with self._lock:
            if self._n == self.max_samples:  # thin out: keep every other pair, and the newest
                keep = np.r_[np.arange(0, self._n - 1, 2), self._n - 1]
                m = keep.size
                self._device[:m], self._host[:m] = self._device[keep], self._host[keep]
                self._n = m
            self._device[self._n], self._host[self._n] = int(device_us), int(host_us)
            self._n += 1
            self.total += 1
            self._mapping = None

    def __len__(self) -> int:
        return self._n

    @property
    def mapping(self) -> ClockMapping | None:
        """The current fit, or None before the first pair."""
        with self._lock:
            if self._mapping is None and self._n:
                self._mapping = fit_clock(self._device[:self._n], self._host[:self._n],
                                          reject_sigma=self.reject_sigma)
            return self._mapping

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the pairs held: (device_us, host_us)."""
        with self._lock:
            return self._device[:self._n].copy(), self._host[:self._n].copy()


class RigClock:
    """Kinect device time -> event-clock time, by the rig's calibrated offset or through the host clock."""

    def __init__(self, kinect: OnlineClockFit, events: OnlineClockFit, *, offset_us: int | None = None,
                 sync=None):
        """``sync``: the rig file's ``SyncSpec``; when it gives ``offset_us`` it maps the frames (with its drift)."""
        self.kinect = kinect
        self.events = events
        self.sync = sync if sync is not None and sync.offset_us is not None else None
        self.offset_us = int(self.sync.offset_us) if self.sync is not None else (
            None if offset_us is None else int(offset_us))

    @property
    def rule(self) -> str:
        if self.sync is not None and self.sync.drift_ppm is not None:
            return "rig sync.offset_us and sync.drift_ppm"
        return "rig sync.offset_us" if self.offset_us is not None else "host clock fits"

    def ready(self) -> bool:
        return self.offset_us is not None or (self.kinect.mapping is not None and self.events.mapping is not None)

    def event_us(self, kinect_device_us: int) -> int:
        """The event-clock time [us] of a Kinect device time."""
        if self.sync is not None:
            return int(self.sync.event_time_us(int(kinect_device_us)))
        if self.offset_us is not None:
            return int(kinect_device_us) + self.offset_us
        mk, me = self.kinect.mapping, self.events.mapping
        if mk is None or me is None:
            raise InputError("clock", "no event packet has arrived yet: frames cannot be put on the event clock")
        return int(me.device_us(mk.host_us(int(kinect_device_us))))

    def to_dict(self) -> dict:
        mk, me = self.kinect.mapping, self.events.mapping
        return {"rule": self.rule, "offset_us": self.offset_us,
                "kinect": None if mk is None else mk.to_dict(), "events": None if me is None else me.to_dict(),
                "host_clock": "time.monotonic_ns / 1000 [us]",
                "host_epoch_minus_monotonic_us": time.time_ns() // 1000 - host_now_us()}


__all__ = ["ClockMapping", "OnlineClockFit", "RigClock", "fit_clock", "host_now_us"]
