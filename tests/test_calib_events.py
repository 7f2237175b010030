"""Event-only calibration (rgbde.calib.event_patterns) on `simulate calibration` recordings with known truth."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from rgbde.calib.event_patterns import calibrate_intrinsics_events, event_views, detect_event_views
from rgbde.calib.targets import Chessboard
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, transform_points
from rgbde.synth.calibration_recording import CalibrationRecordingConfig, simulate_calibration

BOARD = Chessboard(6, 4, 0.03)


def _camera(truth: dict) -> CameraModel:
    e = truth["event_camera"]
    return CameraModel(e["width"], e["height"], e["fx"], e["fy"], e["cx"], e["cy"], e["model"], tuple(e["dist"][:2]))


@pytest.fixture(scope="module")
def blinking(tmp_path_factory):
    out = tmp_path_factory.mktemp("cal") / "B"
    config = CalibrationRecordingConfig(pattern="blinking", views=6, blinks=1, supersample=2, imu_seconds=0.0,
                                        rgb_scale=0.25, seed=5)
    truth = simulate_calibration(out, config, say=lambda *_: None)
    return out, truth


def test_blinking_views_give_corners_at_the_truth(blinking):
    out, truth = blinking
    views, size = event_views(out / "events.aedat4", "blinking")
    assert size == (346, 260) and len(views) == len(truth["views"])
    # each view spans its blink switches on the DAVIS clock
    for v, t in zip(views, truth["views"]):
        assert t["t_start_davis_us"] <= v.t0_us < v.t1_us <= t["t_end_davis_us"] + 3000
    dets = detect_event_views(views, size, BOARD)
    assert all(d.ok for d in dets), [d.describe() for d in dets]
    cam = _camera(truth)
    err = np.concatenate([d.corners - cam.project(transform_points(np.array(t["T_event_board"]),
                                                                   BOARD.object_points()))[d.ids]
                          for d, t in zip(dets, truth["views"])])
    assert np.sqrt(np.mean(err ** 2)) < 0.12  # px; the APS frames of the same views give about 0.02 px
    assert np.all(np.abs(err.mean(axis=0)) < 0.03)  # no bias


def test_blinking_intrinsics_close_to_the_truth(blinking):
    out, truth = blinking
    run, _ = calibrate_intrinsics_events(out / "events.aedat4", "blinking", BOARD, model="k1k2")
    c, e = run.result.camera, truth["event_camera"]
    assert abs(c.fx / e["fx"] - 1) < 0.015 and abs(c.fy / e["fy"] - 1) < 0.015  # 6 views; 20 reach 0.08 %
    assert abs(c.cx - e["cx"]) < 3.0 and abs(c.cy - e["cy"]) < 3.0
    d = run.to_dict()
    assert len(d["images"]) == 6 and d["rejected"] == []


def test_too_few_views_names_the_file(blinking):
    out, _ = blinking
    with pytest.raises(InputError, match="only 6 of 6") as e:
        calibrate_intrinsics_events(out / "events.aedat4", "blinking", BOARD, min_views=8)
    assert "events.aedat4" in str(e.value)


def test_no_pattern_found_in_noise(tmp_path):
    from rgbde.events.noise import noise_events
    from rgbde.recordings.event_files import write_events

    ev = noise_events(0, 500_000, 64, 48, np.random.default_rng(0))
    path = tmp_path / "noise.h5"
    write_events(ev, path, sensor_size=(64, 48))
    with pytest.raises(InputError, match="no blinking board") as e:
        event_views(path, "blinking")
    assert str(path) in str(e.value)


def test_cli_events_intrinsics_and_errors(blinking, tmp_path):
    out, truth = blinking
    base = [sys.executable, "-m", "rgbde.cli.main", "calibrate", "intrinsics", "--board", "6x4", "--square", "0.03"]
    r = subprocess.run(base + ["--events", str(out / "events.aedat4"), "--pattern", "blinking", "--model", "k1k2",
                               "--out", str(tmp_path / "c.json"), "--save-views", str(tmp_path / "views")],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    c = json.loads((tmp_path / "c.json").read_text())
    assert abs(c["fx"] / truth["event_camera"]["fx"] - 1) < 0.015
    assert c["pattern"] == "blinking" and len(c["event_views"]) == 6
    assert len(list((tmp_path / "views").glob("view*.png"))) == 6
    r = subprocess.run(base + ["--events", str(out / "events.aedat4"), "--out", str(tmp_path / "d.json")],
                       capture_output=True, text=True)
    assert r.returncode == 2 and "--pattern" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_event_only_extrinsics_through_the_rig_adjustment(blinking, tmp_path):
    from rgbde.calib.pipeline import calibrate_rig_files
    from rgbde.geometry import rotation_error_deg, translation_error_m

    out, truth = blinking
    calibrate_intrinsics_events(out / "events.aedat4", "blinking", BOARD, model="k1k2", save_views=tmp_path)
    run = calibrate_rig_files({"depth": str(out / "ir" / "view*.png"), "rgb": str(out / "rgb" / "view*.png"),
                               "event": str(tmp_path / "view*.png")}, BOARD, reference="depth",
                              models={"depth": "5", "rgb": "5", "event": "k1k2"})
    T = run.rig.T("event", "rgb")
    assert translation_error_m(T, np.array(truth["T_event_rgb"])) < 0.002  # 6 views; 20 views: 0.06 mm
    assert rotation_error_deg(T, np.array(truth["T_event_rgb"])) < 0.5
