"""Event simulator against analytic truth and the plain-Python reference."""

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.events.array import EVENT_DTYPE
from rgbde.events.reference_simulator import reference_simulate
from rgbde.events.simulator import EventSimulator, safe_log, simulate, simulate_adaptive, simulate_to_tensor
from rgbde.events.spike_tensor import spike_tensor


def random_sequence(rng, n_frames=20, width=6, height=5, *, step_log=0.3, dark=True, min_dt=1, max_dt=5000):
    """Random smooth log-intensity walks (some pixels dark, to use the linear part of the log)."""
    log_i = np.log(0.3) + np.cumsum(rng.normal(0.0, step_log, size=(n_frames, height, width)), axis=0)
    frames = np.exp(log_i)
    if dark:
        frames[:, 0, 0] = 0.0  # a black pixel
        frames[:, 1, 1] = np.linspace(0.0, 0.004, n_frames)  # crossing the log's eps
    times = np.cumsum(rng.integers(min_dt, max_dt, size=n_frames)).astype(np.int64)
    return frames, times


def per_pixel(ev):
    """{(x, y): [(t, p), ...]} of an event array."""
    out = {}
    for e in ev:
        out.setdefault((int(e["x"]), int(e["y"])), []).append((int(e["t"]), int(e["p"])))
    return out


# ----------------------------------------------------------------- analytic truth


@pytest.mark.parametrize("sign", [1, -1])
def test_linear_log_ramp_gives_k_events_at_known_times(sign):
    # Pixel j's log intensity changes linearly by (k_j + 0.5) thresholds over 10 ms.
    c = 0.2
    k = np.array([[0, 1, 2, 5]])
    delta = sign * (k + 0.5) * c
    t1 = 10_000
    i0 = np.full((1, 4), 0.3)
    sample_times = np.array([0, 1_234, 5_000, 7_777, t1])  # linear in log: any samples give the same events
    frames = [i0 * np.exp(delta * t / t1) for t in sample_times]
    sim = EventSimulator(4, 1, c_pos=c, c_neg=c)
    ev = simulate(frames, sample_times, sim)
    got = per_pixel(ev)
    for x in range(4):
        expected = [(j * c / abs(delta[0, x]) * t1) for j in range(1, k[0, x] + 1)]
        events = got.get((x, 0), [])
        assert len(events) == k[0, x]
        assert all(p == sign for _, p in events)
        np.testing.assert_allclose([t for t, _ in events], expected, atol=1.0)


def test_constant_image_gives_no_events():
    rng = np.random.default_rng(0)
    frame = rng.uniform(0, 1, (5, 6))
    sim = EventSimulator(6, 5, sigma_mismatch=0.05, random_initial_reference=True)
    ev = simulate([frame] * 10, np.arange(10) * 1000, sim)
    assert ev.size == 0 and ev.dtype == EVENT_DTYPE


def test_separate_positive_and_negative_thresholds():
    sim = EventSimulator(1, 1, c_pos=0.1, c_neg=0.3)
    up = simulate([np.full((1, 1), 0.5), np.full((1, 1), 0.5 * np.exp(0.65))], [0, 100], sim)
    assert up["p"].tolist() == [1] * 6
    down = sim.step(np.full((1, 1), 0.5 * np.exp(0.65 - 1.0)), 200)
    # The reference sits at +0.6 after the rise; falling to -0.35 crosses +0.3, 0.0 and -0.3.
    assert down["p"].tolist() == [-1] * 3


def test_safe_log_is_continuous_and_c1_at_eps():
    eps = 1e-3
    h = 1e-7
    values = safe_log(np.array([0.0, eps - h, eps, eps + h], dtype=np.float64), eps).astype(np.float64)
    assert values[0] == pytest.approx(np.log(eps) - 1.0, abs=1e-6)
    assert values[2] == pytest.approx(np.log(eps), abs=1e-6)
    left = (values[2] - values[1]) / h
    right = (values[3] - values[2]) / h
    assert left == pytest.approx(1 / eps, rel=0.05) and right == pytest.approx(1 / eps, rel=0.05)


# ---------------------------------------------------------------- the reference


CONFIGS = [
    dict(),
    dict(c_pos=0.15, c_neg=0.25),
    dict(sigma_mismatch=0.04, refractory_us=400, random_initial_reference=True, seed=7),
    dict(sigma_mismatch=0.03, refractory_us=50, seed=1),
]


@pytest.mark.parametrize("config", CONFIGS)
def test_fast_path_equals_reference_event_for_event(config):
    rng = np.random.default_rng(11)
    frames, times = random_sequence(rng)
    sim = EventSimulator(6, 5, **config)
    sim.reset(frames[0], times[0])
    initial = sim.reference_levels
    chunks = [sim.step(f, t) for f, t in zip(frames[1:], times[1:])]
    fast = np.concatenate(chunks)
    logs = [sim.log_intensity(f) for f in frames]
    ref = reference_simulate(logs, times, sim.c_pos_map, sim.c_neg_map,
                             refractory_us=sim.refractory_us, initial_reference=initial)
    assert fast.size > 100  # several crossings per interval on average
    assert np.array_equal(fast, ref)


