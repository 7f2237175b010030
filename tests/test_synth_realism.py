"""The realism effects of simulated sequences, each against known truth."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import h5py
import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.geometry import make_pose, matrix_from_rotvec
from rgbde.synth.realism import CLEAN, EFFECTS, REAL, RealismConfig, realism_config

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")


def _tiny(realism=CLEAN, seed=3, seconds=0.2, **kw):
    from rgbde.synth.sequence import SequenceConfig

    base = dict(seconds=seconds, seed=seed, motion="paper", rgb_scale=0.25, exposure_s=0.008, kinect_depth=True,
                realism=realism)
    base.update(kw)
    return SequenceConfig(**base)


def _datasets_hash(path) -> str:
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        names = []
        f.visititems(lambda n, o: names.append(n) if isinstance(o, h5py.Dataset) else None)
        for n in sorted(names):
            h.update(n.encode())
            h.update(np.ascontiguousarray(f[n][()]).tobytes())
    return h.hexdigest()


def _attrs_hash(path) -> str:
    h = hashlib.sha256()
    with h5py.File(path, "r") as f:
        for k in sorted(f.attrs):
            h.update(k.encode())
            h.update(str(f.attrs[k]).encode())
    return h.hexdigest()


def _meta(path) -> dict:
    with h5py.File(path, "r") as f:
        return json.loads(f.attrs["meta"])


# ---------------------------------------------------------------- presets and flags


def test_clean_reproduces_the_bytes_of_the_sequences_before_realism(tmp_path):
    """Hashes of a 0.2 s sequence made by the code before the realism effects existed (commit b2127e7)."""
    from rgbde.synth.sequence import simulate_sequence

    path = simulate_sequence(tmp_path / "c.h5", _tiny(seconds=0.2), progress=False)
    assert _datasets_hash(path) == "bfacf476f6c1bf43e85ed4b6d05eec71b90028375058aa195b8a2e154f13d983"
    assert _attrs_hash(path) == "44744a2c1e86995664cf21098c16812bff1576c3a902c03ba2591359339196ba"


def test_presets_and_effect_lists():
    assert CLEAN.effects == ()
    assert REAL.effects == EFFECTS
    assert realism_config("real") == REAL
    only = realism_config("hand,davis")
    assert only.effects == ("hand", "davis")
    assert only.threshold_mismatch == REAL.threshold_mismatch and only.flicker_depth == 0
    assert realism_config("real", flicker_hz=120.0, flicker_depth=None).flicker_hz == 120.0


@pytest.mark.parametrize("spec, overrides, flag", [
    ("hands", {}, "--realism"),
    ("hand,nope", {}, "--realism"),
    ("", {}, "--realism"),
    ("real", {"flicker_depth": -0.1}, "--flicker-depth"),
    ("real", {"hand_occlusion": (0.2, 1.2)}, "--hand-occlusion"),
    ("real", {"hand_occlusion": (0.5, 0.2)}, "--hand-occlusion"),
    ("real", {"readout_s": float("nan")}, "--readout-s"),
    ("real", {"hot_pixels": -3}, "--hot-pixels"),
])
def test_bad_effect_names_and_parameters_name_the_flag(spec, overrides, flag):
    with pytest.raises(InputError) as err:
        realism_config(spec, **overrides)
    assert flag in str(err.value)


# ---------------------------------------------------------------- the hand


def test_hand_hides_the_fraction_the_metadata_states(tmp_path):
    from rgbde.assets import load_object
    from rgbde.io import load_sequence
    from rgbde.render import Renderer
    from rgbde.synth.hand import Grasp, Hand
    from rgbde.synth.real_scene import occluded_fraction
    from rgbde.synth.sequence import simulate_sequence

    path = simulate_sequence(tmp_path / "h.h5", _tiny(realism_config("hand"), seed=5), progress=False)
    meta = _meta(path)
    fractions = np.array(meta["hand"]["occluded_fraction"])
    g = meta["hand"]["grasp"]
    hand = Hand(Grasp(np.array(g["T_obj_hand"]), np.array(g["elbow_rgb_m"]), np.array(g["skin_rgb"]),
                      np.array(g["sleeve_rgb"]), tuple(g["curl_deg"])))
    obj, renderer = load_object(None), Renderer()
    with load_sequence(path) as seq:
        assert len(fractions) == seq.num_frames
        for i in (0, seq.num_frames - 1):
            T = seq.T_rgb_obj[i]
            full = renderer.render(obj.mesh, T, seq.rgb_camera).mask
            visible = renderer.render(obj.mesh, T, seq.rgb_camera, extras=hand.extras(T)).mask
            assert abs(occluded_fraction(full, visible) - fractions[i]) < 1e-3
            # The hand is in the colour frame: skin where the object's silhouette is hidden.
            hidden = full & ~visible
            assert hidden.sum() > 0
            assert np.abs(seq.frame(i)[0][hidden].astype(float).mean(0) - 255 * np.array(g["skin_rgb"])).max() < 60
    lo, hi = REAL.hand_occlusion
    assert lo <= meta["hand"]["occluded_fraction_first_frame"] <= hi
    assert 0.05 < fractions.mean() < 0.7


def test_grasps_vary_with_the_seed_and_hide_the_usual_share():
    from rgbde.assets import load_object
    from rgbde.render import Renderer
    from rgbde.synth.hand import Hand, draw_grasp
    from rgbde.synth.real_scene import occluded_fraction
    from rgbde.rig import default_rig

    cam = default_rig().rgb_camera.scaled(0.25)
    obj, renderer = load_object(None), Renderer()
    T = make_pose(matrix_from_rotvec(np.array([2.5, 0.4, 0.1])), np.array([0.0, 0.0, 0.6]))
    full = renderer.render(obj.mesh, T, cam).mask
    fracs, skins = [], []
    for seed in range(12):
        grasp = draw_grasp(np.random.default_rng(seed), T, 0.5 * obj.diameter_m)
        skins.append(grasp.skin_rgb)
        fracs.append(occluded_fraction(full, renderer.render(obj.mesh, T, cam, extras=Hand(grasp).extras(T)).mask))
    assert 0.1 < np.median(fracs) < 0.5
    assert np.ptp(np.array(skins)[:, 0]) > 0.1


# ---------------------------------------------------------------- lighting


@pytest.mark.parametrize("hz", [100.0, 120.0])
def test_flicker_puts_the_event_rate_peak_at_its_frequency(tmp_path, hz):
    from rgbde.io import load_sequence
    from rgbde.synth.sequence import simulate_sequence

    realism = realism_config("lighting", flicker_hz=hz, flicker_depth=0.15, light_change=0.0)
    cfg = _tiny(realism, seconds=0.5, motion="custom", max_speed_m_s=1e-4, max_angular_speed_deg_s=1e-3,
                noise=False)
    path = simulate_sequence(tmp_path / "f.h5", cfg, progress=False)
    with load_sequence(path) as seq:
        ev = seq.events_between(0, 500_000)
    t = ev["t"]
    # Rising light fires ON events, falling light OFF events: the signed rate follows the lamp.
    bins = (t // 250).astype(np.int64)  # 4 kHz rate
    signed = np.bincount(bins, weights=ev["p"].astype(float), minlength=2000)[:2000]
    spectrum = np.abs(np.fft.rfft(signed - signed.mean()))
    freqs = np.fft.rfftfreq(signed.size, d=250e-6)
    assert abs(freqs[np.argmax(spectrum[1:]) + 1] - hz) <= 2.0
    assert t.size > 10_000  # the whole sensor fires


def test_exposure_integrates_the_flicker_row_by_row():
    from rgbde.synth.lighting import Lighting

    light = Lighting(flicker_hz=100.0, flicker_depth=0.1)
    # A whole number of periods averages the flicker out; half a period leaves it.
    assert light.mean_gain(0.0, 0.02) == pytest.approx(1.0, abs=1e-3)
    assert light.mean_gain(0.0, 0.005) == pytest.approx(1.0 + 0.1 * 2 / math.pi, abs=2e-3)


# ---------------------------------------------------------------- rolling shutter


def test_a_rolling_shutter_row_matches_the_render_at_its_own_time():
    from rgbde.assets import load_object
    from rgbde.render import Renderer
    from rgbde.rig import default_rig
    from rgbde.synth.rolling_shutter import rolling_shutter_image, row_times_s
    from rgbde.synth.trajectory import motion_trajectory

    cam = default_rig().rgb_camera.scaled(0.25)
    obj, renderer = load_object(None), Renderer()
    traj = motion_trajectory("fast", 4, 2.0)

    def render(t_s):
        return renderer.render(obj.mesh, traj.pose(t_s), cam).rgb

    t_frame, readout, bands = 0.9, 0.02, 6
    img = rolling_shutter_image(render, t_frame, cam.height, readout, bands)
    times = row_times_s(t_frame, cam.height, readout, bands)
    assert times[0] < t_frame < times[-1] and times[-1] - times[0] == pytest.approx(readout * (1 - 1 / bands))
    for row in (0, cam.height // 2, cam.height - 1):
        assert np.array_equal(img[row], render(times[row])[row].astype(np.float32))
    assert not np.array_equal(img, render(t_frame).astype(np.float32))  # the shear is there


# ---------------------------------------------------------------- depth artifacts


def test_parallax_holes_sit_beside_a_foreground_edge_with_the_baseline_width():
    from rgbde.geometry import CameraModel
    from rgbde.synth.depth_artifacts import parallax_holes

    cam = CameraModel(width=200, height=100, fx=200.0, fy=200.0, cx=99.5, cy=49.5)
    z_bg, z_fg, baseline = 1.0, 0.5, 0.032
    depth = np.full((100, 200), z_bg, np.float32)
    depth[:, 80:120] = z_fg  # a vertical bar in front
    # The depth camera sits at x = -baseline: it sees the bar shifted to the right by f b / z.
    shift_fg, shift_bg = 200 * baseline / z_fg, 200 * baseline / z_bg
    seen = np.full((100, 200), z_bg, np.float32)
    lo = int(round(80 + shift_fg - shift_bg + shift_bg))
    seen[:, int(round(80 + shift_fg)):int(round(120 + shift_fg))] = z_fg
    T = np.eye(4)
    T[0, 3] = baseline
    holes = parallax_holes(depth, seen, cam, T, 0.01)
    row = holes[50]
    cols = np.nonzero(row[:190])[0]
    # Holes: background pixels just right of the bar, ~ f b (1/z_fg - 1/z_bg) = 6.4 px wide.
    assert cols.min() >= 120 and cols.max() <= 128 and 5 <= cols.size <= 8
    assert not row[80:120].any() and lo > 0


def test_flying_pixels_lie_between_the_two_surfaces():
    from rgbde.synth.depth_artifacts import flying_pixel_values

    z = np.full((40, 40), 1.0, np.float32)
    z[:, :20] = 0.5
    where, value = flying_pixel_values(z, np.random.default_rng(0), 1.0, 0.03)
    assert where[:, 19:21].all() and not where[:, :18].any() and not where[:, 22:].any()
    assert ((value[where] >= 0.5) & (value[where] <= 1.0)).all()


# ---------------------------------------------------------------- DAVIS bandwidth


def test_photoreceptor_low_pass_is_slower_in_dim_light():
    from rgbde.events.bandwidth import PhotoreceptorLowPass

    def reached(level):
        f = PhotoreceptorLowPass(100.0, eps=1e-6)
        f(np.full((1, 1), level), 0)
        out = f(np.full((1, 1), 2 * level), 1592)  # one time constant at the full cutoff: 1 / (2 pi 100 Hz)
        return (np.log(out[0, 0]) - np.log(level)) / np.log(2.0)

    # The cutoff follows the new intensity: 100 Hz at full white (level 0.5 -> 1), 10 Hz at 0.1.
    assert reached(0.5) == pytest.approx(1 - math.exp(-1), abs=0.01)
    assert reached(0.05) == pytest.approx(1 - math.exp(-0.1), abs=0.01)


# ---------------------------------------------------------------- the imperfect rig


def test_rig_error_has_the_stated_sizes_and_is_what_the_files_differ_by(tmp_path):
    from rgbde.geometry.rotations import rotation_angle
    from rgbde.io import load_sequence
    from rgbde.rig import default_rig
    from rgbde.synth.sequence import simulate_sequence

    realism = realism_config("rig_error")
    path = simulate_sequence(tmp_path / "r.h5", _tiny(realism, seed=8, noise=False), progress=False)
    clean = simulate_sequence(tmp_path / "c.h5", _tiny(seed=8, noise=False), progress=False)
    truth = _meta(path)["rig_truth"]
    rig = default_rig()
    with load_sequence(path) as seq, load_sequence(clean) as ref:
        d = seq.T_event_rgb @ np.linalg.inv(np.array(truth["T_event_rgb"]))
        assert np.linalg.norm(d[:3, 3]) == pytest.approx(realism.calib_translation_m, rel=1e-6)
        assert math.degrees(float(rotation_angle(d[:3, :3]))) == pytest.approx(realism.calib_rotation_deg, rel=1e-4)
        for written, true in ((seq.event_camera, rig.event_camera), (seq.rgb_camera, rig.rgb_camera.scaled(0.25))):
            assert abs(written.fx / true.fx - 1) == pytest.approx(realism.calib_focal_fraction, rel=1e-6)
            assert math.hypot(written.cx - true.cx, written.cy - true.cy) == pytest.approx(
                realism.calib_principal_px, rel=1e-6)
        offset = truth["event_clock_offset_us"]
        assert 0 <= offset <= 3000
        e, e0 = seq.events_between(-10**7, 10**7), ref.events_between(-10**7, 10**7)
        assert np.array_equal(e["t"] - offset, e0["t"]) and np.array_equal(e["x"], e0["x"])
        assert np.array_equal(seq.frame(3)[0], ref.frame(3)[0])  # rendered with the true rig


# ---------------------------------------------------------------- all on


def test_real_preset_is_deterministic_by_seed_and_records_its_effects(tmp_path):
    from rgbde.synth.sequence import simulate_sequence

    a = simulate_sequence(tmp_path / "a.h5", _tiny(REAL, seed=11, seconds=0.1), progress=False)
    b = simulate_sequence(tmp_path / "b.h5", _tiny(REAL, seed=11, seconds=0.1), progress=False)
    c = simulate_sequence(tmp_path / "c.h5", _tiny(REAL, seed=12, seconds=0.1), progress=False)
    assert _datasets_hash(a) == _datasets_hash(b) and _attrs_hash(a) == _attrs_hash(b)
    assert _datasets_hash(a) != _datasets_hash(c)
    meta = _meta(a)
    assert meta["realism"]["effects"] == list(EFFECTS)
    assert {"hand", "lighting", "distractor", "rig_truth"} <= set(meta)
    assert dataclasses.replace(REAL).to_dict() == meta["realism"]
