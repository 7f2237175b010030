"""The DAVIS photoreceptor's limited bandwidth: a first-order low-pass whose cutoff falls in dim light.

A DVS pixel's photoreceptor follows log intensity through a first-order
low-pass filter whose cutoff frequency is proportional to the photocurrent:
bright pixels follow changes of a few hundred hertz to kilohertz, dim ones
only tens of hertz, so in dim light edges smear and events come late
(Delbruck, Hu, He, "V2E: From video frames to realistic DVS event camera
streams", CVPRW 2021, section 3.2 and its ``cutoff_hz`` option; Lichtsteiner,
Posch, Delbruck, IEEE JSSC 2008, report about 3 kHz bandwidth at bright
office light, falling with intensity).

``PhotoreceptorLowPass`` filters each pixel's log intensity ``L = log(I + eps)``
between samples with the exact step response of the filter::

    L_f <- L_f + (1 - exp(-dt / tau)) (L - L_f),    tau = 1 / (2 pi f_c),    f_c = cutoff_hz * clip(I / I_ref, floor, 1)

and returns ``exp(L_f) - eps`` as the intensity the event simulator sees.
Intensities in the frames' units (``I_ref``: the brightest level, 1 for frames
in [0, 1]); times in microseconds.
"""

from __future__ import annotations

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import S_PER_US


class PhotoreceptorLowPass:
    """Per-pixel intensity-dependent low-pass of log intensity; stateful, one per sensor."""

    def __init__(self, cutoff_hz: float, *, reference_intensity: float = 1.0, floor: float = 0.02,
                 eps: float = 1e-3):
        if not (np.isfinite(cutoff_hz) and cutoff_hz > 0):
            raise InputError("cutoff_hz", f"must be a positive frequency [Hz], got {cutoff_hz}")
        self.cutoff_hz = float(cutoff_hz)
        self.reference_intensity = float(reference_intensity)
        self.floor = float(floor)
        self.eps = float(eps)
        self._state: np.ndarray | None = None
        self._t_us: int | None = None

    def __call__(self, intensity: np.ndarray, t_us: int) -> np.ndarray:
        """The filtered intensity at ``t_us`` given the true ``intensity`` (H, W) there."""
        frame = np.asarray(intensity, dtype=np.float64)
        log = np.log(frame + self.eps)
        if self._state is None:
            self._state, self._t_us = log, int(t_us)
            return frame.astype(np.float32)
        dt_s = (int(t_us) - self._t_us) * S_PER_US
        if dt_s < 0:
            raise InputError("t_us", f"times must not decrease: {t_us} after {self._t_us}")
        f_c = self.cutoff_hz * np.clip(frame / self.reference_intensity, self.floor, 1.0)
        alpha = -np.expm1(-2.0 * np.pi * f_c * dt_s)
        self._state = self._state + alpha * (log - self._state)
        self._t_us = int(t_us)
        return np.maximum(np.exp(self._state) - self.eps, 0.0).astype(np.float32)