def test_fast_path_equals_reference_when_buffers_grow_and_intervals_are_long():
    # 40 x 30 pixels jumping 3+ thresholds at once overflow the first event buffer (4096),
    # and a 5 s interval takes the argsort path instead of the counting sort.
    rng = np.random.default_rng(5)
    frames, times = random_sequence(rng, n_frames=4, width=40, height=30, step_log=0.8, dark=False)
    times = np.array([0, 1_000, 5_001_000, 5_001_010])
    sim = EventSimulator(40, 30, refractory_us=3)
    fast = simulate(frames, times, sim)
    ref = reference_simulate([sim.log_intensity(f) for f in frames], times, sim.c_pos_map, sim.c_neg_map,
                             refractory_us=3)
    assert fast.size > 4096
    assert np.array_equal(fast, ref)


def test_fused_tensor_equals_tensor_of_events():
    rng = np.random.default_rng(3)
    frames, times = random_sequence(rng, n_frames=30, width=9, height=7, max_dt=3000)
    t0, window = int(times[5]) + 17, 33_333  # events before, inside and after the window
    events = simulate(frames, times, EventSimulator(9, 7, sigma_mismatch=0.02, refractory_us=100, seed=2))
    fused = simulate_to_tensor(frames, times, EventSimulator(9, 7, sigma_mismatch=0.02, refractory_us=100, seed=2),
                               t0_us=t0, window_us=window, bins=9)
    expected = spike_tensor(events, 9, 7, t0_us=t0, window_us=window, bins=9)
    assert np.abs(expected).sum() > 20
    assert np.array_equal(fused, expected)
    halved = simulate_to_tensor(frames, times, EventSimulator(9, 7, sigma_mismatch=0.02, refractory_us=100, seed=2),
                                t0_us=t0, window_us=window, normalise_by=2.0)
    np.testing.assert_array_equal(halved, expected / 2)


# ------------------------------------------------------------------- semantics


def test_refractory_period_is_honoured_and_reference_follows_the_signal():
    c, refractory = 0.2, 500
    sim = EventSimulator(1, 1, c_pos=c, c_neg=c, refractory_us=refractory)
    sim.reset(np.full((1, 1), 0.1), 0)
    # +1.1 log units over 1 ms: crossings every ~182 us; only those 500 us apart survive.
    ev = sim.step(np.full((1, 1), 0.1 * np.exp(1.1)), 1000)
    assert np.all(np.diff(ev["t"]) >= refractory)
    assert ev["t"].tolist() == [182, 727]
    # ESIM's semantics: the dropped crossings still moved the reference to the last level.
    assert sim.reference_levels[0, 0] == pytest.approx(np.log(0.1) + 5 * c, abs=1e-5)
    # So a small further rise emits nothing stale.
    assert sim.step(np.full((1, 1), 0.1 * np.exp(1.15)), 2000).size == 0


def test_refractory_spacing_on_random_sequences():
    rng = np.random.default_rng(8)
    frames, times = random_sequence(rng, n_frames=40, step_log=0.5)
    ev = simulate(frames, times, EventSimulator(6, 5, refractory_us=700))
    for events in per_pixel(ev).values():
        assert np.all(np.diff([t for t, _ in events]) >= 700)


def test_events_are_ordered_inside_their_interval_with_pixel_tie_break():
    rng = np.random.default_rng(4)
    frames, times = random_sequence(rng, n_frames=25, min_dt=1, max_dt=40)
    sim = EventSimulator(6, 5)
    sim.reset(frames[0], times[0])
    for k in range(1, len(frames)):
        ev = sim.step(frames[k], times[k])
        assert np.all((ev["t"] > times[k - 1]) & (ev["t"] <= times[k]))
        key = ev["t"] * 1000 + ev["y"].astype(np.int64) * 6 + ev["x"]
        assert np.all(np.diff(key) >= 0)


def test_same_seed_same_events_different_seed_different_thresholds():
    rng = np.random.default_rng(9)
    frames, times = random_sequence(rng)
    make = lambda seed: EventSimulator(6, 5, sigma_mismatch=0.05, random_initial_reference=True, seed=seed)
    a, b, c = (simulate(frames, times, make(s)) for s in (3, 3, 4))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert not np.array_equal(make(3).c_pos_map, make(4).c_pos_map)


def test_mismatch_statistics_and_clamp():
    sim = EventSimulator(200, 100, c_pos=0.2, c_neg=0.3, sigma_mismatch=0.03, seed=0)
    assert sim.c_pos_map.mean() == pytest.approx(0.2, abs=0.002)
    assert sim.c_neg_map.std() == pytest.approx(0.03, rel=0.05)
    wide = EventSimulator(50, 50, c_pos=0.05, sigma_mismatch=0.1, min_threshold=0.01)
    assert wide.c_pos_map.min() == pytest.approx(0.01)


