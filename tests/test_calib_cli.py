"""``rgbde calibrate ...`` end to end: real images, rendered synthetic rig files, bad input."""

import argparse
import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from rgbde.calib.synthetic import board_events, make_sync_sequence, make_synthetic_rig
from rgbde.calib.targets import Chessboard
from rgbde.cli import cmd_calibrate
from rgbde.errors import RgbdeError
from rgbde.geometry import CameraModel, compose, make_pose, matrix_from_rotvec, rotation_error_deg, translation_error_m

DATA = Path(__file__).parent / "data"
SONY = DATA / "calib" / "boofcv_sony_hx5v_chess"
BUMBLEBEE = DATA / "calib" / "boofcv_bumblebee2_chess"


def run_cli(argv):
    """Run like ``rgbde.cli.main.main``: through ``rgbde`` when it has the command,
    else through a parser with ``cmd_calibrate.register``; returns the exit code."""
    from rgbde.cli import main as cli_main

    if "calibrate" in getattr(cli_main, "COMMANDS", ()):
        return cli_main.main(argv)
    parser = argparse.ArgumentParser(prog="rgbde")
    sub = parser.add_subparsers(dest="command")
    cmd_calibrate.register(sub)
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except RgbdeError as exc:  # as main() does
        print(f"rgbde {args.command}: error: {exc}", file=__import__("sys").stderr)
        return 2


def test_intrinsics_command_on_the_sony_set(tmp_path, capsys):
    out = tmp_path / "c.json"
    rc = run_cli(["calibrate", "intrinsics", "--images", str(SONY / "*.jpg"), "--board", "6x4", "--square", "0.03",
                  "--model", "k1k2", "--out", str(out)])
    assert rc == 0
    text = capsys.readouterr().out
    assert "13 of 13 images usable" in text and "held-out RMS" in text
    d = json.loads(out.read_text())
    for key in ("model", "width", "height", "fx", "fy", "cx", "cy", "dist", "rms_px", "heldout_rms_px",
                "per_view_rms_px", "warnings", "std_devs"):
        assert key in d
    assert d["model"] == "k1k2" and (d["width"], d["height"]) == (640, 480)
    assert abs(d["fx"] / 701.01 - 1) < 0.005 and abs(d["cx"] - 308.46) < 3
    assert len(d["per_view_rms_px"]) == 13 and len(d["images"]) == 13
    fs = cv2.FileStorage(str(out.with_suffix(".yaml")), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("camera_matrix").mat()[0, 0], d["fx"])
    fs.release()
    assert cv2.imread(str(out.with_suffix(".png"))) is not None


def test_auto_model_explains_its_choice(tmp_path, capsys):
    rc = run_cli(["calibrate", "intrinsics", "--images", str(SONY / "*.jpg"), "--board", "6x4", "--square", "0.03",
                  "--model", "auto", "--out", str(tmp_path / "a.json")])
    assert rc == 0
    text = capsys.readouterr().out
    assert "auto: chose" in text and "rational" in text and "absurd" in text
    assert json.loads((tmp_path / "a.json").read_text())["model"] in ("k1k2", "5")


