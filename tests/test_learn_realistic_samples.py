"""Training samples with the real-world effects: what each adds, and that off they change nothing."""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.learn import registry
from rgbde.learn.event_samples import generate_event_sample
from rgbde.learn.frame_samples import generate_frame_sample, make_frame_pair


@pytest.fixture(scope="module")
def ctx():
    from rgbde.learn.context import default_context

    return default_context()


def _hash_samples(gen, cfg, ctx, n=3, seed=5) -> str:
    rng, h = np.random.default_rng(seed), hashlib.sha256()
    for _ in range(n):
        s = gen(rng, cfg, ctx)
        for k in sorted(s):
            h.update(np.ascontiguousarray(s[k]).tobytes())
    return h.hexdigest()


def test_without_effects_the_samples_are_those_of_before(ctx):
    """Hashes of three samples per kind made by the code before the effects existed (commit b2127e7)."""
    assert _hash_samples(generate_event_sample, registry.data_config("event", "cpu"), ctx) == \
        "71c5052b09f7e9074be181cbac576790970903797883403762a323c97e74a91c"
    assert _hash_samples(generate_frame_sample, registry.data_config("frame", "cpu"), ctx) == \
        "3c27ccb6df48e6a7da19538aa251adeb4043790b61ee659b3eb6f2d82acafe2c"


def test_real_presets_add_the_effects_to_each_scale():
    for kind in ("event", "frame"):
        for scale in ("cpu", "paper"):
            cfg = registry.data_config(kind, f"{scale}-real")
            assert cfg.realistic and not registry.data_config(kind, scale).realistic
            assert cfg.input_size == registry.data_config(kind, scale).input_size
            for key, value in registry.REALISM_OVERRIDES[kind].items():
                assert getattr(cfg, key) == value


@pytest.mark.parametrize("kind, key, value", [("event", "hand_prob", 1.5), ("event", "flicker_depth_max", -0.1),
                                              ("frame", "hand3d_prob", -0.2), ("frame", "readout_s", -1.0)])
def test_bad_effect_parameters_are_refused(kind, key, value):
    with pytest.raises(InputError) as err:
        registry.data_config(kind, "cpu", **{key: value})
    assert key.split("_")[0] in str(err.value)


def _event_pair(ctx, seed, **on):
    """The same event sample with an effect on and (drawing the same numbers) off."""
    still = dict(noise=False, input_size=48)
    base = registry.data_config("event", "cpu", **still, **{k: 1e-12 for k in on})
    cfg = registry.data_config("event", "cpu", **still, **on)
    a = generate_event_sample(np.random.default_rng(seed), base, ctx, return_info=True)
    b = generate_event_sample(np.random.default_rng(seed), cfg, ctx, return_info=True)
    return a, b


def test_the_hand_adds_its_events_and_leaves_the_label(ctx):
    a, b = _event_pair(ctx, 3, hand_prob=1.0)
    assert a["info"]["hand"] == 0.0 and b["info"]["hand"] == 1.0
    assert np.array_equal(a["label"], b["label"])
    diff = np.abs(b["spikes"].astype(np.float32) - a["spikes"].astype(np.float32)).sum()
    assert diff > 0.1 * np.abs(a["spikes"].astype(np.float32)).sum()


@pytest.mark.parametrize("effect", [{"flicker_prob": 1.0, "flicker_depth_max": 0.3}, {"distractor_prob": 1.0}])
def test_flicker_and_a_passer_by_fire_events_without_any_motion_of_the_object(ctx, effect):
    still = dict(max_translation_m=1e-9, max_rotation_deg=1e-9)
    a, b = _event_pair(ctx, 11, **effect, **still)
    quiet = np.abs(a["spikes"].astype(np.float32)).sum()
    busy = np.abs(b["spikes"].astype(np.float32)) > 0
    assert quiet < 5 and busy.any(axis=0).mean() > 0.05


