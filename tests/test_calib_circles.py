"""Circle grids as a calibration target (issue 30): layout, detection on rendered views of known pose,
event-only intrinsics on a `simulate calibration --target acircles` recording, bad input."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from rgbde.calib.circle_bias import circle_image_centroids, corrected_observation, perspective_bias_px
from rgbde.calib.event_patterns import calibrate_intrinsics_events
from rgbde.calib.targets import CircleGrid, Observation, detect, parse_board, target_from_dict
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, transform_points
from rgbde.synth.calibration_recording import BoardRenderer, CalibrationRecordingConfig, simulate_calibration

GRID = CircleGrid(4, 7, 0.03, asymmetric=True)


def _camera(truth: dict) -> CameraModel:
    e = truth["event_camera"]
    return CameraModel(e["width"], e["height"], e["fx"], e["fy"], e["cx"], e["cy"], e["model"], tuple(e["dist"][:2]))


def _event_camera() -> CameraModel:
    from rgbde.calib.synthetic import default_cameras

    return default_cameras()["event"]


def _pose(tilt_deg, z_m: float, grid: CircleGrid) -> np.ndarray:
    """``T_cam_board`` of ``grid`` facing the camera at ``z_m``, its middle on the optical axis, tilted about x, y, z."""
    from rgbde.geometry import make_pose, matrix_from_rotvec, rad_from_deg

    R = matrix_from_rotvec(rad_from_deg(np.asarray(tilt_deg, np.float64)))
    pts = grid.object_points()
    middle = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    return make_pose(R, np.array([0.0, 0.0, z_m]) - R @ middle)


def _ellipse_centroids(cam: CameraModel, T_cam_board: np.ndarray, grid: CircleGrid) -> np.ndarray:
    """(N, 2) area centroids [px] of the circles' images (``test_circle_image_centroids_are_the_conics_centres``)."""
    return circle_image_centroids(cam, T_cam_board, grid.object_points(), grid.radius_m)


def _in_truth_order(found: np.ndarray, truth: np.ndarray, grid: CircleGrid) -> np.ndarray:
    """``found`` (N, 2) relabelled by a 180 deg turn where the grid is symmetric and that fits the truth better."""
    if grid.symmetric:
        turned = found[grid.rotated_ids()]
        if np.abs(turned - truth).mean() < np.abs(found - truth).mean():
            return turned
    return found


# ------------------------------------------------------------------ layout and parsing


def test_object_points_follow_opencv_samples():
    # samples/cpp/calibration.cpp, calcChessboardCorners, ASYMMETRIC_CIRCLES_GRID:
    #   for i in rows: for j in cols: Point3f((2*j + i % 2)*squareSize, i*squareSize, 0)
    square = 0.02
    expected = [[(2 * j + i % 2) * square, i * square, 0.0] for i in range(11) for j in range(4)]
    np.testing.assert_allclose(CircleGrid(4, 11, square, asymmetric=True).object_points(), expected)
    # CIRCLES_GRID (and CHESSBOARD): Point3f(j*squareSize, i*squareSize, 0)
    expected = [[j * square, i * square, 0.0] for i in range(5) for j in range(6)]
    np.testing.assert_allclose(CircleGrid(6, 5, square).object_points(), expected)
    assert not CircleGrid(4, 11, square, asymmetric=True).symmetric and CircleGrid(4, 6, square, True).symmetric


def test_parse_board_and_rig_config_round_trip():
    g = parse_board("4x11", 0.02, kind="acircles")
    assert isinstance(g, CircleGrid) and g.asymmetric and g.pattern_size == (4, 11)
    assert target_from_dict(g.to_dict()) == g
    assert parse_board("6x5", 0.02, kind="circles") == CircleGrid(6, 5, 0.02)
    with pytest.raises(InputError, match="^--target: must be one of chessboard, circles, acircles"):
        parse_board("4x11", 0.02, kind="dots")
    with pytest.raises(InputError, match="^--board"):
        parse_board("1x11", 0.02, kind="acircles")
    with pytest.raises(InputError, match="^--marker"):
        parse_board("4x11", 0.02, kind="circles", marker_m=0.01)


