"""RGB-D training pairs (Garon et al.) against known truth: distributions, crops, depth, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from rgbde.errors import RendererUnavailable
from rgbde.geometry import apply_delta, delta_between, make_pose, matrix_from_rotvec
from rgbde.learn.frame_samples import (
    MISSING_DEPTH_M,
    FrameDataConfig,
    denormalise_label,
    frame_input_from_observation,
    generate_frame_sample,
    make_frame_pair,
    normalise_label,
    prior_window,
    render_input,
    sample_delta,
    sample_prior_pose,
    to_network_input,
)

CFG = FrameDataConfig(input_size=96)


@pytest.fixture(scope="module")
def ctx():
    from rgbde.learn.context import GenerationContext

    c = GenerationContext()
    try:
        c.renderer
    except RendererUnavailable as exc:
        pytest.skip(str(exc))
    return c


def _ks_uniform(x, lo, hi):
    return stats.kstest(x, "uniform", args=(lo, hi - lo)).pvalue


# ------------------------------------------------------------ sampling, no rendering


def test_deltas_respect_ranges_and_directions_are_uniform():
    cfg = FrameDataConfig()
    rng = np.random.default_rng(7)
    t, r = map(np.array, zip(*[sample_delta(rng, cfg) for _ in range(3000)]))
    t_mag, r_mag = np.linalg.norm(t, axis=1), np.linalg.norm(r, axis=1)
    assert t_mag.max() <= cfg.trans_range_m and r_mag.max() <= cfg.rot_range_rad
    assert _ks_uniform(t_mag, 0.0, cfg.trans_range_m) > 1e-3
    assert _ks_uniform(r_mag, 0.0, cfg.rot_range_rad) > 1e-3
    for v, mag in ((t, t_mag), (r, r_mag)):
        d = v / mag[:, None]
        # Uniform on the sphere: cos(polar angle) ~ U(-1, 1), azimuth ~ U(-pi, pi), any axis.
        for axis in range(3):
            assert _ks_uniform(d[:, axis], -1.0, 1.0) > 1e-3
        assert _ks_uniform(np.arctan2(d[:, 1], d[:, 0]), -math.pi, math.pi) > 1e-3
    label = normalise_label(t, r, cfg)
    assert label.dtype == np.float32 and np.abs(label).max() <= 1.0


def test_prior_poses_are_on_the_optical_axis_with_uniform_viewpoints():
    rng = np.random.default_rng(3)
    poses = np.array([sample_prior_pose(rng, CFG) for _ in range(2000)])
    R = poses[:, :3, :3]
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(poses[:, :2, 3], 0.0, atol=1e-15)
    assert _ks_uniform(poses[:, 2, 3], *CFG.radius_range_m) > 1e-3
    # Uniform orientation: every object axis seen from the camera is uniform on the sphere.
    for axis in range(3):
        assert _ks_uniform(R[:, 2, axis], -1.0, 1.0) > 1e-3
        assert _ks_uniform(R[:, 0, axis], -1.0, 1.0) > 1e-3


def test_labels_round_trip_through_normalisation():
    rng = np.random.default_rng(11)
    cfg = FrameDataConfig()
    T_prior = sample_prior_pose(rng, cfg)
    t_d, r_d = sample_delta(rng, cfg)
    T_next = apply_delta(T_prior, t_d, r_d)
    label = normalise_label(*delta_between(T_prior, T_next), cfg)
    t_back, r_back = denormalise_label(label, cfg)
    np.testing.assert_allclose(t_back, t_d, atol=1e-8)
    np.testing.assert_allclose(r_back, r_d, atol=1e-7)
    np.testing.assert_allclose(apply_delta(T_prior, t_back, r_back), T_next, atol=1e-6)


def test_network_input_depth_is_relative_with_a_missing_constant():
    rgb = np.full((4, 4, 3), 255, np.uint8)
    depth = np.array([[0.0, 0.6, 0.65, 5.0]] * 4, np.float32)
    x = to_network_input(rgb, depth, 0.6)
    assert x.shape == (4, 4, 4) and x.dtype == np.float16
    np.testing.assert_allclose(x[:3], 1.0)
    np.testing.assert_allclose(x[3, 0], [MISSING_DEPTH_M, 0.0, 0.05, MISSING_DEPTH_M], atol=1e-3)


# ------------------------------------------------------------ rendered samples


def test_sample_shapes_ranges_and_determinism(ctx):
    s1 = generate_frame_sample(np.random.default_rng(5), CFG, ctx)
    s2 = generate_frame_sample(np.random.default_rng(5), CFG, ctx)
    s3 = generate_frame_sample(np.random.default_rng(6), CFG, ctx)
    assert set(s1) == {"a", "b", "label"}
    for key, shape, dtype in (("a", (4, 96, 96), np.float16), ("b", (4, 96, 96), np.float16),
                              ("label", (6,), np.float32)):
        assert s1[key].shape == shape and s1[key].dtype == dtype
        np.testing.assert_array_equal(s1[key], s2[key])
        assert np.all(np.isfinite(s1[key]))
    assert not np.array_equal(s1["b"], s3["b"])
    assert np.abs(s1["label"]).max() <= 1.0
    for key in ("a", "b"):
        assert 0.0 <= s1[key][:3].min() and s1[key][:3].max() <= 1.0
        assert np.abs(s1[key][3]).max() <= MISSING_DEPTH_M


def test_render_depth_at_crop_centre_is_relative_to_the_object_centre(ctx):
    rng = np.random.default_rng(21)
    camera = ctx.rgb_camera
    radius = 0.5 * ctx.object_model.diameter_m
    checked = 0
    for _ in range(6):
        T_prior = sample_prior_pose(rng, CFG)
        a = make_frame_pair(rng, CFG, ctx, T_prior=T_prior, degrade=False).a.astype(np.float32)
        centre = a[3, 46:50, 46:50]
        hit = centre < MISSING_DEPTH_M
        if not hit.any():
            continue  # the ray through the origin misses this view of the object
        assert np.all(np.abs(centre[hit]) <= radius + 1e-3)
        # Known truth: the full-frame render's depth at the projected origin, minus its z.
        full = ctx.renderer.render(ctx.mesh, T_prior, camera)
        u, v = camera.project(T_prior[:3, 3])
        d = full.depth[int(round(v)) - 1:int(round(v)) + 2, int(round(u)) - 1:int(round(u)) + 2]
        d = d[d > 0]
        if d.size:
            assert abs(np.median(centre[hit]) - (np.median(d) - T_prior[2, 3])) < 0.01
        checked += 1
    assert checked >= 3


def test_observation_uses_the_prior_crop_window(ctx):
    """A pure lateral translation shifts the object in B by its projection through the prior crop."""
    cfg = FrameDataConfig(input_size=128)
    T_prior = make_pose(matrix_from_rotvec(np.array([0.4, -1.1, 0.3])), np.array([0.0, 0.0, 0.9]))
    t_d = np.array([0.015, -0.01, 0.0])
    pair = make_frame_pair(np.random.default_rng(0), cfg, ctx, T_prior=T_prior,
                           delta=(t_d, np.zeros(3)), degrade=False)
    assert pair.window == prior_window(ctx.rgb_camera, T_prior, ctx)
    crop_cam = pair.window.camera(ctx.rgb_camera, cfg.input_size)

    def centroid(mask):
        v, u = np.nonzero(mask)
        return np.array([u.mean(), v.mean()])

    shift = centroid(pair.observation.mask) - centroid(pair.render.mask)
    expected = crop_cam.project(pair.T_next[:3, 3]) - crop_cam.project(T_prior[:3, 3])
    assert np.linalg.norm(expected) > 8.0  # about 11 px at 128 px
    np.testing.assert_allclose(shift, expected, atol=1.5)
    np.testing.assert_allclose(pair.label, normalise_label(t_d, np.zeros(3), cfg), atol=1e-6)


def test_runtime_preprocessing_matches_training_crops(ctx):
    """Cropping a full frame (tracker) equals rendering into the crop (training)."""
    rng = np.random.default_rng(2)
    T_prior = sample_prior_pose(rng, CFG)
    T_prior[:3, 3] = [0.05, -0.03, 0.7]  # off the optical axis, as in tracking
    camera = ctx.rgb_camera
    full = ctx.renderer.render(ctx.mesh, T_prior, camera, light_dir=(0.0, 0.0, -1.0), ambient_ratio=0.5)
    a, b = frame_input_from_observation(full.rgb, full.depth, camera, T_prior, ctx, 96)
    assert a.shape == b.shape == (4, 96, 96)
    ref = render_input(ctx, camera, T_prior, 96)
    assert np.array_equal(a, to_network_input(ref.rgb, ref.depth, T_prior[2, 3]))
    diff = np.abs(a.astype(np.float32) - b.astype(np.float32))
    assert np.median(diff[:3]) < 0.02
    assert np.mean(diff[3] > 0.02) < 0.05  # only silhouette pixels may differ
