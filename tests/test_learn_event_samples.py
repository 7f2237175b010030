"""Event training samples: the paper's distributions, labels, determinism, the sub-window shortcut."""

import math

import numpy as np
import pytest
from scipy import stats

from rgbde.geometry import rotation_angle
from rgbde.geometry.delta import apply_delta, delta_between
from rgbde.learn import event_samples as es
from rgbde.learn import registry

N_DRAWS = 3000


@pytest.fixture(scope="module")
def gen_ctx():
    from rgbde.learn.context import default_context

    return default_context()

ALPHA = 1e-3  # KS tests: a correct sampler fails one in a thousand runs (seeded: never)


@pytest.fixture(scope="module")
def draws():
    rng = np.random.default_rng(7)
    cfg = es.EventDataConfig()
    return [es.sample_pose_change(rng, cfg) for _ in range(N_DRAWS)]


def test_distance_is_uniform_045_08(draws):
    d = np.array([c.distance_m for c in draws])
    assert stats.kstest(d, stats.uniform(0.45, 0.35).cdf).pvalue > ALPHA
    # centred on the optical axis
    t = np.array([c.T_cam_obj[:3, 3] for c in draws])
    np.testing.assert_allclose(t[:, :2], 0.0)
    np.testing.assert_allclose(t[:, 2], d)


def test_magnitudes_are_uniform(draws):
    t_mag = np.array([np.linalg.norm(c.t_d) for c in draws])
    r_deg = np.array([math.degrees(np.linalg.norm(c.rotvec_d)) for c in draws])
    assert stats.kstest(t_mag, stats.uniform(0.0, 0.04).cdf).pvalue > ALPHA
    assert stats.kstest(r_deg, stats.uniform(0.0, 35.0).cdf).pvalue > ALPHA


@pytest.mark.parametrize("which", ["t_d", "rotvec_d"])
def test_directions_are_uniform_on_the_sphere(draws, which):
    v = np.array([getattr(c, which) for c in draws])
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    # Archimedes: each coordinate of a uniform unit vector is U(-1, 1); the azimuth is U(-pi, pi).
    for axis in range(3):
        assert stats.kstest(u[:, axis], stats.uniform(-1.0, 2.0).cdf).pvalue > ALPHA
    az = np.arctan2(u[:, 1], u[:, 0])
    assert stats.kstest(az, stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue > ALPHA


def test_orientation_is_uniform_on_so3(draws):
    # The rotation angle of a uniform rotation has CDF (a - sin a) / pi on [0, pi].
    a = rotation_angle(np.array([c.T_cam_obj[:3, :3] for c in draws]))
    assert stats.kstest(a, lambda x: (x - np.sin(x)) / np.pi).pvalue > ALPHA


def test_a_wrong_distribution_is_detected(draws):
    # The KS tests above have power: a magnitude drawn as sqrt(U) fails.
    rng = np.random.default_rng(0)
    assert stats.kstest(0.04 * np.sqrt(rng.uniform(size=N_DRAWS)), stats.uniform(0, 0.04).cdf).pvalue < ALPHA


def test_label_round_trip_and_range(draws):
    t = np.array([c.t_d for c in draws])
    r = np.array([c.rotvec_d for c in draws])
    label = es.normalise_label(t, r)
    assert label.dtype == np.float32 and label.shape == (N_DRAWS, 6)
    assert np.abs(label).max() <= 1.0
    t2, r2 = es.denormalise_label(label)
    np.testing.assert_allclose(t2, t, atol=1e-8)
    np.testing.assert_allclose(r2, r, atol=1e-7)
    spec = registry.kind_spec("event")
    assert spec.trans_range_m == es.TRANS_RANGE_M and spec.rot_range_rad == es.ROT_RANGE_RAD


def test_label_is_the_delta_of_the_simulated_motion(draws):
    c = draws[0]
    T1 = apply_delta(c.T_cam_obj, c.t_d, c.rotvec_d)
    t, r = delta_between(c.T_cam_obj, T1)
    np.testing.assert_allclose(t, c.t_d, atol=1e-12)
    np.testing.assert_allclose(r, c.rotvec_d, atol=1e-9)


TINY = es.EventDataConfig(input_size=48, max_renders=12)


def _sample(seed, ctx, cfg=TINY):
    return es.generate_event_sample(np.random.default_rng(seed), cfg, ctx, return_info=True)


def test_same_seed_same_sample(gen_ctx):
    a, b, c = _sample(3, gen_ctx), _sample(3, gen_ctx), _sample(4, gen_ctx)
    assert a["spikes"].dtype == np.float16 and a["spikes"].shape == (9, 48, 48)
    assert a["label"].dtype == np.float32 and a["label"].shape == (6,)
    np.testing.assert_array_equal(a["spikes"], b["spikes"])
    np.testing.assert_array_equal(a["label"], b["label"])
    assert not np.array_equal(a["label"], c["label"])
    assert a["info"]["renders"] >= 2 and np.abs(a["spikes"]).sum() > 0


def test_sub_window_equals_full_sensor(gen_ctx, monkeypatch):
    cfg = es.EventDataConfig(input_size=48, max_renders=12, noise=False)
    sub = _sample(11, gen_ctx, cfg)["spikes"].astype(np.float32)
    cam = gen_ctx.event_camera
    monkeypatch.setattr(es, "_sub_window", lambda *a: (0, cam.width, 0, cam.height))
    full = _sample(11, gen_ctx, cfg)["spikes"].astype(np.float32)
    assert np.abs(full).sum() > 10
    # The same pixels are simulated either way; only rasterisation round-off may differ.
    assert np.abs(full - sub).sum() <= 0.02 * np.abs(full).sum()


def test_config_checks():
    from rgbde.errors import InputError

    with pytest.raises(InputError, match="noise_in"):
        es.EventDataConfig(noise_in="everywhere")
    with pytest.raises(InputError, match="unknown keys"):
        registry.data_config("event", "cpu", resolution=3)
    assert registry.data_config("event", "paper").input_size == 150
    assert registry.data_config("event", "cpu").input_size == 100