def test_stereo_command_on_bumblebee(tmp_path, capsys):
    out = tmp_path / "s.json"
    rc = run_cli(["calibrate", "stereo", "--left", str(BUMBLEBEE / "left*.jpg"), "--right", str(BUMBLEBEE / "right*.jpg"),
                  "--board", "4x6", "--square", "0.03", "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert 1000 * d["baseline_m"] == pytest.approx(120.05, abs=0.5)
    assert np.asarray(d["R"]).shape == (3, 3) and len(d["t"]) == 3
    assert set(d["cameras"]) == {"left", "right"}
    fs = cv2.FileStorage(str(out.with_suffix(".yaml")), cv2.FILE_STORAGE_READ)
    np.testing.assert_allclose(fs.getNode("T").mat().ravel(), d["t"])
    fs.release()


def test_bad_input_exits_2_naming_the_problem(tmp_path, capsys):
    rc = run_cli(["calibrate", "intrinsics", "--images", str(SONY / "*.jpg"), "--board", "7x5", "--square", "0.03",
                  "--out", str(tmp_path / "x.json")])
    assert rc == 2
    err = capsys.readouterr().err
    assert "--board" in err and "6x4" in err
    for f in sorted(SONY.glob("*.jpg"))[:5]:
        shutil.copy(f, tmp_path / f.name)
    (tmp_path / "frame02.jpg").write_bytes(b"")
    rc = run_cli(["calibrate", "intrinsics", "--images", str(tmp_path / "*.jpg"), "--board", "6x4", "--square", "0.03",
                  "--out", str(tmp_path / "x.json")])
    assert rc == 2
    assert "frame02.jpg" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()


# ------------------------------------------------------------ rendered rig


def _small_rig():
    """A small rendered RGB-D-E rig: 320x288 depth, 640x360 colour, 346x260 DAVIS."""
    cams = {
        "depth": CameraModel(320, 288, 252.1, 252.2, 160.6, 164.4, "k1k2", (0.1, -0.15)),
        "rgb": CameraModel(640, 360, 305.9, 306.0, 319.4, 182.7, "k1k2", (0.09, -0.1)),
        "event": CameraModel(346, 260, 262.4, 262.1, 171.3, 131.2, "k1k2", (-0.31, 0.11)),
    }
    return make_synthetic_rig(n_views=10, noise_px=0.0, seed=21, cameras=cams, target=Chessboard(8, 5, 0.04),
                              distance_m=(0.45, 0.8), max_tilt_deg=45, margin_px=12, require_all=True)


def test_rig_command_on_rendered_images(tmp_path, capsys):
    rig = _small_rig()
    for cam in rig.cameras:
        (tmp_path / cam).mkdir()
        for v in rig.T_depth_board:
            cv2.imwrite(str(tmp_path / cam / f"{cam}_{v:03d}.png"), rig.render(cam, v, noise=1.0, seed=v))
    # the Fig. 3 check: the board moving in front of the DAVIS, the RGB frame at the end
    T0 = rig.T_cam_board("event", 0)
    T1 = compose(make_pose(matrix_from_rotvec(np.array([0.0, 0.02, 0.0])), np.array([0.01, 0.0, 0.0])), T0)
    ev = board_events(rig.cameras["event"], T0, T1, rig.target)
    np.savez(tmp_path / "events.npz", x=ev["x"], y=ev["y"], t=ev["t"], p=ev["p"])
    T_rgb_board = compose(rig.T("rgb", "event"), T1)
    from rgbde.calib.synthetic import render_board_image

    cv2.imwrite(str(tmp_path / "rgb_check.png"), render_board_image(rig.cameras["rgb"], T_rgb_board, rig.target))
    config = {"board": {"cols": 8, "rows": 5, "square_m": 0.04}, "reference": "depth", "model": "k1k2",
              "cameras": {c: {"images": f"{c}/*.png"} for c in rig.cameras},
              "check": {"events": "events.npz", "rgb_image": "rgb_check.png"}}
    cfg = tmp_path / "rig.json"
    cfg.write_text(json.dumps(config))
    out = tmp_path / "rig_out.json"
    assert run_cli(["calibrate", "rig", str(cfg), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "baseline" in text and "check image" in text
    d = json.loads(out.read_text())
    for a, b in (("rgb", "depth"), ("event", "depth"), ("event", "rgb")):
        T = np.asarray(d[f"T_{a}_{b}"])
        assert translation_error_m(T, rig.T(a, b)) < 0.002, (a, b)
        assert rotation_error_deg(T, rig.T(a, b)) < 0.2, (a, b)
    for c in rig.cameras:
        assert d["cameras"][c]["rms_px"] < 0.2
    assert d["check_image"]["events"] == len(ev)
    check = cv2.imread(str(tmp_path / "rig_out_check.png"))
    assert check is not None and check.shape[:2] == (360, 640)
    assert cv2.imread(str(out.with_suffix(".png"))) is not None

    # the factory comparison against this rig's file, on the same images as a held-out set
    fac = tmp_path / "factory.json"
    rc = run_cli(["calibrate", "factory", "--factory", str(DATA / "kinect" / "pyk4a_calibration.json"),
                  "--out", str(fac)])
    assert rc == 0
    f = json.loads(fac.read_text())
    assert f["rgb"]["width"] == 1280 and 1000 * f["baseline_m"] == pytest.approx(32.4, abs=0.1)


def test_depth_command(tmp_path, capsys):
    rig = make_synthetic_rig(n_views=8, noise_px=0.0, seed=2,
                             cameras={"depth": CameraModel(320, 288, 252.1, 252.2, 160.6, 164.4, "k1k2", (0.1, -0.15))},
                             target=Chessboard(8, 5, 0.04), distance_m=(0.6, 1.0), max_tilt_deg=35)
    (tmp_path / "ir").mkdir()
    (tmp_path / "depth").mkdir()
    for v in rig.T_depth_board:
        cv2.imwrite(str(tmp_path / "ir" / f"ir_{v:02d}.png"), rig.render("depth", v, noise=1.0, seed=v))
        mm = np.rint(rig.depth_map(v) * 1000).astype(np.uint16)  # the Kinect's 16-bit millimetres
        cv2.imwrite(str(tmp_path / "depth" / f"depth_{v:02d}.png"), mm)
    from rgbde.calib.io import save_json

    save_json(tmp_path / "depth_cam.json", {"camera": rig.cameras["depth"].to_dict()})
    out = tmp_path / "dc.json"
    rc = run_cli(["calibrate", "depth", "--ir", str(tmp_path / "ir" / "*.png"), "--depth", str(tmp_path / "depth" / "*.png"),
                  "--camera", str(tmp_path / "depth_cam.json"), "--board", "8x5", "--square", "0.04",
                  "--heldout-every", "3", "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["heldout_mae_before_mm"] > 4 and d["heldout_mae_after_mm"] < 1.0
    assert cv2.imread(str(out.with_suffix(".png"))) is not None
    # A depth map of another size is named (not the IR image it pairs with).
    small = tmp_path / "depth" / "depth_03.png"
    cv2.imwrite(str(small), np.zeros((10, 12), np.uint16))
    capsys.readouterr()
    rc = run_cli(["calibrate", "depth", "--ir", str(tmp_path / "ir" / "*.png"), "--depth", str(tmp_path / "depth" / "*.png"),
                  "--camera", str(tmp_path / "depth_cam.json"), "--board", "8x5", "--square", "0.04",
                  "--out", str(tmp_path / "dc2.json")])
    assert rc == 2
    assert f"{small}: depth map is 12x10, the camera in" in capsys.readouterr().err


def test_sync_command(tmp_path, capsys):
    seq = make_sync_sequence(n_frames=60, delta=5, seed=4)
    np.save(tmp_path / "ts.npy", seq.frame_t_us)
    np.save(tmp_path / "frames.npy", seq.frames)
    np.savez(tmp_path / "events.npz", x=seq.events["x"], y=seq.events["y"], t=seq.events["t"], p=seq.events["p"])
    out = tmp_path / "sync.json"
    rc = run_cli(["calibrate", "sync", "--timestamps", str(tmp_path / "ts.npy"), "--fps", "30",
                  "--frames", str(tmp_path / "frames.npy"), "--events", str(tmp_path / "events.npz"), "--out", str(out)])
    assert rc == 0
    d = json.loads(out.read_text())
    assert d["paper_delta"] == 5 and d["estimated"]["delta"] == 5 and d["agree"] is True
    assert "agrees" in capsys.readouterr().out


def test_main_entry_point_runs_calibrate(tmp_path, monkeypatch, capsys):
    """Through ``rgbde.cli.main.main`` with "calibrate" among its COMMANDS."""
    from rgbde.cli import main as cli_main

    monkeypatch.setattr(cli_main, "COMMANDS", ("calibrate",))
    out = tmp_path / "f.json"
    assert cli_main.main(["calibrate", "factory", "--factory", str(DATA / "kinect" / "pyk4a_calibration.json"),
                          "--color-mode", "1080p", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["rgb"]["width"] == 1920
    assert cli_main.main(["calibrate", "factory", "--factory", str(tmp_path / "missing.json"),
                          "--out", str(out), "--overwrite"]) == 2
    assert "missing.json: no such file" in capsys.readouterr().err


def test_factory_comparison_command(tmp_path, capsys):
    """Fig. 2a through the command line: held-out views rendered from a rig that is
    2 mm off the factory calibration; our (true) calibration reprojects better."""
    from rgbde.calib.io import save_json
    from rgbde.calib.kinect_factory import load_kinect_calibration

    factory_json = DATA / "kinect" / "pyk4a_calibration.json"
    cal = load_kinect_calibration(factory_json)
    cams = {"depth": cal.depth_camera("nfov_2x2binned"), "rgb": cal.color_camera("720p")}
    T_true = cal.T_rgb_depth.copy()
    T_true[:3, 3] += [0.002, -0.001, 0.0]
    rig = make_synthetic_rig(n_views=4, noise_px=0.0, seed=5, cameras=cams, T_cam_depth={"depth": np.eye(4), "rgb": T_true},
                             target=Chessboard(8, 5, 0.04), distance_m=(0.5, 0.8), max_tilt_deg=35, require_all=True)
    for cam in cams:
        for v in rig.T_depth_board:
            cv2.imwrite(str(tmp_path / f"{cam}_{v}.png"), rig.render(cam, v, noise=1.0, seed=v))
    ours = {"reference": "depth", "cameras": {"depth": {"camera": cams["depth"].to_dict(), "T_cam_ref": np.eye(4)},
                                              "rgb": {"camera": cams["rgb"].to_dict(), "T_cam_ref": T_true}}}
    save_json(tmp_path / "ours.json", ours)
    out = tmp_path / "cmp.json"
    rc = run_cli(["calibrate", "factory", "--factory", str(factory_json), "--depth-mode", "nfov_2x2binned",
                  "--compare", str(tmp_path / "ours.json"), "--ir", str(tmp_path / "depth_*.png"),
                  "--rgb", str(tmp_path / "rgb_*.png"), "--board", "8x5", "--square", "0.04", "--out", str(out)])
    assert rc == 0
    c = json.loads(out.read_text())["comparison"]
    assert c["ours"]["mean_rms_px"] < 0.3 < c["factory"]["mean_rms_px"]
    assert len(c["ours"]["per_view_rms_px"]) == 4
    assert cv2.imread(str(out.with_suffix(".png"))) is not None