def test_circle_image_centroids_are_the_conics_centres():
    # pinhole: a circle's image is the conic H^-T C H^-1 (H = K [r1 r2 t]); its centre is its area centroid
    cam = CameraModel(346, 260, 262.4, 262.1, 171.3, 131.2)
    T = _pose((40.0, -25.0, 10.0), 0.3, GRID)
    H = cam.K @ T[:3][:, [0, 1, 3]]
    Hi = np.linalg.inv(H)
    expected = []
    for x, y, _ in GRID.object_points():
        C = np.array([[1.0, 0, -x], [0, 1.0, -y], [-x, -y, x * x + y * y - GRID.radius_m ** 2]])
        Ci = Hi.T @ C @ Hi
        expected.append(-np.linalg.solve(Ci[:2, :2], Ci[:2, 2]))
    got = circle_image_centroids(cam, T, GRID.object_points(), GRID.radius_m, rim_points=512)
    np.testing.assert_allclose(got, np.array(expected), atol=1e-4)
    bias = perspective_bias_px(cam, T, GRID)
    assert 0.05 < np.abs(bias).max() < 0.5  # px: what the correction takes out


# ------------------------------------------------------------------ detection on rendered views


@pytest.mark.parametrize("grid, tilt", [(GRID, (35.0, -20.0, 10.0)), (CircleGrid(5, 4, 0.03), (-30.0, 25.0, -8.0))])
def test_centres_on_a_rendered_view_agree_with_the_projected_truth(grid, tilt):
    cam = _event_camera()
    T = _pose(tilt, 0.36, grid)
    image = np.clip(np.rint(BoardRenderer(grid, supersample=3).image(cam, T)), 0, 255).astype(np.uint8)
    before = image.copy()
    d = detect(image, grid)
    assert d.ok, d.describe()
    np.testing.assert_array_equal(image, before)
    truth = cam.project(transform_points(T, grid.object_points()))
    found = _in_truth_order(d.corners, truth, grid)
    # the centres are the circles' images' area centroids (the refinement: 0.003 px on such views)
    ellipse = _ellipse_centroids(cam, T, grid)
    assert np.sqrt(np.mean((found - ellipse) ** 2)) < 0.02
    # ... which under perspective (and the lens) are not the images of the circles' centres: the bias is
    # 0.04-0.08 px RMS, up to 0.15 px, on these views (measured here), under the 0.2 px tolerance
    bias = ellipse - truth
    assert 0.01 < np.sqrt(np.mean(bias ** 2)) < 0.1 and np.abs(bias).max() < 0.2
    err = found - truth
    assert np.sqrt(np.mean(err ** 2)) < 0.1 and np.abs(err).max() < 0.2
    # taken out at the true pose (as calibrate_intrinsics_target does at the fitted one), the centres are the truth's
    obs = Observation("view", cam.size, grid.object_points(), found, np.arange(grid.n_corners))
    fixed = corrected_observation(obs, cam, T, grid).image_points
    assert np.sqrt(np.mean((fixed - truth) ** 2)) < 0.02


def test_wrong_board_size_is_a_size_mismatch():
    cam = _event_camera()
    T = _pose((20.0, 10.0, 5.0), 0.38, GRID)
    image = np.clip(np.rint(BoardRenderer(GRID, supersample=2).image(cam, T)), 0, 255).astype(np.uint8)
    d = detect(image, CircleGrid(4, 6, 0.03, asymmetric=True))
    assert not d.ok and d.reason == "board size mismatch" and d.found_size == (4, 7), d.describe()
    d = detect(np.full((120, 160), 128, np.uint8), GRID)
    assert not d.ok and d.reason in ("not found", "blurred")


# ------------------------------------------------------------------ a blinking recording with known truth