def test_a_3d_hand_in_the_rgbd_pair_hides_part_of_the_object(ctx):
    base = registry.data_config("frame", "cpu", hand3d_prob=1e-12)
    cfg = registry.data_config("frame", "cpu", hand3d_prob=1.0)
    a = make_frame_pair(np.random.default_rng(4), base, ctx, degrade=False)
    b = make_frame_pair(np.random.default_rng(4), cfg, ctx, degrade=False)
    assert np.array_equal(a.label, b.label) and np.array_equal(a.a, b.a)  # the render A has no hand
    hidden = a.observation.mask & ~b.observation.mask
    assert hidden.sum() > 0.02 * a.observation.mask.sum()
    # Where the hand hides the object, B's depth is the hand's: in front of the object's surface.
    assert np.median(b.observation.depth[hidden]) < np.median(a.observation.depth[hidden])


@pytest.mark.parametrize("effect", [{"rolling_shutter_prob": 1.0, "readout_s": 0.03},
                                    {"depth_offset_max_s": 0.01}])
def test_timing_effects_change_b_only_when_the_object_moves(ctx, effect):
    base = registry.data_config("frame", "cpu", hand3d_prob=1e-12)  # draws the same numbers, no effect
    cfg = registry.data_config("frame", "cpu", **effect)
    T = np.array([[1.0, 0, 0, 0.01], [0, 1, 0, -0.02], [0, 0, 1, 0.6], [0, 0, 0, 1]])
    still = (np.zeros(3), np.zeros(3))
    moving = (np.array([0.015, -0.01, 0.005]), np.array([0.1, 0.2, -0.15]))
    kw = dict(T_prior=T, degrade=False)
    rs = [make_frame_pair(np.random.default_rng(2), c, ctx, delta=still, **kw).observation for c in (base, cfg)]
    assert np.array_equal(rs[0].rgb, rs[1].rgb) and np.array_equal(rs[0].depth, rs[1].depth)
    rm = [make_frame_pair(np.random.default_rng(2), c, ctx, delta=moving, **kw).observation for c in (base, cfg)]
    assert not (np.array_equal(rm[0].rgb, rm[1].rgb) and np.array_equal(rm[0].depth, rm[1].depth))


def test_depth_artifacts_only_remove_or_mix_depth(ctx):
    base = registry.data_config("frame", "cpu", depth_artifacts_prob=1e-12)
    cfg = registry.data_config("frame", "cpu", depth_artifacts_prob=1.0)
    a = make_frame_pair(np.random.default_rng(6), base, ctx, degrade=False).observation
    b = make_frame_pair(np.random.default_rng(6), cfg, ctx, degrade=False).observation
    changed = a.depth != b.depth
    assert changed.any()
    # A changed pixel is dropped, or a flying pixel between the nearest and farthest depth seen.
    valid = a.depth[a.depth > 0]
    assert ((b.depth[changed] == 0) | ((b.depth[changed] >= valid.min() - 1e-6)
                                       & (b.depth[changed] <= valid.max() + 1e-6))).all()


def test_validate_under_realism_reports_it_and_refuses_an_unknown_mode():
    from rgbde.learn.validate import validate

    real = validate("frame", samples=4, seed=9, progress=False, realism="real")
    clean = validate("frame", samples=4, seed=9, progress=False, realism="clean")
    assert real["realism"] == "real" and real["samples"] == 4
    assert (clean["trans_err_mm"], clean["rot_err_deg"]) != (real["trans_err_mm"], real["rot_err_deg"])
    # "stored" is the weights' own config: "real" for weights trained with the effects, else "clean".
    from rgbde.learn.weights import read_metadata, shipped_path

    stored = validate("frame", samples=4, seed=9, progress=False)
    trained_real = read_metadata(shipped_path("frame"))["data_config"].get("hand3d_prob", 0.0) > 0
    same = real if trained_real else clean
    assert (stored["trans_err_mm"], stored["rot_err_deg"]) == (same["trans_err_mm"], same["rot_err_deg"])
    with pytest.raises(InputError):
        validate("frame", samples=4, seed=9, progress=False, realism="sometimes")


def test_effect_configs_round_trip_through_json():
    for kind in ("event", "frame"):
        cfg = registry.data_config(kind, "cpu-real")
        back = registry.config_from_dict(type(cfg), registry.config_as_stored(cfg), where="test")
        assert dataclasses.asdict(back) == dataclasses.asdict(cfg)
