"""Timings of the event stages against their peers: medians after a warm-up, on synthetic data.

- ``est_1m_ms``: our Event Spike Tensor of 1M sorted events (346 x 260, 9 bins, 33 ms).
- ``tonic_est_1m_ms``: tonic's ``ToFrame(sensor_size=(346, 260, 2), n_time_bins=9)`` on
  the same events (None when tonic is not installed; it is not a dependency). tonic
  takes its bins from the first and last event and drops some tail events
  (``tonic_dropped_events``); its polarity channel is given as 0/1, converted before timing.
- ``numpy_bincount_est_1m_ms``: the plain numpy ``bincount`` version.
- ``sim_fused_fps`` / ``sim_events_fps``: frames per second of the simulator at 346 x 260
  on a blurred-noise texture translated 1.5 px per 1 ms frame, straight into a spike
  tensor / producing the full ordered event list (``sim_events_per_frame`` of them).
- ``sample_150_ms``: one 33 ms training sample without rendering: a 150 x 150 simulator
  with a random threshold, 15 frames simulated into a 9 x 150 x 150 tensor, white noise
  added, normalised.
"""

from __future__ import annotations

import numpy as np

from rgbde.bench.timing import median_ms
from rgbde.events.array import make_events
from rgbde.events.noise import NoiseParams, noise_events
from rgbde.events.simulator import EventSimulator, simulate_to_tensor
from rgbde.events.spike_tensor import spike_tensor
from rgbde.geometry.conventions import US_PER_MS, s_from_ms

WIDTH, HEIGHT, BINS, WINDOW_US = 346, 260, 9, 33_333


def random_events(n: int, rng: np.random.Generator, width: int = WIDTH, height: int = HEIGHT,
                  window_us: int = WINDOW_US) -> np.ndarray:
    """(n,) events uniform over the sensor and ``[0, window_us)``, sorted by time."""
    return make_events(rng.integers(0, width, n), rng.integers(0, height, n),
                       np.sort(rng.integers(0, window_us, n)), rng.choice(np.array([-1, 1]), n))


def moving_texture(n_frames: int, width: int, height: int, rng: np.random.Generator, *,
                   shift_px: float = 1.5, sigma_px: float = 2.0) -> np.ndarray:
    """(n_frames, height, width) float32 intensities in [0.05, 0.95]: a blurred-noise
    texture translated ``shift_px`` to the right per frame (bilinear)."""
    from scipy import ndimage

    margin = int(np.ceil(shift_px * n_frames)) + 4
    texture = ndimage.gaussian_filter(rng.random((height + 8, width + margin + 8)), sigma_px)
    texture = 0.05 + 0.9 * (texture - texture.min()) / (texture.max() - texture.min())
    frames = [ndimage.shift(texture, (0.0, shift_px * k), order=1)[4:4 + height, margin:margin + width]
              for k in range(n_frames)]
    return np.asarray(frames, dtype=np.float32)


def _bincount_tensor(ev: np.ndarray) -> np.ndarray:
    b = (ev["t"] * BINS) // WINDOW_US
    idx = (b * HEIGHT + ev["y"]) * WIDTH + ev["x"]
    counts = np.bincount(idx, weights=ev["p"], minlength=BINS * HEIGHT * WIDTH)
    return counts.reshape(BINS, HEIGHT, WIDTH).astype(np.float32)


def _tonic(ev: np.ndarray, repeats: int) -> tuple[float | None, int | None]:
    try:
        import tonic
    except Exception:  # not installed, or broken: report as unavailable
        return None, None
    tev = np.empty(ev.size, dtype=[("x", "<i8"), ("y", "<i8"), ("t", "<i8"), ("p", "<i8")])
    for name in "xyt":
        tev[name] = ev[name]
    tev["p"] = ev["p"] > 0
    to_frame = tonic.transforms.ToFrame(sensor_size=(WIDTH, HEIGHT, 2), n_time_bins=BINS)
    ms = median_ms(lambda: to_frame(tev), repeats)
    return ms, int(ev.size - to_frame(tev).sum())


def _simulator_fps(frames: np.ndarray, fused: bool, repeats: int) -> tuple[float, float]:
    """(frames per second, events per frame) stepping through ``frames`` 1 ms apart."""
    sim = EventSimulator(frames.shape[2], frames.shape[1])
    tensor = np.zeros((BINS, frames.shape[1], frames.shape[2]), dtype=np.float32)
    n_events = [0]

    def run():
        sim.reset(frames[0], 0)
        n_events[0] = 0
        for k in range(1, len(frames)):
            if fused:
                n_events[0] += sim.step_to_tensor(frames[k], US_PER_MS * k, tensor, t0_us=0,
                                                  window_us=US_PER_MS * len(frames))
            else:
                n_events[0] += len(sim.step(frames[k], US_PER_MS * k))

    ms = median_ms(run, repeats)
    steps = len(frames) - 1
    return steps / float(s_from_ms(ms)), n_events[0] / steps


def _sample_150_ms(rng: np.random.Generator, repeats: int) -> float:
    frames = moving_texture(15, 150, 150, rng, shift_px=2.0)
    times = np.linspace(0, WINDOW_US, len(frames)).round().astype(np.int64)
    noise = NoiseParams()

    def sample():
        c = max(0.05, float(rng.normal(0.18, 0.03)))  # the paper's threshold augmentation
        sim = EventSimulator(150, 150, c_pos=c, c_neg=c)
        tensor = simulate_to_tensor(frames, times, sim, t0_us=0, window_us=WINDOW_US + 1, bins=BINS)
        spike_tensor(noise_events(0, WINDOW_US + 1, 150, 150, rng, noise), 150, 150, t0_us=0,
                     window_us=WINDOW_US + 1, bins=BINS, out=tensor)
        tensor /= np.float32(5.0)

    return median_ms(sample, repeats * 4, warmup=3)


def bench_events(repeats: int = 7, *, seed: int = 0) -> dict:
    """Time the event stages (see the module docstring); returns a flat dict of numbers."""
    rng = np.random.default_rng(seed)
    ev = random_events(1_000_000, rng)
    tonic_ms, tonic_dropped = _tonic(ev, max(1, repeats // 2))
    frames = moving_texture(31, WIDTH, HEIGHT, rng)
    fused_fps, _ = _simulator_fps(frames, True, repeats)
    events_fps, per_frame = _simulator_fps(frames, False, repeats)
    return {
        "est_1m_ms": median_ms(lambda: spike_tensor(ev, WIDTH, HEIGHT, t0_us=0), repeats),
        "tonic_est_1m_ms": tonic_ms,
        "tonic_dropped_events": tonic_dropped,
        "numpy_bincount_est_1m_ms": median_ms(lambda: _bincount_tensor(ev), repeats),
        "sim_fused_fps": fused_fps,
        "sim_events_fps": events_fps,
        "sim_events_per_frame": per_frame,
        "sample_150_ms": _sample_150_ms(rng, repeats),
    }


__all__ = ["bench_events", "moving_texture", "random_events"]