@pytest.fixture(scope="module")
def blinking(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "C"
    config = CalibrationRecordingConfig(pattern="blinking", target="acircles", cols=4, rows=7, views=6, blinks=1,
                                        supersample=2, imu_seconds=0.0, rgb_scale=0.25, seed=5)
    truth = simulate_calibration(out, config, say=lambda *_: None)
    return out, truth


def test_truth_says_which_target(blinking):
    _, truth = blinking
    assert truth["target"] == "acircles" and truth["board"]["type"] == "acircles"
    assert target_from_dict(truth["board"]) == GRID


def test_blinking_acircles_intrinsics_close_to_the_truth(blinking):
    out, truth = blinking
    run, views = calibrate_intrinsics_events(out / "events.aedat4", "blinking", GRID, model="k1k2")
    assert len(views) == 6 and all(d.ok for d in run.detections), [d.describe() for d in run.detections]
    cam, e = run.result.camera, truth["event_camera"]
    # 6 views measure fx +0.14 %, fy +0.14 %, cx +0.03 px, cy -0.48 px; 20 views: docs/calibration.md
    assert abs(cam.fx / e["fx"] - 1) < 0.005 and abs(cam.fy / e["fy"] - 1) < 0.005
    assert abs(cam.cx - e["cx"]) < 1.5 and abs(cam.cy - e["cy"]) < 1.5
    # the event views' centres: about 0.1 px RMS from the projected truth
    true_cam = _camera(truth)
    err = np.concatenate([
        _in_truth_order(d.corners, true_cam.project(transform_points(np.array(t["T_event_board"]), GRID.object_points())),
                        GRID)
        - true_cam.project(transform_points(np.array(t["T_event_board"]), GRID.object_points()))
        for d, t in zip(run.detections, truth["views"])])
    assert np.sqrt(np.mean(err ** 2)) < 0.15


def test_cli_circles_on_events_and_frames_and_bad_input(blinking, tmp_path):
    out, truth = blinking
    base = [sys.executable, "-m", "rgbde.cli.main", "calibrate", "intrinsics", "--square", "0.03", "--model", "k1k2"]
    events = ["--events", str(out / "events.aedat4"), "--pattern", "blinking"]
    r = subprocess.run(base + events + ["--target", "acircles", "--board", "4x7", "--out", str(tmp_path / "c.json")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    c = json.loads((tmp_path / "c.json").read_text())
    assert c["board"]["type"] == "acircles" and abs(c["fx"] / truth["event_camera"]["fx"] - 1) < 0.005
    # the frame path: the APS frames of the same views
    r = subprocess.run(base + ["--images", str(out / "aps" / "view*.png"), "--target", "acircles", "--board", "4x7",
                               "--out", str(tmp_path / "aps.json")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    c = json.loads((tmp_path / "aps.json").read_text())
    assert abs(c["fx"] / truth["event_camera"]["fx"] - 1) < 0.002 and abs(c["cx"] - truth["event_camera"]["cx"]) < 0.5
    # bad input: one line, exit 2, naming the flag or the file
    bad = {
        "--target": (["--target", "dots", "--board", "4x7"], "--target"),
        "wrong --board": (["--target", "acircles", "--board", "4x6"], "events.aedat4"),
        "no grid": (["--target", "circles", "--board", "4x7"], "events.aedat4"),
    }
    for what, (args, named) in bad.items():
        r = subprocess.run(base + events + args + ["--out", str(tmp_path / "bad.json")], capture_output=True, text=True)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and named in lines[0], (what, r.stderr)
        assert not (tmp_path / "bad.json").exists()
    r = subprocess.run(base + events + ["--target", "acircles", "--board", "4x6", "--out", str(tmp_path / "bad.json")],
                       capture_output=True, text=True)
    assert "--board" in r.stderr and "4x7 asymmetric circle grid instead" in r.stderr


def test_simulate_cli_draws_the_chosen_target(tmp_path):
    out = tmp_path / "S"
    r = subprocess.run([sys.executable, "-m", "rgbde.cli.main", "simulate", "calibration", "--target", "circles",
                        "--board", "5x4", "--views", "1", "--imu-seconds", "0", "--rgb-scale", "0.25", "--no-noise",
                        "--out", str(out)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    truth = json.loads((out / "truth.json").read_text())
    assert truth["target"] == "circles" and target_from_dict(truth["board"]) == CircleGrid(5, 4, 0.03)
    aps = cv2.imread(str(out / "aps" / "view000.png"), cv2.IMREAD_GRAYSCALE)
    assert detect(aps, CircleGrid(5, 4, 0.03)).ok
    r = subprocess.run([sys.executable, "-m", "rgbde.cli.main", "simulate", "calibration", "--target", "hexagons",
                        "--out", str(tmp_path / "T")], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0 and "--target" in r.stderr


def test_the_rig_adjustment_tries_the_turned_order_exactly_where_the_layout_allows_it():
    """Reversed point order is the board turned 180 deg for chessboards, symmetric grids and even-row acircles."""
    from rgbde.calib.boards import Chessboard, CircleGrid
    from rgbde.calib.extrinsics import turn_is_a_symmetry

    assert turn_is_a_symmetry(Chessboard(6, 4, 0.03))
    assert turn_is_a_symmetry(CircleGrid(6, 4, 0.03))
    assert turn_is_a_symmetry(CircleGrid(4, 6, 0.03, asymmetric=True))
    assert not turn_is_a_symmetry(CircleGrid(4, 7, 0.03, asymmetric=True))
    assert not turn_is_a_symmetry(None)
