"""Clock offset and linear drift between the Kinect and the DAVIS from their gyroscopes.

Both IMUs sit on one rigid rig, so they measure one angular velocity, each in its
own axes: the **magnitude** ``|omega|`` is the same signal on both clocks, whatever
the mounting. With the clock model (Kinect device time ``t_k``, DAVIS time ``t_d``)

    t_d = t_k + offset_us + drift_ppm * 1e-6 * (t_k - ref_kinect_us)

``synchronise_imus`` finds the parameters in three steps:

1. both magnitudes are resampled on a ``rate_hz`` grid of their own clock;
2. a global offset: the normalised cross-correlation over every lag at which the
   two streams overlap by at least ``min_overlap_s`` (FFT); its peak, refined to a
   fraction of a sample by a parabola through the three best lags;
3. the drift: in windows of ``window_s`` along the Kinect stream, the local offset
   (the correlation peak within ``search_ms`` of the global one, refined the same
   way) with its standard deviation from the peak's curvature and the signals'
   noise; a weighted line through the local offsets gives ``offset_us`` at
   ``ref_kinect_us`` and ``drift_ppm``, their standard deviations from the fit's
   covariance (scaled by the reduced chi-square when it exceeds 1).

Windows where the rig is still (``|omega|`` varies by less than ``min_motion_rad_s``)
or whose correlation peak is below ``min_correlation`` are reported and left out.

Times in microseconds, angular velocity in rad/s, drift in parts per million
(1 ppm = 1 us per second).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rgbde.errors import InputError, check_shape
from rgbde.geometry.conventions import US_PER_S, ratio_from_ppm, s_from_ms, s_from_us


@dataclass(frozen=True)
class ImuSamples:
    """IMU samples of one device: ``t_us`` (N,) int64 on its clock, ``gyro_rad_s`` (N, 3), ``acc_m_s2`` (N, 3)."""

    t_us: np.ndarray
    gyro_rad_s: np.ndarray
    acc_m_s2: np.ndarray
    clock: str = ""
    source: str = ""

    def __post_init__(self):
        t = np.asarray(self.t_us, dtype=np.int64)
        check_shape("gyro_rad_s", np.asarray(self.gyro_rad_s), (t.size, 3))
        check_shape("acc_m_s2", np.asarray(self.acc_m_s2), (t.size, 3))
        if t.size and np.any(np.diff(t) < 0):
            raise InputError(self.source or "imu", "IMU timestamps are not sorted")
        object.__setattr__(self, "t_us", t)

    @property
    def span_us(self) -> tuple[int, int]:
        return (int(self.t_us[0]), int(self.t_us[-1])) if self.t_us.size else (0, 0)

    def angular_speed(self) -> np.ndarray:
        """(N,) ``|omega|`` [rad/s]."""
        return np.linalg.norm(np.asarray(self.gyro_rad_s, np.float64), axis=1)


@dataclass(frozen=True)
class ImuSyncResult:
    """Offset and drift of the DAVIS clock against the Kinect device clock (see the module docstring)."""

    offset_us: float
    offset_std_us: float
    drift_ppm: float
    drift_std_ppm: float | None
    ref_kinect_us: int
    global_offset_us: float
    global_correlation: float
    windows: list = field(default_factory=list)
    residual_rms_us: float | None = None
    warnings: list = field(default_factory=list)

    def davis_time_us(self, t_kinect_us):
        """Kinect device time -> DAVIS time [us] (float)."""
        t = np.asarray(t_kinect_us, np.float64)
        return t + self.offset_us + ratio_from_ppm(self.drift_ppm) * (t - self.ref_kinect_us)

    def rig_sync(self) -> dict:
        """The rig file's ``sync`` entry: ``offset_us`` (integer) and the drift."""
        return {"offset_us": int(round(self.offset_us)), "drift_ppm": float(self.drift_ppm),
                "ref_device_us": int(self.ref_kinect_us)}

    def to_dict(self) -> dict:
        return {"method": "imu", "offset_us": self.offset_us, "offset_std_us": self.offset_std_us,
                "drift_ppm": self.drift_ppm, "drift_std_ppm": self.drift_std_ppm,
                "ref_kinect_us": self.ref_kinect_us,
                "model": "t_davis_us = t_kinect_us + offset_us + drift_ppm * 1e-6 * (t_kinect_us - ref_kinect_us)",
                "global_offset_us": self.global_offset_us, "global_correlation": self.global_correlation,
                "residual_rms_us": self.residual_rms_us, "windows": self.windows, "warnings": list(self.warnings),
                "rig_sync": self.rig_sync()}


