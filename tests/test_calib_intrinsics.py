"""Intrinsics on BoofCV's real sets against BoofCV's results and plain OpenCV's,
and on the synthetic rig against the truth."""

import re
from pathlib import Path

import cv2
import numpy as np
import pytest

from rgbde.calib.intrinsics import (
    calibrate_intrinsics,
    coefficient_problems,
    fit_camera,
    fold_indices,
    split_heldout_rms,
)
from rgbde.calib.synthetic import make_synthetic_rig
from rgbde.calib.targets import Chessboard, detect_files, expand_images, usable
from rgbde.errors import InputError
from rgbde.geometry import CameraModel

DATA = Path(__file__).parent / "data" / "calib"
SONY = DATA / "boofcv_sony_hx5v_chess"
BUMBLEBEE = DATA / "boofcv_bumblebee2_chess"
# BoofCV's own calibration, SONY/intrinsic.yaml
BOOFCV_SONY = {"fx": 701.0116882676376, "fy": 698.6537946928421, "cx": 308.4551818095542, "cy": 246.84300560315452}


def _observations(pattern, board):
    return usable(detect_files(expand_images(str(pattern)), board), board, min_views=4)


@pytest.fixture(scope="module")
def sony():
    return _observations(SONY / "*.jpg", Chessboard(6, 4, 0.03))


@pytest.fixture(scope="module")
def bumblebee():
    board = Chessboard(4, 6, 0.03)
    return {side: _observations(BUMBLEBEE / f"{side}*.jpg", board) for side in ("left", "right")}


def _opencv_reference():
    """Held-out test RMS of the plain OpenCV run, {(set, model): rms}, read from its log."""
    text = (DATA / "opencv_reference_run.txt").read_text()
    out, current = {}, None
    names = {"5coef": "5", "rational8": "rational", "k1k2_only": "k1k2"}
    for line in text.splitlines():
        m = re.match(r"=== (\S+)(?: (LEFT|RIGHT))?:", line)
        if m:
            current = m.group(1) + ("_" + m.group(2).lower() if m.group(2) else "")
            model = None
            continue
        m = re.match(r"\s+\[(\w+)\]", line)
        if m:
            model = names.get(m.group(1))
        m = re.search(r"held-out \(train RMS [\d.]+\) test RMS = ([\d.]+)px", line)
        if m and current and model:
            out[(current, model)] = float(m.group(1))
    return out


def test_sony_k1k2_matches_boofcv(sony):
    result = calibrate_intrinsics(sony, model="k1k2")
    cam = result.camera
    assert result.model == "k1k2" and cam.distortion == "k1k2"
    assert abs(cam.fx / BOOFCV_SONY["fx"] - 1) < 0.005
    assert abs(cam.fy / BOOFCV_SONY["fy"] - 1) < 0.005
    assert abs(cam.cx - BOOFCV_SONY["cx"]) < 3.0
    assert abs(cam.cy - BOOFCV_SONY["cy"]) < 3.0
    assert cam.coeffs[0] == pytest.approx(-0.2556, abs=0.01)
    assert result.rms_px < result.heldout_rms_px < 0.25
    assert len(result.per_view_rms_px) == 13 and set(result.fit.std_devs) == {"fx", "fy", "cx", "cy", "k1", "k2"}
    assert 0 < result.fit.std_devs["fx"] < 5


