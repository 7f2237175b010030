"""Synthetic trajectories and rendered sequences: known truth, determinism, bad input."""

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.geometry import compose, make_pose, transform_points
from rgbde.io import load_sequence
from rgbde.rig import default_rig
from rgbde.synth.sequence import SequenceConfig, motion_sample_times, simulate_sequence
from rgbde.synth.trajectory import load_trajectory, random_trajectory


def test_random_trajectory_respects_speed_bounds_and_seed():
    tr = random_trajectory(3, max_speed_m_s=0.5, max_angular_speed_deg_s=120.0)
    t = np.linspace(0, 10, 10_001)
    P = tr.poses(t)
    speed = np.linalg.norm(np.diff(P[:, :3, 3], axis=0), axis=1) / np.diff(t)
    assert speed.max() <= 0.5 + 1e-6
    assert speed.max() > 0.2  # the bound is approached, not vacuous
    assert np.allclose(random_trajectory(3).poses(t[:5]), random_trajectory(3).poses(t[:5]))
    assert not np.allclose(random_trajectory(4).poses(t[:5]), random_trajectory(3).poses(t[:5]))


def test_motion_sample_times_bound_image_motion():
    rig = default_rig()
    tr = random_trajectory(1, max_speed_m_s=1.0, max_angular_speed_deg_s=360.0)
    pts = np.random.default_rng(0).uniform(-0.08, 0.08, (50, 3))

    def poses(t_us):
        return compose(rig.T_event_rgb, tr.poses(np.asarray(t_us) / 1e6))

    times = motion_sample_times(poses, rig.event_camera, pts, 0, 33_333, max_px=0.5)
    assert times[0] == 0 and times[-1] == 33_333 and np.all(np.diff(times) > 0)
    px = rig.event_camera.project(transform_points(poses(times), pts[None]))
    assert np.linalg.norm(np.diff(px, axis=0), axis=-1).max() <= 0.5 + 1e-6


def test_load_trajectory_interpolates_and_rejects_bad_files(tmp_path):
    good = tmp_path / "traj.npz"
    T = np.stack([make_pose(np.eye(3), [0, 0, 0.5]), make_pose(np.eye(3), [0.1, 0, 0.5])])
    np.savez(good, t_us=np.array([0, 1_000_000]), T_rgb_obj=T)
    tr = load_trajectory(good)
    assert tr.pose(0.5)[:3, 3] == pytest.approx([0.05, 0, 0.5])
    bad = tmp_path / "bad.npz"
    np.savez(bad, t_us=np.array([0, 0]), T_rgb_obj=T)
    with pytest.raises(InputError, match="bad.npz: 't_us' must be strictly increasing"):
        load_trajectory(bad)
    np.savez(bad, times=np.array([0, 1]))
    with pytest.raises(InputError, match="needs arrays 't_us' and 'T_rgb_obj'"):
        load_trajectory(bad)
    with pytest.raises(InputError, match="not found"):
        load_trajectory(tmp_path / "missing.npz")


@pytest.fixture(scope="module")
def short_sequence(tmp_path_factory):
    d = tmp_path_factory.mktemp("seq")
    cfg = SequenceConfig(seconds=0.2, seed=5, rgb_scale=0.25, max_speed_m_s=0.6)
    return simulate_sequence(d / "a.h5", cfg, progress=False), cfg


def test_simulated_sequence_holds_its_truth(short_sequence):
    path, cfg = short_sequence
    rig = default_rig()
    with load_sequence(path) as seq:
        assert seq.num_frames == 7
        np.testing.assert_array_equal(seq.frame_t_us, np.rint(np.arange(7) * 1e6 / 30))
        tr = random_trajectory(cfg.seed, max_speed_m_s=cfg.max_speed_m_s)
        np.testing.assert_allclose(seq.T_rgb_obj, tr.poses(seq.frame_t_us / 1e6))
        np.testing.assert_allclose(seq.T_event_rgb, rig.T_event_rgb)
        ev = seq.event_array()
        assert len(ev) > 1000 and np.all(np.diff(ev["t"]) >= 0)
        assert ev["t"].min() >= 0 and ev["t"].max() <= seq.frame_t_us[-1]
        # Depth at the object's centre pixel is about the object's distance.
        rgb, depth = seq.frame(3)
        u, v = np.rint(seq.rgb_camera.project(seq.T_rgb_obj[3][:3, 3])).astype(int)
        assert abs(depth[v, u] - seq.T_rgb_obj[3][2, 3]) < 0.1
        # Without the object, signal events sit on the object: most events near its projection.
        T_ev = compose(seq.T_event_rgb, seq.T_rgb_obj[3])
        cu, cv = seq.event_camera.project(T_ev[:3, 3])
        w = seq.events_between(int(seq.frame_t_us[2]), int(seq.frame_t_us[3]))
        near = np.hypot(w["x"] - cu, w["y"] - cv) < 60
        assert near.mean() > 0.3  # noise is uniform over the sensor and covers ~13% of it near the object


def test_simulated_sequence_is_deterministic(short_sequence, tmp_path):
    path, cfg = short_sequence
    again = simulate_sequence(tmp_path / "b.h5", cfg, progress=False)
    with load_sequence(path) as a, load_sequence(again) as b:
        np.testing.assert_array_equal(a.event_array(), b.event_array())
        np.testing.assert_array_equal(np.asarray(a.rgb), np.asarray(b.rgb))
        np.testing.assert_array_equal(np.asarray(a.depth), np.asarray(b.depth))


def test_simulate_refuses_to_overwrite(short_sequence):
    path, cfg = short_sequence
    with pytest.raises(InputError, match="exists"):
        simulate_sequence(path, cfg, progress=False)


def test_swaying_background_fires_events_away_from_the_object(short_sequence, tmp_path):
    """A static background makes no events of its own; a swaying one fires them all over the sensor."""
    from dataclasses import replace

    from rgbde.synth.sequence import background_offset_px

    path, cfg = short_sequence
    sway = replace(cfg, background_sway_px_s=300.0, noise=False)
    still = replace(cfg, noise=False)
    t = np.linspace(0, 2e6, 2001)
    speed = np.abs(np.diff(background_offset_px(sway, t))) / np.diff(t / 1e6)
    assert speed.max() == pytest.approx(300.0, rel=1e-3)  # the configured peak speed
    counts = {}
    for name, c in (("still", still), ("sway", sway)):
        p = simulate_sequence(tmp_path / f"{name}.h5", c, progress=False)
        with load_sequence(p) as seq:
            far = 0
            for i in range(1, seq.num_frames):
                T_ev = compose(seq.T_event_rgb, seq.T_rgb_obj[i])
                cu, cv = seq.event_camera.project(T_ev[:3, 3])
                w = seq.events_between(int(seq.frame_t_us[i - 1]), int(seq.frame_t_us[i]))
                far += int((np.hypot(w["x"] - cu, w["y"] - cv) > 120).sum())
            counts[name] = far
            rgb0 = np.asarray(seq.rgb[0])
        counts[name + "_rgb0"] = rgb0
    assert counts["still"] == 0  # no noise, static background: nothing fires far from the object
    assert counts["sway"] > 5000, counts["sway"]
    # Same seed, same photo and object: the frames differ only because the background moved.
    assert np.abs(counts["sway_rgb0"].astype(int) - counts["still_rgb0"].astype(int)).mean() < 1.0  # t=0: no shift
