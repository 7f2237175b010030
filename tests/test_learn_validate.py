"""Per-axis errors of ``rgbde validate``: units and known cases; error bins; the predicted-vs-true plot."""

import numpy as np
import pytest

from rgbde.learn import registry
from rgbde.learn.validate import AXES, delta_components, error_breakdown, per_axis_errors


def test_components_are_in_mm_and_degrees():
    spec = registry.kind_spec("frame")  # 2 cm, 20 deg
    label = np.array([[0.5, -1.0, 0.0, 0.25, 0.0, -0.5]])
    np.testing.assert_allclose(delta_components(label, spec), [[10.0, -20.0, 0.0, 5.0, 0.0, -10.0]])


def test_per_axis_errors_of_perfect_zero_and_biased_predictors():
    spec = registry.kind_spec("event")
    label = np.random.default_rng(0).uniform(-1, 1, (200, 6))
    perfect = per_axis_errors(label, label, spec)
    zero = per_axis_errors(np.zeros_like(label), label, spec)
    assert list(perfect) == list(AXES)
    for a in AXES:
        assert perfect[a]["rmse"] == pytest.approx(0.0, abs=1e-9) and perfect[a]["corr"] == pytest.approx(1.0)
        assert zero[a]["rmse"] == pytest.approx(zero[a]["zero_rmse"]) and zero[a]["corr"] == 0.0
    biased = label.copy()
    biased[:, 2] += 0.1  # tz off by 0.1 of 4 cm = 4 mm, the other axes exact
    got = per_axis_errors(biased, label, spec)
    assert got["tz"]["rmse"] == pytest.approx(4.0) and got["tx"]["rmse"] == pytest.approx(0.0, abs=1e-9)


def test_delta_scatter_plot_writes_a_png(tmp_path):
    from rgbde.viz.plots import delta_scatter_plot

    true = np.random.default_rng(1).normal(size=(50, 6))
    errors = {a: {"rmse": 0.5, "zero_rmse": 1.0} for a in AXES}
    path = delta_scatter_plot(true * 0.5, true, errors, tmp_path / "deltas.png", title="test")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_error_breakdown_values():
    err = {"e": np.arange(8.0)}
    out = error_breakdown(err, {"f": np.array([5, 1, 2, 2, 2, 2, 7, 8])}, bins=4)["f"]
    # Quartile edges 2, 2, 5.5: the tied twos make one edge (values on an edge go up), so three bins.
    assert [(b["lo"], b["hi"], b["n"]) for b in out] == [(1, 1, 1), (2, 5, 5), (7, 8, 2)]
    assert out[0]["e"] == 1.0
    assert out[1]["e"] == pytest.approx(np.mean([0, 2, 3, 4, 5]))
    assert out[2]["e"] == pytest.approx(np.mean([6, 7]))


def test_error_breakdown_of_a_constant_factor_or_one_sample_is_one_bin():
    out = error_breakdown({"e": np.arange(5.0)}, {"f": np.full(5, 2.0)})["f"]
    assert out == [{"lo": 2.0, "hi": 2.0, "n": 5, "e": 2.0}]
    assert error_breakdown({"e": np.array([3.0])}, {"f": np.array([0.5])})["f"] == [
        {"lo": 0.5, "hi": 0.5, "n": 1, "e": 3.0}]