def test_heldout_no_worse_than_plain_opencv(sony, bumblebee):
    """On the reference run's split (first n - n//4 views fit, the rest held out)."""
    ref = _opencv_reference()
    sets = {"boofcv_sony_hx5v_chess": sony, "boofcv_bumblebee2_chess_left": bumblebee["left"],
            "boofcv_bumblebee2_chess_right": bumblebee["right"]}
    checked = 0
    for name, obs in sets.items():
        n = len(obs)
        train, test = list(range(n - n // 4)), list(range(n - n // 4, n))
        for model in ("k1k2", "5", "rational"):
            ours = split_heldout_rms(obs, model, obs[0].image_size, train, test)
            assert ours <= ref[(name, model)], (name, model, ours, ref[(name, model)])
            checked += 1
    assert checked == 9


def test_plain_opencv_reproduces_the_reference_run():
    """The comparison is fair: cornerSubPix corners give the reference run's number."""
    from rgbde.calib.targets import DetectOptions

    board = Chessboard(6, 4, 0.03)
    dets = detect_files(expand_images(str(SONY / "*.jpg")), board, options=DetectOptions(refine="cornersubpix"))
    obs = usable(dets, board, min_views=4)
    rms = split_heldout_rms(obs, "k1k2", obs[0].image_size, list(range(10)), [10, 11, 12])
    assert rms == pytest.approx(_opencv_reference()[("boofcv_sony_hx5v_chess", "k1k2")], abs=0.002)


def test_auto_explains_and_rejects_overfit_rational(sony):
    result = calibrate_intrinsics(sony, model="auto")
    assert set(result.candidates) == {"k1k2", "5", "rational"}
    assert result.model in ("k1k2", "5")
    rational = result.candidates["rational"]
    assert any("absurd" in p for p in rational.overfit)
    assert "auto: chose" in result.selection and "rational" in result.selection and "overfits" in result.selection
    chosen = result.candidates[result.model]
    assert chosen.heldout_rms_px == result.heldout_rms_px
    d = result.to_dict()
    for key in ("model", "width", "height", "fx", "fy", "cx", "cy", "dist", "rms_px", "heldout_rms_px",
                "per_view_rms_px", "warnings"):
        assert key in d


def test_explicit_rational_warns(sony):
    result = calibrate_intrinsics(sony, model="rational")
    assert result.model == "rational"
    assert any("overfits" in w for w in result.warnings)


def test_synthetic_intrinsics_recover_truth():
    rig = make_synthetic_rig(n_views=40, noise_px=0.1, seed=0, cameras=None)
    for name in ("depth", "rgb"):
        truth = rig.cameras[name]
        obs = list(rig.observations[name].values())
        cam = fit_camera(obs, truth.distortion, truth.size)[0]
        for p in ("fx", "fy", "cx", "cy"):
            assert abs(getattr(cam, p) / getattr(truth, p) - 1) < 0.001, (name, p)


def test_coefficient_checks():
    ok = CameraModel(640, 480, 500, 500, 320, 240, "5", (-0.25, 0.08, 0.0, 0.0, -0.01))
    assert coefficient_problems(ok) == []
    absurd = CameraModel(640, 480, 500, 500, 320, 240, "rational", (0.4, -29.0, 0, 0, -214.0, 0.6, -27.0, -237.0))
    problems = coefficient_problems(absurd)
    assert any("absurd" in p for p in problems)
    folding = CameraModel(640, 480, 500, 500, 320, 240, "k1k2", (-1.2, 0.0))
    assert any("folds back" in p for p in coefficient_problems(folding))


def test_folds_and_errors(sony):
    assert [len(f) for f in fold_indices(13)] == [1] * 13
    assert sum(len(f) for f in fold_indices(40)) == 40 and len(fold_indices(40)) == 10
    with pytest.raises(InputError, match="needs at least 4"):
        calibrate_intrinsics(sony[:3], model="k1k2")
    with pytest.raises(InputError, match="unknown distortion model"):
        calibrate_intrinsics(sony, model="fisheye")


def test_fit_matches_opencv_directly(sony):
    """Our wrapper returns what cv2.calibrateCamera returns for the same corners."""
    obj = [o.object_points.astype(np.float32) for o in sony]
    img = [o.image_points.astype(np.float32) for o in sony]
    rms, K, dist, _, _ = cv2.calibrateCamera(obj, img, (640, 480), None, None,
                                             flags=cv2.CALIB_ZERO_TANGENT_DIST | cv2.CALIB_FIX_K3)
    cam, our_rms, *_ = fit_camera(sony, "k1k2", (640, 480))
    assert our_rms == pytest.approx(rms, rel=1e-4)
    np.testing.assert_allclose(cam.K, K, rtol=1e-4)
