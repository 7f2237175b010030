"""Test-time flip averaging: exact flip equivariance, the weights' metadata, every path follows it."""

import json

import numpy as np
import pytest
import torch

from rgbde.errors import InputError
from rgbde.learn import registry
from rgbde.learn.augment import DIHEDRAL, MIRROR_LABEL_SIGNS, apply_dihedral, dihedral_label_map
from rgbde.learn.test_time import TEST_TIME_VIEWS, FlipAveraged, view_signs, with_test_time
from rgbde.learn.weights import export_onnx, load_weights, read_metadata, save_weights, training_metadata

SIZE = 48


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    torch.manual_seed(1)
    net = registry.make_network("event", SIZE)
    net.fit_normalisation({}, {"spikes": {"max_abs": 8.0}})
    net.eval()
    cfg = registry.data_config("event", "cpu", input_size=SIZE)
    path = tmp_path_factory.mktemp("w") / "event.safetensors"
    save_weights(path, net, training_metadata("event", cfg, net, epoch=1))
    return path


def _inputs(n=3, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, 9, SIZE, SIZE, generator=g) * 4


def test_flip_signs_are_the_label_transforms_of_the_flipped_scenes():
    """Signs from the geometry: translation A t, rotation vector det(A) A r for the scene's flip A."""
    for dims, A in (((3,), np.diag([-1.0, 1, 1])), ((2,), np.diag([1.0, -1, 1])), ((2, 3), np.diag([-1.0, -1, 1]))):
        want = np.concatenate([np.diag(A), np.linalg.det(A) * np.diag(A)])
        np.testing.assert_array_equal(view_signs(dims), want)
    np.testing.assert_array_equal(view_signs((3,)), MIRROR_LABEL_SIGNS)


@pytest.mark.parametrize("mode, n_views", [("mirror", 2), ("flip4", 4), ("d4", 8)])
def test_view_average_is_the_mean_of_the_views_and_exactly_equivariant(weights, mode, n_views):
    net, _ = load_weights(weights)
    wrapped = with_test_time(net, mode)
    assert isinstance(wrapped, FlipAveraged) and not wrapped.training
    assert with_test_time(net, "none") is net and with_test_time(net, None) is net
    views = TEST_TIME_VIEWS[mode]
    assert len(set(views)) == n_views and views[0] == (False, False, False)
    x = _inputs()
    with torch.no_grad():
        # Each view's delta mapped back by L^T (row vectors: y @ L).
        ref = sum(net(apply_dihedral(x, v)) @ torch.from_numpy(dihedral_label_map(v)) for v in views) / len(views)
        got = wrapped(x)
    torch.testing.assert_close(got, ref, atol=1e-6, rtol=0)
    # The averaged predictor maps each transformed input to the transformed label, whatever the net:
    # the property the bare net only approximates.
    for v in views[1:]:
        L = torch.from_numpy(dihedral_label_map(v))
        with torch.no_grad():
            moved = wrapped(apply_dihedral(x, v))
            bare_gap = net(apply_dihedral(x, v)) - net(x) @ L.T
        torch.testing.assert_close(moved, got @ L.T, atol=1e-6, rtol=0)
        assert float(bare_gap.abs().max()) > 1e-3  # a random net is not equivariant
    with pytest.raises(ValueError, match="unknown test-time mode"):
        with_test_time(net, "sideways")


def test_flip_views_are_the_diagonal_maps_of_view_signs():
    for dims, v in (((3,), (False, True, False)), ((2,), (False, False, True)), ((2, 3), (False, True, True))):
        np.testing.assert_array_equal(dihedral_label_map(v), np.diag(view_signs(dims)))
        x = _inputs(1)
        torch.testing.assert_close(apply_dihedral(x, v), torch.flip(x, dims=list(dims)))
    assert set(TEST_TIME_VIEWS["flip4"]) < set(TEST_TIME_VIEWS["d4"]) == set(DIHEDRAL)


def _check_backends_and_export(path, model, onnx_path):
    """Both tracker backends run ``model`` (the wrapped net of ``path``); so does its ONNX export, at batch 3 too."""
    import onnxruntime as ort

    from rgbde.track.backends import load_net

    x = _inputs(1, seed=3)
    with torch.no_grad():
        want = model(x).numpy()[0]
    for backend in ("torch", "onnx"):
        net, _ = load_net(path, "event", backend=backend, threads=1)
        np.testing.assert_allclose(net(x.numpy()), want, atol=1e-4)
    assert export_onnx(path, onnx_path)["max_abs_diff"] < 1e-4
    x3 = _inputs(3, seed=4)  # the exported views follow the batch size (traced with 2)
    got3 = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"]).run(
        None, {"spikes": x3.numpy()})[0]
    with torch.no_grad():
        np.testing.assert_allclose(got3, model(x3).numpy(), atol=1e-4)


