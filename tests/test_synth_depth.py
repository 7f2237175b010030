"""The Kinect-like depth model: bias and noise as specified, holes at edges."""

import numpy as np

from rgbde.synth.kinect_depth import KinectDepthModel


def test_bias_and_noise_match_the_model():
    m = KinectDepthModel(dropout_prob=0.0)
    z = np.full((200, 200), 0.8)
    out = m.apply(z, np.random.default_rng(0))
    err = out[out > 0] - 0.8
    assert abs(err.mean() - m.bias(0.8)) < 2e-4
    assert abs(err.std() - np.hypot(m.sigma(0.8), 0.001 / np.sqrt(12))) < 2e-4
    np.testing.assert_allclose(out[out > 0] / 0.001, np.rint(out[out > 0] / 0.001), atol=1e-3)  # mm steps


def test_holes_at_discontinuities_and_missing_stays_missing():
    z = np.full((50, 50), 1.2)
    z[10:40, 10:40] = 0.6
    z[0, :] = 0
    out = KinectDepthModel(edge_drop_prob=1.0, dropout_prob=0.0).apply(z, np.random.default_rng(1))
    assert (out[0] == 0).all()
    assert (out[10:40, 10] == 0).all() and (out[10:40, 9] == 0).all()  # both sides of the edge
    assert (out[20:30, 20:30] > 0).all()


def test_simulated_calibration_recovers_the_sensor_bias():
    from rgbde.synth.kinect_depth import calibrated_correction

    model = KinectDepthModel()
    corr = calibrated_correction(model)
    z_true = np.linspace(0.4, 1.3, 40)
    measured = z_true + model.bias(z_true)
    # The correction is a function of the measured depth and removes the bias to < 0.2 mm.
    assert np.abs(corr.apply(measured.astype(np.float32)) - z_true).max() < 2e-4
    assert model.bias(0.6) > 4e-3  # the bias it removes is a few millimetres
    assert calibrated_correction(model) is corr  # cached: one calibration per sensor model


def test_sequence_depth_is_calibrated_unless_asked_not_to(tmp_path):
    from rgbde.io import load_sequence
    from rgbde.synth.sequence import SequenceConfig, simulate_sequence

    base = dict(seconds=0.1, seed=7, motion="slow", rgb_scale=0.25, noise=False)
    depths, metas = {}, {}
    for name, kw in {"ideal": {}, "calibrated": {"kinect_depth": True},
                     "raw": {"kinect_depth": True, "depth_calibrated": False}}.items():
        path = simulate_sequence(tmp_path / f"{name}.h5", SequenceConfig(**base, **kw), progress=False)
        with load_sequence(path) as seq:
            depths[name], metas[name] = np.asarray(seq.depth[:]), seq.meta
    ideal = depths["ideal"]
    bias = KinectDepthModel().bias
    for name, expect_bias in (("calibrated", False), ("raw", True)):
        depth = depths[name]
        both = (depth > 0) & (ideal > 0) & (ideal < 1.0)  # the object's pixels (the background is at 1.2 m)
        assert both.sum() > 500
        err = float(np.mean(depth[both] - ideal[both]))
        if expect_bias:
            assert abs(err - float(np.mean(bias(ideal[both])))) < 3e-4
        else:
            assert abs(err) < 3e-4
    assert metas["calibrated"]["depth_correction"]["degree"] == 2
    assert metas["raw"]["depth_correction"] is None
