"""Weights files: round trip, metadata, wrong input size or kind, ONNX agreement; validation keys."""

import json

import numpy as np
import pytest
import torch

from rgbde.errors import InputError
from rgbde.learn import registry
from rgbde.learn.weights import export_onnx, load_weights, read_metadata, save_weights, training_metadata

SIZE = 48


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(0)
    net = registry.make_network("event", SIZE)
    net.fit_normalisation({}, {"spikes": {"max_abs": 12.5}})
    with torch.no_grad():  # non-trivial batch-norm statistics
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-0.1, 0.1)
                m.running_var.uniform_(0.5, 1.5)
    net.eval()
    cfg = registry.data_config("event", "cpu", input_size=SIZE)
    path = tmp_path_factory.mktemp("w") / "event.safetensors"
    save_weights(path, net, training_metadata("event", cfg, net, epoch=3))
    return path, net


def test_round_trip_and_metadata(weights):
    path, net = weights
    model, meta = load_weights(path, kind="event", input_size=SIZE)
    x = torch.randn(3, 9, SIZE, SIZE) * 5
    with torch.no_grad():
        ref = net(x)
        got = model(x)
    assert (got - ref).abs().max() < 2e-2  # float16 storage
    assert meta["input_size"] == SIZE and meta["kind"] == "event"
    assert meta["normalisation"]["tensor_max"] == pytest.approx(12.5)
    assert meta["trans_range_m"] == 0.04 and meta["rot_range_rad"] == pytest.approx(np.radians(35))
    assert meta["object"]["crop_width_m"] == pytest.approx(0.207)
    assert meta["object"]["diameter_m"] == pytest.approx(0.18, abs=1e-6)
    assert meta["event_camera"]["width"] == 346
    assert meta["data_config"]["bins"] == 9
    assert read_metadata(path) == meta


def test_wrong_size_kind_or_file_is_a_clear_error(weights, tmp_path):
    path, _ = weights
    with pytest.raises(InputError, match="48x48"):
        load_weights(path, input_size=150)
    with pytest.raises(InputError, match="event net, not the frame"):
        load_weights(path, kind="frame")
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(InputError):
        load_weights(bad)
    with pytest.raises(InputError, match="does not exist"):
        load_weights(tmp_path / "missing.safetensors")
    # A file whose tensors do not fit the size its metadata claims.
    from safetensors.torch import load_file, save_file

    meta = read_metadata(path)
    meta["input_size"] = 100
    save_file(load_file(str(path)), str(bad), metadata={"rgbde": json.dumps(meta)})
    with pytest.raises(InputError, match="shape"):
        load_weights(bad)


def test_onnx_matches_pytorch(weights, tmp_path):
    pytest.importorskip("onnxruntime")
    path, _ = weights
    result = export_onnx(path, tmp_path / "event.onnx")
    assert result["max_abs_diff"] < 1e-4


def test_validate_reports_the_keys_and_zero_delta(weights, tmp_path):
    from rgbde.learn.validate import validate

    path, _ = weights
    from rgbde.viz.plots import validation_plots

    r = validate("event", samples=4, seed=1, weights=path, progress=False, return_deltas=True)
    assert r["deltas"]["pred"].shape == r["deltas"]["true"].shape == (4, 6)
    validation_plots(r, tmp_path / "deltas.png")
    assert (tmp_path / "deltas.png").read_bytes()[:4] == b"\x89PNG"
    assert set(r["per_axis"]) == {"tx", "ty", "tz", "rx", "ry", "rz"}
    for key in ("trans_err_mm", "rot_err_deg", "zero_trans_err_mm", "zero_rot_err_deg"):
        assert np.isfinite(r[key]) and r[key] >= 0
    # zero-delta errors are the mean true magnitudes, below the sampling maxima
    assert r["zero_trans_err_mm"] < 40 and r["zero_rot_err_deg"] < 35


def test_registry_kinds():
    with pytest.raises(InputError, match="unknown kind"):
        registry.kind_spec("lidar")
    spec = registry.kind_spec("frame")
    assert spec.trans_range_m == 0.02 and spec.rot_range_rad == pytest.approx(np.radians(20))
    assert registry.kind_spec("event").samples_per_background == 10
    with pytest.raises(InputError, match="scale"):
        registry.data_config("event", "huge")


def test_validate_breakdown_bins_every_sample_by_known_factors(weights):
    from rgbde.learn.validate import validate

    path, _ = weights
    plain = validate("event", samples=8, seed=3, weights=path, progress=False)
    r = validate("event", samples=8, seed=3, weights=path, progress=False, breakdown=True)
    assert r["trans_err_mm"] == plain["trans_err_mm"]  # the same samples with their info
    assert set(r["breakdown"]) == {"translation_mm", "rotation_deg", "distance_m", "contrast", "ambient", "renders"}
    for factor, rows in r["breakdown"].items():
        assert sum(b["n"] for b in rows) == 8
        assert all(b["lo"] <= b["hi"] for b in rows)
        assert all(a["hi"] < b["lo"] for a, b in zip(rows, rows[1:]))  # disjoint, increasing
    # Zero delta's error is the true magnitude: each bin's mean lies inside the bin.
    for b in r["breakdown"]["translation_mm"]:
        assert b["lo"] - 1e-6 <= b["zero_trans_err_mm"] <= b["hi"] + 1e-6
    for b in r["breakdown"]["rotation_deg"]:
        assert b["lo"] - 1e-6 <= b["zero_rot_err_deg"] <= b["hi"] + 1e-3
    distances = r["breakdown"]["distance_m"]
    assert 0.45 <= distances[0]["lo"] and distances[-1]["hi"] <= 0.8  # the paper's U(0.45, 0.8) m



def test_validate_cli_prints_and_plots_the_breakdown(weights, capsys, tmp_path):
    from rgbde.cli.main import main

    path, _ = weights
    assert main(["validate", "event", "--samples", "6", "--seed", "3", "--weights", str(path), "--breakdown",
                 "--no-progress", "--plot", str(tmp_path / "deltas.png")]) == 0
    out = capsys.readouterr().out
    for factor in ("translation_mm", "rotation_deg", "distance_m", "ambient"):
        assert f"by {factor} (network / zero delta):" in out
    for png in ("deltas.png", "deltas_breakdown.png"):
        assert (tmp_path / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png in out


def test_validate_cli_draws_its_plots_outside_the_library(tmp_path):
    """``rgbde validate --plot --breakdown`` draws both PNGs (learn returns data, the CLI draws it)."""
    from rgbde.cli.main import main

    plot = tmp_path / "v.png"
    assert main(["validate", "frame", "--samples", "4", "--plot", str(plot), "--breakdown", "--no-progress"]) == 0
    for path in (plot, tmp_path / "v_breakdown.png"):
        assert path.read_bytes()[:4] == b"\x89PNG"
