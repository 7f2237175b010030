"""Rig extrinsics: the synthetic rig against its truth, the Bumblebee2 baseline."""

from pathlib import Path

import numpy as np
import pytest

from rgbde.calib.extrinsics import average_pose, calibrate_rig, transfer_errors
from rgbde.calib.intrinsics import fit_camera
from rgbde.calib.pipeline import calibrate_rig_files, stereo_dict, view_key
from rgbde.calib.synthetic import default_cameras, make_synthetic_rig
from rgbde.calib.targets import Chessboard
from rgbde.errors import InputError
from rgbde.geometry import make_pose, matrix_from_rotvec, rotation_error_deg, translation_error_m

BUMBLEBEE = Path(__file__).parent / "data" / "calib" / "boofcv_bumblebee2_chess"


@pytest.fixture(scope="module")
def synthetic():
    rig = make_synthetic_rig(n_views=40, noise_px=0.1, seed=0)
    cams = {c: fit_camera(list(rig.observations[c].values()), rig.cameras[c].distortion, rig.cameras[c].size)[0]
            for c in rig.cameras}
    result = calibrate_rig(rig.observations, cams, reference="depth", target=rig.target)
    return rig, result


def test_synthetic_rig_recovers_truth(synthetic):
    """0.1 px noise: intrinsics within 0.1%, extrinsics within 0.5 mm and 0.05 deg."""
    rig, result = synthetic
    for name, truth in rig.cameras.items():
        est = result.cameras[name]
        for p in ("fx", "fy", "cx", "cy"):
            assert abs(getattr(est, p) / getattr(truth, p) - 1) < 0.001, (name, p, getattr(est, p), getattr(truth, p))
    for a, b in (("rgb", "depth"), ("event", "depth"), ("event", "rgb")):
        assert translation_error_m(result.T(a, b), rig.T(a, b)) < 0.0005, (a, b)
        assert rotation_error_deg(result.T(a, b), rig.T(a, b)) < 0.05, (a, b)
    for name in rig.cameras:
        assert 0.12 < result.rms_px(name) < 0.16  # the noise (0.1 px per axis: 0.14 px), no more
    assert result.excluded == []


def test_event_rgb_is_composed_from_the_depth_frame(synthetic):
    _, result = synthetic
    T_event_rgb = result.T_cam_ref["event"] @ np.linalg.inv(result.T_cam_ref["rgb"])
    np.testing.assert_allclose(result.T("event", "rgb"), T_event_rgb, atol=1e-12)


def test_turned_corner_order_is_undone():
    """A view whose corners one camera ordered from the other end of the board."""
    cams = default_cameras()
    rig = make_synthetic_rig(n_views=8, noise_px=0.1, seed=3, cameras={k: cams[k] for k in ("depth", "rgb")})
    obs = {c: dict(v) for c, v in rig.observations.items()}
    target = rig.target
    o = obs["rgb"][2]
    ids = target.rotated_ids()[o.ids]
    obs["rgb"][2] = o.with_ids(ids, target.object_points()[ids])
    result = calibrate_rig(obs, dict(rig.cameras), reference="depth", target=target, refine_intrinsics=False)
    assert any("turned by 180 deg" in w for w in result.warnings)
    assert translation_error_m(result.T("rgb", "depth"), rig.T("rgb", "depth")) < 0.001


def test_average_pose():
    T1 = make_pose(matrix_from_rotvec(np.array([0.0, 0.0, 0.1])), np.array([1.0, 0.0, 0.0]))
    T2 = make_pose(matrix_from_rotvec(np.array([0.0, 0.0, 0.3])), np.array([3.0, 0.0, 0.0]))
    avg = average_pose([T1, T2])
    np.testing.assert_allclose(avg[:3, 3], [2.0, 0.0, 0.0])
    assert rotation_error_deg(avg, make_pose(matrix_from_rotvec(np.array([0.0, 0.0, 0.2])), np.zeros(3))) < 1e-9


def test_transfer_errors_are_zero_with_the_truth():
    rig = make_synthetic_rig(n_views=3, noise_px=0.0, seed=1)
    v = next(v for v in rig.observations["rgb"] if v in rig.observations["depth"])
    e = transfer_errors(rig.observations["depth"][v], rig.observations["rgb"][v], rig.cameras["depth"],
                        rig.cameras["rgb"], rig.T("rgb", "depth"))
    assert np.abs(e).max() < 1e-6


@pytest.fixture(scope="module")
def bumblebee():
    board = Chessboard(4, 6, 0.03)
    run = calibrate_rig_files({"left": str(BUMBLEBEE / "left*.jpg"), "right": str(BUMBLEBEE / "right*.jpg")}, board,
                              reference="left", models={"left": "auto", "right": "auto"}, pair_by="number")
    return run


def test_bumblebee2_baseline(bumblebee):
    d = stereo_dict(bumblebee, "left", "right")
    # BoofCV's stereo.yaml: right-to-left translation (120.04, 0.90, -0.91) mm, |t| = 120.05 mm
    assert 1000 * d["baseline_m"] == pytest.approx(120.05, abs=0.5)
    assert d["t"][0] < -0.119  # p_right = R p_left + t: the left camera's centre is at x = -120 mm in the right one
    assert 0.2 < d["rotation_deg"] < 0.6
    assert np.asarray(d["R"]).shape == (3, 3) and len(d["t"]) == 3
    for side in ("left", "right"):
        assert d["rms_px"][side] < 0.1
    assert len(bumblebee.rig.T_ref_board) == 11


def test_view_keys():
    assert view_key("a/left07.png", pair_by="number", index=0) == 7
    assert view_key("a/right_2024_07.png", pair_by="number", index=0) == 7
    assert view_key("a/x.png", pair_by="index", index=4) == 4
    with pytest.raises(InputError, match="no number"):
        view_key("a/left.png", pair_by="number", index=0)


def test_camera_without_shared_views_is_an_error():
    rig = make_synthetic_rig(n_views=6, noise_px=0.1, seed=2)
    obs = {c: dict(v) for c, v in rig.observations.items()}
    obs["event"] = {100 + k: o for k, o in obs["event"].items()}  # no view key in common
    with pytest.raises(InputError, match="shares fewer than"):
        calibrate_rig(obs, dict(rig.cameras), reference="depth", target=rig.target)


def test_inconsistent_view_is_reported_not_dropped_silently():
    rig = make_synthetic_rig(n_views=8, noise_px=0.1, seed=4)
    obs = {c: dict(v) for c, v in rig.observations.items()}
    shared = [v for v in obs["rgb"] if v in obs["depth"]]
    obs["rgb"][shared[0]] = obs["rgb"][shared[1]].__class__(
        "rgb/wrong", obs["rgb"][shared[1]].image_size, obs["rgb"][shared[1]].object_points,
        obs["rgb"][shared[1]].image_points, obs["rgb"][shared[1]].ids)  # another view's corners
    result = calibrate_rig(obs, dict(rig.cameras), reference="depth", target=rig.target, refine_intrinsics=False)
    assert f"rgb/{shared[0]}" in result.excluded
    assert any("inconsistent" in w for w in result.warnings)
    assert translation_error_m(result.T("rgb", "depth"), rig.T("rgb", "depth")) < 0.001
