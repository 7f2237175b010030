"""Noise model: the paper's white noise recovered by fitting, hot pixels, leaks, merging."""

import dataclasses

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events.array import make_events, validate_events
from rgbde.events.noise import NoiseParams, add_white_noise, fit_noise, noise_events, window_counts

W, H, WINDOW = 346, 260, 33_333


def test_fit_recovers_the_generating_parameters():
    params = NoiseParams()
    n_windows = 3000
    ev = noise_events(0, n_windows * WINDOW, W, H, np.random.default_rng(0), params)
    fit = fit_noise(ev, 0, n_windows * WINDOW, WINDOW)
    for name in ("mean_pos", "std_pos", "mean_neg", "std_neg"):
        assert getattr(fit, name) == pytest.approx(getattr(params, name), rel=0.05), name
    assert (fit.window_us, fit.width, fit.height) == (WINDOW, W, H)


def test_default_polarity_assumption_and_per_window_gaussian():
    pos, neg = window_counts(noise_events(0, 400 * WINDOW, W, H, np.random.default_rng(1)), 0, 400 * WINDOW)
    assert pos.mean() == pytest.approx(262, rel=0.02) and neg.mean() == pytest.approx(417, rel=0.02)


def test_counts_scale_with_window_and_sensor_area():
    params = NoiseParams()
    width, height, window = 173, 130, 10_000  # a quarter of the sensor, 0.3 of the window
    mean_pos, std_pos, mean_neg, std_neg = params.scaled(window, width, height)
    s = 0.25 * window / WINDOW
    assert mean_pos == pytest.approx(262 * s) and std_neg == pytest.approx(39.7 * np.sqrt(s))
    # One call per short window: each draws its own scaled Gaussian count.
    n_windows = 3000
    rng = np.random.default_rng(2)
    ev = np.concatenate([noise_events(k * window, (k + 1) * window, width, height, rng, params)
                         for k in range(n_windows)])
    fit = fit_noise(ev, 0, n_windows * window, window, width=width, height=height)
    assert fit.mean_pos == pytest.approx(mean_pos, rel=0.05) and fit.std_neg == pytest.approx(std_neg, rel=0.05)
    assert fit.mean_neg == pytest.approx(mean_neg, rel=0.05) and fit.std_pos == pytest.approx(std_pos, rel=0.08)


def test_noise_is_uniform_inside_the_window_and_sensor():
    ev = noise_events(1_000, 1_000 + 20 * WINDOW, W, H, np.random.default_rng(3))
    validate_events(ev, "noise", width=W, height=H)
    assert ev["t"].min() >= 1_000 and ev["t"].max() < 1_000 + 20 * WINDOW
    assert ev["x"].mean() == pytest.approx((W - 1) / 2, rel=0.02)
    assert ev["y"].mean() == pytest.approx((H - 1) / 2, rel=0.02)
    hist = np.histogram(ev["t"], bins=10)[0]
    assert hist.min() > 0.9 * hist.mean()


def test_add_white_noise_keeps_the_signal_and_marks_the_noise():
    signal = make_events([5, 6, 7], [1, 2, 3], [10, 20_000, 30_000], [1, -1, 1])
    before = signal.copy()
    merged, is_noise = add_white_noise(signal, 0, WINDOW, W, H, np.random.default_rng(4))
    assert np.array_equal(signal, before)  # input untouched
    assert np.all(np.diff(merged["t"]) >= 0)
    assert np.array_equal(merged[~is_noise], signal)
    assert 500 < is_noise.sum() < 900
    again, _ = add_white_noise(signal, 0, WINDOW, W, H, np.random.default_rng(4))
    other, _ = add_white_noise(signal, 0, WINDOW, W, H, np.random.default_rng(5))
    assert np.array_equal(merged, again)
    assert not np.array_equal(merged, other)


def test_hot_pixels_and_leak_events_are_off_by_default_and_configurable():
    params = NoiseParams()
    assert params.hot_pixels == 0 and params.hot_pixel_rate_hz == 0 and params.leak_rate_hz == 0
    quiet = dataclasses.replace(params, mean_pos=0, std_pos=0, mean_neg=0, std_neg=0)
    assert noise_events(0, WINDOW, W, H, np.random.default_rng(0), quiet).size == 0
    hot = dataclasses.replace(quiet, hot_pixels=5, hot_pixel_rate_hz=2_000.0)
    ev = noise_events(0, 1_000_000, W, H, np.random.default_rng(6), hot)
    pixels, counts = np.unique(ev["y"].astype(np.int64) * W + ev["x"], return_counts=True)
    assert pixels.size == 5
    assert counts.mean() == pytest.approx(2_000, rel=0.05)
    for pixel in pixels:  # one polarity per hot pixel
        assert np.unique(ev["p"][ev["y"].astype(np.int64) * W + ev["x"] == pixel]).size == 1
    leak = dataclasses.replace(quiet, leak_rate_hz=0.5)
    ev = noise_events(0, 1_000_000, W, H, np.random.default_rng(7), leak)
    assert ev.size == pytest.approx(0.5 * W * H, rel=0.03)
    assert np.all(ev["p"] == 1)


def test_bad_inputs():
    rng = np.random.default_rng(0)
    outside = make_events([W], [0], [5], [1])
    with pytest.raises(InputError, match="width"):
        add_white_noise(outside, 0, WINDOW, W, H, rng)
    with pytest.raises(InputError, match="t1_us"):
        noise_events(10, 10, W, H, rng)
    with pytest.raises(InputError, match="std_pos"):
        NoiseParams(std_pos=-1.0)
    with pytest.raises(InputError, match="2 whole windows"):
        fit_noise(noise_events(0, WINDOW, W, H, rng), 0, WINDOW)
