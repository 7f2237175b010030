"""The Azure Kinect factory calibration (pyk4a's test recording)."""

import json
from pathlib import Path

import numpy as np
import pytest

from rgbde.calib.extrinsics import transfer_rms_per_view
from rgbde.calib.kinect_factory import load_kinect_calibration, parse_kinect_calibration
from rgbde.calib.synthetic import make_synthetic_rig
from rgbde.errors import InputError
from rgbde.geometry import deg_from_rad, rotation_angle

JSON = Path(__file__).parent / "data" / "kinect" / "pyk4a_calibration.json"
RAW = json.loads(JSON.read_text())
DEPTH_PARAMS = RAW["CalibrationInformation"]["Cameras"][0]["Intrinsics"]["ModelParameters"]
COLOR_PARAMS = RAW["CalibrationInformation"]["Cameras"][1]["Intrinsics"]["ModelParameters"]


@pytest.fixture(scope="module")
def cal():
    return load_kinect_calibration(JSON)


def test_colour_relative_to_depth(cal):
    T = cal.T_rgb_depth
    np.testing.assert_allclose(T[:3, 3] * 1000, [-32.08, -2.21, 3.88], atol=0.005)
    assert float(deg_from_rad(rotation_angle(T[:3, :3]))) == pytest.approx(4.94, abs=0.005)


def test_colour_720p_like_the_sdk(cal):
    cam = cal.color_camera("720p")
    cx, cy, fx, fy = COLOR_PARAMS[:4]
    assert cam.size == (1280, 720)
    # SDK: scale by the 4:3 binned resolution 1280x960, crop 120 rows, centre of the top-left pixel at 0
    assert cam.fx == pytest.approx(fx * 1280) and cam.fy == pytest.approx(fy * 960)
    assert cam.cx == pytest.approx(cx * 1280 - 0.5) and cam.cy == pytest.approx(cy * 960 - 120 - 0.5)
    assert cam.distortion == "rational"
    k1, k2, k3, k4, k5, k6, codx, cody, p2, p1 = COLOR_PARAMS[4:14]
    assert cam.coeffs == pytest.approx((k1, k2, p1, p2, k3, k4, k5, k6))  # p2 is stored before p1
    assert cam.coeffs[2] == pytest.approx(-0.00016178244550246745)  # p1: the file's last value


@pytest.mark.parametrize("mode,size,crop_y,binned", [
    ("1080p", (1920, 1080), 180, (1920, 1440)), ("1440p", (2560, 1440), 240, (2560, 1920)),
    ("1536p", (2048, 1536), 0, (2048, 1536)), ("2160p", (3840, 2160), 360, (3840, 2880)),
    ("3072p", (4096, 3072), 0, (4096, 3072))])
def test_colour_modes(cal, mode, size, crop_y, binned):
    cam = cal.color_camera(mode)
    assert cam.size == size
    assert cam.fx == pytest.approx(COLOR_PARAMS[2] * binned[0])
    assert cam.cy == pytest.approx(COLOR_PARAMS[1] * binned[1] - crop_y - 0.5)


@pytest.mark.parametrize("mode,size,crop,binned", [
    ("nfov_unbinned", (640, 576), (192, 180), 1024), ("nfov_2x2binned", (320, 288), (96, 90), 512),
    ("wfov_unbinned", (1024, 1024), (0, 0), 1024), ("wfov_2x2binned", (512, 512), (0, 0), 512)])
def test_depth_modes(cal, mode, size, crop, binned):
    cam = cal.depth_camera(mode)
    cx, cy, fx, fy = DEPTH_PARAMS[:4]
    assert cam.size == size
    assert cam.fx == pytest.approx(fx * binned) and cam.fy == pytest.approx(fy * binned)
    assert cam.cx == pytest.approx(cx * binned - crop[0] - 0.5)
    assert cam.cy == pytest.approx(cy * binned - crop[1] - 0.5)


def test_unknown_mode_and_bad_file(cal, tmp_path):
    with pytest.raises(InputError, match="unknown colour mode"):
        cal.color_camera("4k")
    with pytest.raises(InputError, match="unknown depth mode"):
        cal.depth_camera("nfov_3x3")
    bad = tmp_path / "calibration.json"
    bad.write_text('{"CalibrationInformation": {"Cameras": []}}')
    with pytest.raises(InputError, match="no CALIBRATION_CameraPurposeDepth"):
        load_kinect_calibration(bad)
    bad.write_text("{not json")
    with pytest.raises(InputError, match="calibration.json: not valid JSON"):
        load_kinect_calibration(bad)
    with pytest.raises(InputError, match="not an Azure Kinect calibration"):
        parse_kinect_calibration({"foo": 1})


def test_calibration_found_inside_an_mkv(tmp_path):
    """The MKV attachment holds the JSON text; a fake container around it is enough."""
    mkv = tmp_path / "rec.mkv"
    mkv.write_bytes(b"\x1aE\xdf\xa3 matroska header bytes \x00\x01" + JSON.read_bytes() + b"\x00\x00 more clusters")
    cal = load_kinect_calibration(mkv)
    np.testing.assert_allclose(cal.T_rgb_depth, load_kinect_calibration(JSON).T_rgb_depth)


def test_factory_vs_ours_on_held_out_views(cal):
    """Fig. 2a on a synthetic rig whose truth is the factory calibration but slightly
    different: the truth reprojects better than the (slightly wrong) factory one."""
    truth_cams = {"depth": cal.depth_camera("nfov_unbinned"), "rgb": cal.color_camera("720p")}
    T_true = cal.T_rgb_depth.copy()
    T_true[:3, 3] += [0.002, -0.001, 0.0]  # the rig differs from the factory by 2 mm
    rig = make_synthetic_rig(n_views=6, noise_px=0.1, seed=8, cameras=truth_cams,
                             T_cam_depth={"depth": np.eye(4), "rgb": T_true})
    obs = rig.observations
    factory = transfer_rms_per_view(obs["depth"], obs["rgb"], truth_cams["depth"], truth_cams["rgb"], cal.T_rgb_depth)
    ours = transfer_rms_per_view(obs["depth"], obs["rgb"], truth_cams["depth"], truth_cams["rgb"], T_true)
    assert np.mean(list(ours.values())) < 0.5 < np.mean(list(factory.values()))


def test_calibration_from_the_real_recording():
    mkv = JSON.parent / "pyk4a_recording.mkv"
    if not mkv.is_file():
        pytest.skip("the recording is not in tests/data/kinect")
    np.testing.assert_allclose(load_kinect_calibration(mkv).T_rgb_depth, load_kinect_calibration(JSON).T_rgb_depth)