def test_the_cli_sets_the_mode_and_validation_onnx_and_the_tracker_follow_it(weights, tmp_path, capsys):
    from rgbde.cli.main import main
    from rgbde.learn.validate import validate

    mirror = tmp_path / "mirror.safetensors"
    assert main(["test-time", "event", "--weights", str(weights), "--mode", "flip4", "--out", str(mirror)]) == 0
    assert read_metadata(mirror)["test_time"] == "flip4"
    model, _ = load_weights(mirror)
    bare, _ = load_weights(mirror, test_time=False)
    assert isinstance(model, FlipAveraged) and not isinstance(bare, FlipAveraged)
    original, _ = load_weights(weights)
    for k, v in original.state_dict().items():  # tensors unchanged
        torch.testing.assert_close(bare.state_dict()[k], v, atol=0, rtol=0)
    _check_backends_and_export(mirror, model, tmp_path / "mirror.onnx")
    r = validate("event", samples=2, seed=1, weights=mirror, progress=False)
    assert r["test_time"] == "flip4"
    assert validate("event", samples=2, seed=1, weights=weights, progress=False)["test_time"] == "none"
    # Back to none: the key is gone and the bare net loads.
    plain = tmp_path / "plain.safetensors"
    assert main(["test-time", "event", "--weights", str(mirror), "--mode", "none", "--out", str(plain)]) == 0
    assert "test_time" not in read_metadata(plain)
    assert not isinstance(load_weights(plain)[0], FlipAveraged)
    capsys.readouterr()


def test_the_d4_mode_runs_the_same_in_both_tracker_backends_and_the_onnx_export(weights, tmp_path):
    """Quarter turns export as transposes; ONNX agrees with PyTorch, also at another batch size."""
    from rgbde.cli.main import main

    d4 = tmp_path / "d4.safetensors"
    assert main(["test-time", "event", "--weights", str(weights), "--mode", "d4", "--out", str(d4)]) == 0
    model, _ = load_weights(d4)
    assert len(model.views) == 8
    _check_backends_and_export(d4, model, tmp_path / "d4.onnx")


def test_an_unknown_mode_in_the_metadata_names_the_file(weights, tmp_path):
    net, meta = load_weights(weights)
    bad = tmp_path / "odd.safetensors"
    save_weights(bad, net, dict(meta, test_time="sideways"))
    with pytest.raises(InputError, match="odd.safetensors.*unknown test_time 'sideways'"):
        load_weights(bad)


def test_the_cli_offers_exactly_the_modes_the_loader_knows():
    """The parser lists its choices literally (no torch import for --help); they must not drift from the loader's."""
    from rgbde.cli.main import build_parser
    from rgbde.learn.test_time import TEST_TIME_MODES

    sub = next(a for a in build_parser()._actions if a.dest == "command")
    mode = next(a for a in sub.choices["test-time"]._actions if a.dest == "mode")
    assert tuple(mode.choices) == TEST_TIME_MODES


def test_the_trackers_can_run_another_mode_than_the_files(weights, tmp_path):
    """``load_net(..., test_time=M)`` runs mode M on both backends (the live cascade's single view of a flip4 file)."""
    from rgbde.cli.main import main
    from rgbde.track.backends import load_net

    flip4 = tmp_path / "flip4.safetensors"
    assert main(["test-time", "event", "--weights", str(weights), "--mode", "flip4", "--out", str(flip4)]) == 0
    bare, _ = load_weights(flip4, test_time=False)
    averaged, _ = load_weights(flip4)
    mirror = with_test_time(bare, "mirror")
    x = _inputs(1, seed=5)
    with torch.no_grad():
        want = {"none": bare(x).numpy()[0], None: averaged(x).numpy()[0], "mirror": mirror(x).numpy()[0]}
    assert np.abs(want["none"] - want[None]).max() > 1e-3  # the modes differ on this input, so the check has teeth
    for backend in ("torch", "onnx"):
        for mode, expected in want.items():
            net, _ = load_net(flip4, "event", backend=backend, threads=1, test_time=mode)
            np.testing.assert_allclose(net(x.numpy()), expected, atol=1e-4, err_msg=f"{backend} {mode}")
    with pytest.raises(InputError, match="unknown test-time mode 'sideways'"):
        load_net(flip4, "event", backend="torch", test_time="sideways")


def test_the_live_cascade_is_the_single_view_event_net_and_two_or_three_rgbd_iterations():
    from types import SimpleNamespace

    from rgbde.geometry import CameraModel
    from rgbde.learn.test_time import FlipAveraged
    from rgbde.learn.weights import shipped_path
    from rgbde.track.factory import LIVE_RGBD_ITERATIONS, tracker_factory
    from rgbde.track.learned import EarlyExit

    cam = CameraModel(fx=300.0, fy=300.0, cx=160.0, cy=120.0, width=320, height=240)
    seq = SimpleNamespace(rgb_camera=cam, event_camera=cam, T_event_rgb=np.eye(4))
    live = tracker_factory("cascade-live", backend="torch", threads=1)(seq)
    ref = tracker_factory("cascade", backend="torch", threads=1)(seq)
    assert live.name == "cascade-live" and ref.name == "cascade"
    assert live.iterations == LIVE_RGBD_ITERATIONS == 3 and ref.iterations == 3
    assert ref.early_exit is None
    assert isinstance(live.early_exit, EarlyExit) and live.early_exit.min_iterations == 2
    assert (live.early_exit.translation_m, live.early_exit.rotation_rad) == pytest.approx((0.003, np.deg2rad(2.0)))
    assert read_metadata(shipped_path("event")).get("test_time") == "flip4"
    assert isinstance(ref.event_predictor.net.model, FlipAveraged)
    assert not isinstance(live.event_predictor.net.model, FlipAveraged)
