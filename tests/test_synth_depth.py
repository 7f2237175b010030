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
