"""Indoor lighting over time: slow global changes and mains flicker.

A lamp on the mains flickers at twice the mains frequency (its power follows
``sin^2`` of the supply: 100 Hz on 50 Hz grids, 120 Hz on 60 Hz grids); the
modulation depth is a few percent for incandescent bulbs (thermal inertia) and
up to tens of percent for cheap LED and fluorescent lamps (IEEE Std 1789-2015
reviews measured flicker; 5-15 % is common indoors). On top of that clouds,
doors and people's shadows change the light by tens of percent over seconds.
Both scale every pixel's radiance by one factor ``gain(t)``::

    gain(t) = (1 + slow_depth sin(2 pi t / slow_period_s + phi_s)) (1 + flicker_depth sin(2 pi flicker_hz t + phi_f))

The event camera sees ``gain`` at each instant (the log-intensity change is the
same over the whole sensor, so flicker fires events wherever it crosses a
threshold); a frame camera integrates it over each row's exposure
(``mean_gain``). Times in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Lighting:
    """The light's gain over time; zero depths give a constant 1."""

    flicker_hz: float = 0.0
    flicker_depth: float = 0.0
    slow_depth: float = 0.0
    slow_period_s: float = 4.0
    flicker_phase: float = 0.0
    slow_phase: float = 0.0

    @property
    def constant(self) -> bool:
        return (self.flicker_depth == 0.0 or self.flicker_hz == 0.0) and self.slow_depth == 0.0

    def gain(self, t_s) -> np.ndarray:
        """Radiance factor at times ``t_s`` (any shape) [s]."""
        t = np.asarray(t_s, dtype=np.float64)
        slow = 1.0 + self.slow_depth * np.sin(2 * np.pi * t / self.slow_period_s + self.slow_phase)
        fast = 1.0 + self.flicker_depth * np.sin(2 * np.pi * self.flicker_hz * t + self.flicker_phase)
        return slow * fast

    def mean_gain(self, t0_s, t1_s, samples: int = 64) -> np.ndarray:
        """Mean of ``gain`` over each ``[t0_s, t1_s]`` (broadcast shapes), a frame row's exposure."""
        t0, t1 = np.broadcast_arrays(np.asarray(t0_s, np.float64), np.asarray(t1_s, np.float64))
        if self.constant:
            return np.ones(t0.shape)
        s = (np.arange(samples) + 0.5) / samples
        t = t0[..., None] + (t1 - t0)[..., None] * s
        return self.gain(t).mean(axis=-1)

    def sample_spacing_s(self) -> float:
        """Longest time step that follows the flicker (12 samples per period), inf without flicker."""
        if self.flicker_depth == 0.0 or self.flicker_hz == 0.0:
            return float("inf")
        return 1.0 / (12.0 * self.flicker_hz)


def draw_lighting(rng: np.random.Generator, *, flicker_hz: float, flicker_depth: float, slow_depth: float,
                  slow_period_s: float) -> Lighting:
    """A ``Lighting`` with the given sizes and random phases (one draw per sequence)."""
    phases = rng.uniform(0.0, 2 * np.pi, size=2)
    return Lighting(flicker_hz, flicker_depth, slow_depth, slow_period_s, float(phases[0]), float(phases[1]))


def apply_gain(rgb: np.ndarray, gain) -> np.ndarray:
    """(H, W, 3) uint8 times a scalar or (H,) per-row gain, rounded and clipped to uint8."""
    g = np.asarray(gain, dtype=np.float32)
    g = g[:, None, None] if g.ndim == 1 else g
    return np.clip(rgb.astype(np.float32) * g + 0.5, 0, 255).astype(np.uint8)
