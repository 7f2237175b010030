"""Depth correction on the synthetic rig's biased depth maps."""

import numpy as np
import pytest

from rgbde.calib.depth_correction import (
    CornerDepths,
    DepthCorrection,
    calibrate_depth,
    fit_depth_correction,
    sample_depth,
)
from rgbde.calib.synthetic import DepthBias, default_cameras, make_synthetic_rig
from rgbde.errors import InputError


@pytest.fixture(scope="module")
def rig():
    # boards at 0.7-1.3 m, in the Kinect's range
    return make_synthetic_rig(n_views=12, noise_px=0.1, seed=11, cameras={"depth": default_cameras()["depth"]},
                              distance_m=(0.7, 1.3), max_tilt_deg=40)


def test_depth_bias_corrected_below_1mm(rig):
    views = sorted(rig.observations["depth"])
    maps = [rig.depth_map(v) for v in views]
    obs = [rig.observations["depth"][v] for v in views]
    calib = calibrate_depth(maps, rig.cameras["depth"], obs, degree=2, heldout_every=4)
    test = calib.test_stats
    assert test["n"] > 200
    assert 7.5e-3 < test["mae_before_m"] < 9.5e-3  # the synthetic bias: about 8.5 mm
    assert test["mae_after_m"] < 1e-3  # held-out views, after correction
    assert abs(test["mean_after_m"]) < 3e-4
    # the fitted polynomial is the synthetic one
    z = np.linspace(0.6, 1.4, 10)
    np.testing.assert_allclose(calib.correction.error_m(z), DepthBias()(z), atol=4e-4)


def test_apply_keeps_missing_depth_and_the_input():
    corr = DepthCorrection((0.002, 0.006, 0.0), 2, (0.3, 3.0))
    depth = np.array([[0.0, 1.0], [2.0, 0.5]], np.float32)
    before = depth.copy()
    out = corr.apply(depth)
    np.testing.assert_array_equal(depth, before)
    assert out.dtype == np.float32 and out[0, 0] == 0.0
    assert out[0, 1] == pytest.approx(1.0 - 0.008)
    back = DepthCorrection.from_dict(corr.to_dict())
    assert back == corr


def test_fit_is_robust_to_flying_pixels():
    rng = np.random.default_rng(0)
    z = rng.uniform(0.5, 2.0, 400)
    err = 0.004 + 0.003 * z + rng.normal(0, 0.0005, z.size)
    err[:10] = 0.3  # flying pixels at depth edges
    corr = fit_depth_correction(CornerDepths(z, z + err, np.zeros(z.size, int)), degree=1)
    assert corr.coeffs == pytest.approx((0.004, 0.003), abs=5e-4)


def test_sampling_and_errors():
    d = np.array([[1.0, 2.0], [3.0, 0.0]])
    assert sample_depth(d, np.array([[0.5, 0.0]]))[0] == pytest.approx(1.5)  # the 0 has no weight here
    assert np.isnan(sample_depth(d, np.array([[0.5, 0.5]]))[0])  # a missing neighbour
    assert np.isnan(sample_depth(d, np.array([[-0.5, 0.0]]))[0])  # outside the map
    assert sample_depth(d, np.array([[1.0, 1.0]]), window=1)[0] == pytest.approx(2.0)
    with pytest.raises(InputError, match="too few"):
        fit_depth_correction(CornerDepths(np.ones(2), np.ones(2), np.zeros(2, int)), degree=2)