def test_streaming_in_chunks_equals_one_call():
    rng = np.random.default_rng(2)
    frames, times = random_sequence(rng, n_frames=30)
    whole = simulate(frames, times, EventSimulator(6, 5, refractory_us=200, sigma_mismatch=0.02))
    sim = EventSimulator(6, 5, refractory_us=200, sigma_mismatch=0.02)
    parts = [simulate(frames[:7], times[:7], sim), simulate(frames[7:19], times[7:19], sim, reset=False),
             simulate(frames[19:], times[19:], sim, reset=False)]
    assert np.array_equal(whole, np.concatenate(parts))


def test_inputs_are_not_modified():
    rng = np.random.default_rng(1)
    frames, times = random_sequence(rng)
    frames_copy, times_copy = frames.copy(), times.copy()
    simulate(frames, times, EventSimulator(6, 5))
    simulate_to_tensor(frames, times, EventSimulator(6, 5), t0_us=0)
    assert np.array_equal(frames, frames_copy) and np.array_equal(times, times_copy)


# -------------------------------------------------------------- adaptive sampling


def ramp(rates_per_s, i0=0.4):
    """render_fn of pixels whose log intensity moves linearly at ``rates_per_s`` [log units / s]."""
    rates = np.asarray(rates_per_s, dtype=np.float64)
    return lambda t_us: i0 * np.exp(rates * t_us * 1e-6)


def test_adaptive_sampling_bounds_log_change_and_matches_dense_sampling():
    rates = np.array([[42.0, -25.0, 3.0], [0.0, 61.0, -85.0]])  # no level exactly at the end
    render = ramp(rates)
    t1 = 20_000
    sim = EventSimulator(3, 2, c_pos=0.2, c_neg=0.2)
    events, times = simulate_adaptive(render, 0, t1, sim, max_dt_us=5000, return_times=True)
    assert times[0] == 0 and times[-1] == t1 and np.all(np.diff(times) > 0)
    bound = 0.5 * 0.2
    steps = np.abs(np.diff(times)[:, None, None] * 1e-6 * rates[None])
    assert steps.max() <= bound + 1e-5
    assert len(times) < 40  # far fewer than dense sampling
    dense_t = np.arange(0, t1 + 1, 10)
    dense = simulate([render(t) for t in dense_t], dense_t, EventSimulator(3, 2, c_pos=0.2, c_neg=0.2))
    a, b = per_pixel(events), per_pixel(dense)
    assert a.keys() == b.keys() and sum(map(len, a.values())) == dense.size > 10
    for key in a:
        assert [p for _, p in a[key]] == [p for _, p in b[key]]
        np.testing.assert_allclose([t for t, _ in a[key]], [t for t, _ in b[key]], atol=1.0)


def test_adaptive_sampling_bisects_a_jump_and_caps_renders():
    jump = lambda t: np.full((2, 2), 0.2 if t < 5_000 else 0.8)
    events, times = simulate_adaptive(jump, 0, 10_000, EventSimulator(2, 2), min_dt_us=10, max_dt_us=4_000,
                                      return_times=True)
    # The jump is accepted only once bisection reaches min_dt_us around it.
    gaps = np.diff(times)
    jump_at = np.searchsorted(times, 5_000)
    assert gaps[jump_at - 1] <= 10
    assert events.size == 4 * int(np.log(4) // 0.18)
    with pytest.raises(InputError, match="max_frames"):
        simulate_adaptive(jump, 0, 10_000, EventSimulator(2, 2), min_dt_us=1, max_frames=5)


# --------------------------------------------------------------------- bad input


def test_bad_inputs_raise_input_error():
    sim = EventSimulator(6, 5)
    good = np.full((5, 6), 0.5)
    with pytest.raises(InputError, match="reset"):
        sim.step(good, 10)
    sim.reset(good, 100)
    with pytest.raises(InputError, match="strictly increase"):
        sim.step(good, 100)
    with pytest.raises(InputError, match="strictly increase"):
        sim.step(good, 50)
    with pytest.raises(InputError, match=r"\(5, 6\)"):
        sim.step(np.full((6, 5), 0.5), 200)
    with pytest.raises(InputError, match="grey"):
        sim.step(np.full((5, 6, 3), 0.5), 200)
    bad = good.copy()
    bad[2, 3] = -0.1
    with pytest.raises(InputError, match=r"x=3, y=2"):
        sim.step(bad, 200)
    bad[2, 3] = np.nan
    with pytest.raises(InputError, match="NaN"):
        sim.step(bad, 200)
    bad[2, 3] = np.inf
    with pytest.raises(InputError, match="infinite"):
        sim.step(bad, 200)
    with pytest.raises(InputError, match="integer"):
        sim.step(good, 200.5)
    with pytest.raises(InputError, match="times_us"):
        simulate([good, good, good], [0, 10, 5], EventSimulator(6, 5))
    with pytest.raises(InputError, match="one timestamp per frame"):
        simulate([good, good], [0], EventSimulator(6, 5))
    with pytest.raises(InputError, match="c_pos"):
        EventSimulator(6, 5, c_pos=0.0)
    with pytest.raises(InputError, match="refractory"):
        EventSimulator(6, 5, refractory_us=-1)
    with pytest.raises(InputError, match="tensor"):
        sim.step_to_tensor(good, 300, np.zeros((9, 6, 5), np.float32), t0_us=0)