def _resample(imu: ImuSamples, dt_us: float) -> tuple[float, np.ndarray]:
    t0 = float(imu.t_us[0])
    grid = np.arange(t0, float(imu.t_us[-1]), dt_us)
    return t0, np.interp(grid, imu.t_us.astype(np.float64), imu.angular_speed())


def _parabola(c_m: float, c_0: float, c_p: float) -> tuple[float, float]:
    """Sub-sample peak position (in samples, relative to the middle) and curvature of three samples."""
    denom = c_m - 2 * c_0 + c_p
    if denom >= 0:
        return 0.0, 0.0
    return 0.5 * (c_m - c_p) / denom, -denom


def _ncc_at(a: np.ndarray, b: np.ndarray, lags: np.ndarray) -> np.ndarray:
    """Normalised correlation of ``a`` with ``b[i + lag]`` for each lag (``b`` long enough for every lag)."""
    out = np.empty(lags.size)
    n = a.size
    az = a - a.mean()
    na = np.sqrt(az @ az)
    for k, lag in enumerate(lags):
        seg = b[lag:lag + n]
        sz = seg - seg.mean()
        d = na * np.sqrt(sz @ sz)
        out[k] = az @ sz / d if d > 0 else 0.0
    return out


def synchronise_imus(kinect: ImuSamples, davis: ImuSamples, *, rate_hz: float = 1000.0, window_s: float = 10.0,
                     min_overlap_s: float = 10.0, search_ms: float = 20.0, min_correlation: float = 0.6,
                     min_motion_rad_s: float = 0.1, ref_kinect_us: int = 0) -> ImuSyncResult:
    """Offset and drift of the DAVIS clock against the Kinect's (see the module docstring)."""
    for imu, name in ((kinect, "Kinect"), (davis, "DAVIS")):
        if imu.t_us.size < 10:
            raise InputError(imu.source or name, f"the {name} IMU has {imu.t_us.size} samples; need a recording "
                                                 "with the IMU on")
    dt = US_PER_S / rate_hz
    tk0, ak = _resample(kinect, dt)
    td0, ad = _resample(davis, dt)
    n_min = int(min(min_overlap_s * rate_hz, 0.5 * min(ak.size, ad.size)))
    if min(ak.size, ad.size) * dt < 2e6:
        raise InputError(kinect.source if ak.size < ad.size else davis.source,
                         f"the IMU streams are too short ({s_from_us(ak.size * dt):.1f} s, {s_from_us(ad.size * dt):.1f} s) "
                         "to correlate: record at least 10 s of the rig waved by hand")
    # global: NCC over all lags with enough overlap (FFT for the products, cumulative sums for the norms)
    n = ak.size + ad.size
    nfft = 1 << int(np.ceil(np.log2(n)))
    akz, adz = ak - ak.mean(), ad - ad.mean()
    corr = np.fft.irfft(np.conj(np.fft.rfft(akz, nfft)) * np.fft.rfft(adz, nfft), nfft)
    lags = np.arange(-(ak.size - 1), ad.size)  # davis index j = i + lag
    c = np.concatenate([corr[nfft - (ak.size - 1):], corr[:ad.size]])
    overlap = np.minimum(ak.size, ad.size - lags) - np.maximum(0, -lags)
    overlap = np.minimum(np.minimum(ak.size + lags, ad.size), overlap)
    ok = overlap >= n_min
    if not ok.any():
        raise InputError(davis.source, "the IMU streams cannot overlap by the minimum time")
    norm = np.sqrt(np.sum(akz ** 2) * np.sum(adz ** 2)) * (overlap / np.maximum(1, min(ak.size, ad.size)))
    score = np.where(ok, c / np.maximum(norm, 1e-12), -np.inf)
    best = int(np.argmax(score))
    lag0 = int(lags[best])
    # the exact NCC around the coarse peak (the FFT score is an approximation of it)
    i0, i1 = max(0, -lag0), min(ak.size, ad.size - lag0)
    near = np.arange(lag0 - 5, lag0 + 6)
    seg_a = ak[i0 + 5:i1 - 5]
    exact = _ncc_at(seg_a, ad, near + i0 + 5)
    k = int(np.argmax(exact))
    if exact[k] < min_correlation:
        raise InputError(davis.source, f"its IMU shares no motion with {kinect.source or 'the Kinect IMU'} (best "
                                       f"correlation {exact[k]:.2f} < {min_correlation}): the streams do not "
                                       "overlap in time, or the rig did not rotate")
    frac, _ = _parabola(*exact[k - 1:k + 2]) if 0 < k < near.size - 1 else (0.0, 0.0)
    lag_global = float(near[k]) + frac
    global_offset = td0 - tk0 + lag_global * dt
    # windows along the Kinect stream
    n_win = int(window_s * rate_hz)
    half = int(np.ceil(s_from_ms(search_ms) * rate_hz))
    windows, warnings = [], []
    for start in range(0, ak.size - n_win + 1, n_win):
        seg = ak[start:start + n_win]
        t_mid = tk0 + (start + n_win / 2) * dt
        entry = {"t_kinect_us": float(t_mid)}
        centre = start + lag_global
        lo = int(np.floor(centre)) - half
        if lo < 0 or lo + 2 * half + n_win >= ad.size:
            entry.update(used=False, reason="outside the DAVIS stream")
            windows.append(entry)
            continue
        if np.std(seg) < min_motion_rad_s:
            entry.update(used=False, reason=f"rig still (|omega| std {np.std(seg):.3f} rad/s)")
            windows.append(entry)
            continue
        cand = np.arange(lo, lo + 2 * half + 1)
        r = _ncc_at(seg, ad, cand)
        j = int(np.argmax(r))
        if r[j] < min_correlation or j == 0 or j == cand.size - 1:
            entry.update(used=False, correlation=float(r[j]), reason="no clear correlation peak")
            windows.append(entry)
            continue
        frac, curv = _parabola(*r[j - 1:j + 2])
        lag = float(cand[j]) + frac - start
        # std of the peak position [samples]: sqrt((1 - rho) / (rho * N_eff * curvature)), N_eff from the
        # signal's correlation length
        rho = float(r[j])
        std_samples = np.sqrt(max(1.0 - rho, 1e-9) / max(rho * curv * n_win, 1e-12)) if curv > 0 else np.inf
        entry.update(used=True, offset_us=float(td0 - tk0 + lag * dt), std_us=float(std_samples * dt),
                     correlation=rho)
        windows.append(entry)
    used = [w for w in windows if w.get("used")]
    if not used:
        warnings.append("no window with motion and a clear correlation peak: offset from the whole stream, no drift")
        t_mid = 0.5 * (kinect.span_us[0] + kinect.span_us[1])
        return ImuSyncResult(float(global_offset), float(dt / 2), 0.0, None, int(round(t_mid)), float(global_offset),
                             float(exact[k]), windows, None, warnings)
    t = np.array([w["t_kinect_us"] for w in used]) - ref_kinect_us
    y = np.array([w["offset_us"] for w in used])
    s = np.array([max(w["std_us"], 1e-3) for w in used])
    if len(used) == 1:
        warnings.append("one usable window: no drift measured (record longer with motion); the offset is the "
                        "window's, at its middle")
        return ImuSyncResult(float(y[0]), float(s[0]), 0.0, None, int(round(used[0]["t_kinect_us"])), float(global_offset),
                             float(exact[k]), windows, None, warnings)
    W = 1.0 / s ** 2
    X = np.stack([np.ones_like(t), s_from_us(t)], axis=1)  # drift column in us per s = ppm
    cov = np.linalg.inv(X.T @ (X * W[:, None]))
    beta = cov @ (X.T @ (W * y))
    res = y - X @ beta
    dof = len(used) - 2
    if dof > 0:
        chi2 = float(np.sum(W * res ** 2)) / dof
        cov = cov * max(1.0, chi2)
    else:
        warnings.append("two usable windows: the drift's uncertainty is from the windows' alone")
    return ImuSyncResult(float(beta[0]), float(np.sqrt(cov[0, 0])), float(beta[1]), float(np.sqrt(cov[1, 1])),
                         int(ref_kinect_us), float(global_offset), float(exact[k]), windows,
                         float(np.sqrt(np.mean(res ** 2))), warnings)


__all__ = ["ImuSamples", "ImuSyncResult", "synchronise_imus"]
