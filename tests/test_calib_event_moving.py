"""Event-only calibration with a board moved by hand (``--pattern moving``), against the known truth.

The recording comes from ``simulate calibration --pattern moving`` with short sweeps
(the default's speeds: 1 cm and 2 deg over 40 ms); the truth of each window is the
board's pose at the window's reference time (``moving_board_pose``) projected by the
true intrinsics.
"""

from __future__ import annotations

import numpy as np
import pytest

from rgbde.calib.event_patterns import detect_event_views, event_views, grid_outlier_px
from rgbde.calib.targets import Chessboard
from rgbde.geometry import CameraModel, transform_points
from rgbde.synth.calibration_recording import CalibrationRecordingConfig, moving_board_pose, simulate_calibration

BOARD = Chessboard(6, 4, 0.03)
CONFIG = CalibrationRecordingConfig(pattern="moving", views=4, seed=3, supersample=2, imu_seconds=0.0, rgb_scale=0.25,
                                    sweep_ms=40.0, sweep_m=0.01, sweep_deg=2.0, gap_us=100_000)


@pytest.fixture(scope="module")
def moving(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "M"
    truth = simulate_calibration(out, CONFIG, say=lambda *_: None)
    views, size = event_views(out / "events.aedat4", "moving")
    return truth, views, size


def _truth_corners(truth: dict, t_us: int) -> np.ndarray:
    e = truth["event_camera"]
    cam = CameraModel(e["width"], e["height"], e["fx"], e["fy"], e["cx"], e["cy"], e["model"], tuple(e["dist"][:2]))
    view = next(v for v in truth["views"] if v["t_start_davis_us"] <= t_us <= v["t_end_davis_us"])
    return cam.project(transform_points(moving_board_pose(view, t_us, CONFIG), BOARD.object_points()))


def _matched(corners: np.ndarray, want: np.ndarray) -> np.ndarray:
    """``corners`` in the ordering (of the four a chessboard detector may return) closest to ``want``."""
    c = corners.reshape(BOARD.rows, BOARD.cols, 2)
    cands = [x.reshape(-1, 2) for x in (c, c[::-1], c[:, ::-1], c[::-1, ::-1])]
    return min(cands, key=lambda x: float(np.linalg.norm(x - want, axis=1).mean()))


def test_flow_is_the_boards(moving):
    truth, views, _ = moving
    assert len(views) == CONFIG.views
    for v in views:
        t = v.how["t_ref_us"]
        dt = 1000
        true_flow = (_truth_corners(truth, t + dt) - _truth_corners(truth, t - dt)).mean(axis=0) / 2e-3  # px/s
        assert np.linalg.norm(np.array(v.how["flow_px_s"]) - true_flow) < 0.1 * np.linalg.norm(true_flow) + 10.0, \
            (v.name, v.how["flow_px_s"], true_flow)


def test_moving_views_give_corners_at_the_truth(moving):
    """The corners of the reconstructed board images sit where the true camera sees the board at t_ref.

    Before the least-squares reconstruction (integration along one flow direction, flow from an unsmoothed
    contrast), views came out streaked, 12 of 20 were not detected, and the corners of the others were
    0.7-1.5 px off on average with a 0.5 px bias against the flow.
    """
    truth, views, size = moving
    dets = detect_event_views(views, size, BOARD)
    ok = [(v, d) for v, d in zip(views, dets) if d.ok]
    assert len(ok) >= CONFIG.views - 1, [d.describe() for d in dets]
    err, per_view_bias = [], []
    for v, d in ok:
        want = _truth_corners(truth, v.how["t_ref_us"])
        e = _matched(d.corners, want) - want
        err.append(e)
        per_view_bias.append(np.linalg.norm(e.mean(axis=0)))
    err = np.concatenate(err)
    # this recording: 3 of 4 views (one corner outlier rejected), 0.17 px RMS, views shifted by 0.13 px at most,
    # mean (-0.02, 0.08) px; the method before gave 2 of 4 views, 1.53 px RMS, 0.66 px
    assert np.sqrt(np.mean(np.sum(err ** 2, axis=1))) < 0.3, np.sqrt(np.mean(np.sum(err ** 2, axis=1)))  # px
    assert max(per_view_bias) < 0.25, per_view_bias  # px: no shift along the flow
    assert np.all(np.abs(err.mean(axis=0)) < 0.15)


def test_a_misplaced_corner_is_found():
    i, j = np.meshgrid(np.arange(6), np.arange(4))
    grid = np.stack([40 + 20 * i + 0.8 * i * j, 30 + 18 * j + 0.5 * i * i], axis=-1).reshape(-1, 2).astype(float)
    assert grid_outlier_px(grid, 6, 4)[1] < 1e-6  # a quadratic grid is smooth
    bad = grid.copy()
    bad[9] += (6.0, -3.0)
    k, d = grid_outlier_px(bad, 6, 4)
    assert k == 9 and d > 5.0
