"""Writing the Azure Kinect factory calibration (``rgbde.calib.kinect_factory``: ``factory_calibration_from_cameras``,
``kinect_calibration_json``) and attaching it to a Kinect ``.mkv`` (``write_kinect_mkv``): read back by the
existing parser, by ``KinectRecording`` and by ``load_kinect_calibration``, it gives the cameras that went in."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from rgbde.calib.kinect_factory import (
    BROWN_CONRADY,
    COLOR_MODES,
    DEPTH_MODES,
    RawCamera,
    factory_calibration_from_cameras,
    kinect_calibration_data,
    kinect_calibration_json,
    load_kinect_calibration,
    parse_kinect_calibration,
)
from rgbde.errors import InputError
from rgbde.geometry import CameraModel, compose, invert, make_pose, matrix_from_rotvec
from rgbde.rig import default_depth_camera, default_rgb_camera, default_T_rgb_depth

DATA = Path(__file__).resolve().parent / "data" / "kinect"
FACTORY_JSON = DATA / "pyk4a_calibration.json"

#: What the SDK's parser reads of each camera and inertial sensor (Azure-Kinect-Sensor-SDK
#: src/calibration/calibration.c: fill_in_camera_cal_data, fill_intrinsics, fill_in_imu_cal_data), and the keys
#: it finds them by (get_camera_calibration: Location; get_imu_calibration: SensorType).
SDK_CAMERA_KEYS = {"Intrinsics", "Rt", "SensorWidth", "SensorHeight", "MetricRadius", "Location"}
SDK_INTRINSICS_KEYS = {"ModelParameterCount", "ModelType", "ModelParameters"}
SDK_IMU_KEYS = {"BiasTemperatureModel", "BiasUncertainty", "MixingMatrixTemperatureModel", "ModelTypeMask", "Noise",
                "Rt", "SecondOrderScaling", "TemperatureBounds", "TemperatureC", "SensorType"}

#: Cameras with every Brown-Conrady coefficient non-zero (k1..k6, p1, p2), and an OpenCV 5-coefficient one.
RATIONAL_RGB = CameraModel(1280, 720, 612.3, 611.7, 638.9, 366.4, "rational",
                           (0.33, -2.49, -0.00016, -0.00013, 1.45, 0.21, -2.30, 1.38))
DEPTH_5 = CameraModel(640, 576, 504.6, 504.1, 321.2, 329.8, "5", (0.12, -0.21, 0.0004, -0.0006, 0.08))


def _T_rgb_depth() -> np.ndarray:
    return make_pose(matrix_from_rotvec(np.array([-0.0862, 0.0005, 0.0012])), np.array([-0.0321, -0.0022, 0.0039]))


def _as_rational(camera: CameraModel) -> CameraModel:
    """``camera`` in the model the factory file holds (OpenCV's rational model; rgbde's others are special cases)."""
    return CameraModel.from_opencv(camera.K, camera.opencv_distortion(), camera.width, camera.height)


def assert_same_camera(got: CameraModel, want: CameraModel) -> None:
    assert got.size == want.size
    np.testing.assert_allclose([got.fx, got.fy, got.cx, got.cy], [want.fx, want.fy, want.cx, want.cy], rtol=1e-12)
    np.testing.assert_allclose(np.pad(got.opencv_distortion(), (0, 8))[:8],
                               np.pad(want.opencv_distortion(), (0, 8))[:8], rtol=1e-12, atol=1e-15)


def _round_trip(cal):
    return parse_kinect_calibration(json.loads(kinect_calibration_json(cal)), source="written")


# --------------------------------------------------------------------------- from camera models (known truth)


def test_the_rigs_cameras_come_back_from_the_written_calibration():
    """The default rig's 720p colour and NFOV depth cameras and T_rgb_depth, written and parsed by the existing
    parser: the same cameras (as the rational model, float precision), the same transform (1e-9), the serial."""
    rgb, depth, T = default_rgb_camera(), default_depth_camera(), default_T_rgb_depth()
    back = _round_trip(factory_calibration_from_cameras(rgb, depth, T, serial="000123456789"))
    assert_same_camera(back.color_camera("720p"), rgb)
    assert_same_camera(back.depth_camera("nfov_unbinned"), depth)
    np.testing.assert_allclose(back.T_rgb_depth, T, rtol=0, atol=1e-9)
    assert back.serial == "000123456789"
    # the file holds the sensor, not the mode: 1080p is the same sensor crop binned 1.5 times as fine
    assert_same_camera(back.color_camera("1080p"), rgb.scaled(1.5))
    assert_same_camera(back.depth_camera("nfov_2x2binned"), depth.scaled(0.5))


def test_distorted_cameras_come_back_with_every_coefficient_in_its_place():
    """All eight Brown-Conrady coefficients non-zero (p1 != p2, k1..k6 distinct): stored in the SDK's order
    (cx, cy, fx, fy normalised, k1..k6, codx = cody = 0, p2, p1) and read back as they went in; the camera projects
    points where the original does."""
    cal = factory_calibration_from_cameras(RATIONAL_RGB, DEPTH_5, _T_rgb_depth())
    data = json.loads(kinect_calibration_json(cal))
    colour = next(c for c in data["CalibrationInformation"]["Cameras"]
                  if c["Purpose"] == "CALIBRATION_CameraPurposePhotoVideo")
    p = colour["Intrinsics"]["ModelParameters"]
    k1, k2, p1, p2, k3, k4, k5, k6 = RATIONAL_RGB.coeffs
    assert p[4:] == [k1, k2, k3, k4, k5, k6, 0.0, 0.0, p2, p1]
    (wb, hb), (ox, oy), _ = COLOR_MODES["720p"]
    np.testing.assert_allclose(p[:4], [(638.9 + 0.5 + ox) / wb, (366.4 + 0.5 + oy) / hb, 612.3 / wb, 611.7 / hb],
                               rtol=1e-15)
    assert (colour["SensorWidth"], colour["SensorHeight"]) == (4096, 3072)

    back = _round_trip(cal)
    assert_same_camera(back.color_camera("720p"), RATIONAL_RGB)
    assert_same_camera(back.depth_camera("nfov_unbinned"), DEPTH_5)
    np.testing.assert_allclose(back.T_rgb_depth, _T_rgb_depth(), rtol=0, atol=1e-9)
    pts = np.stack(np.meshgrid(np.linspace(-0.5, 0.5, 5), np.linspace(-0.3, 0.3, 5), [1.0]), -1).reshape(-1, 3)
    np.testing.assert_allclose(back.color_camera("720p").project(pts), RATIONAL_RGB.project(pts), atol=1e-9)


@pytest.mark.parametrize("model,coeffs", [("none", ()), ("k1k2", (0.1, -0.05)),
                                          ("5", (0.1, -0.05, 0.001, -0.002, 0.01))])
def test_each_of_rgbdes_distortion_models_is_written_as_brown_conrady(model, coeffs):
    """rgbde has no lens model the file cannot hold: each is the rational model with some coefficients 0."""
    rgb = CameraModel(1920, 1080, 918.0, 917.5, 958.1, 551.3, model, coeffs)
    data = kinect_calibration_data(factory_calibration_from_cameras(rgb, default_depth_camera(), np.eye(4)))
    assert {c["Intrinsics"]["ModelType"] for c in data["CalibrationInformation"]["Cameras"]} == {BROWN_CONRADY}
    assert_same_camera(parse_kinect_calibration(data).color_camera("1080p"), _as_rational(rgb))


@pytest.mark.parametrize("mode", sorted(DEPTH_MODES))
def test_a_depth_camera_in_any_depth_mode_comes_back_in_that_mode(mode):
    _, _, (w, h) = DEPTH_MODES[mode]
    depth = CameraModel(w, h, 0.49 * w, 0.49 * w, 0.51 * w - 0.5, 0.52 * h - 0.5, "5", (0.5, -0.02, 1e-4, -2e-4, 0.1))
    back = _round_trip(factory_calibration_from_cameras(default_rgb_camera(), depth, np.eye(4)))
    assert_same_camera(back.depth_camera(mode), depth)


def test_the_written_text_has_what_the_sdks_parser_reads():
    """Cameras found by Location (D0, PV0) with every field the SDK reads; both inertial sensors (the SDK's
    playback fails without them), ideal: unit mixing matrix, no bias."""
    data = kinect_calibration_data(factory_calibration_from_cameras(RATIONAL_RGB, DEPTH_5, _T_rgb_depth()))
    info = data["CalibrationInformation"]
    cams = {c["Location"]: c for c in info["Cameras"]}
    assert set(cams) == {"CALIBRATION_CameraLocationD0", "CALIBRATION_CameraLocationPV0"}
    for c in cams.values():
        assert SDK_CAMERA_KEYS <= set(c) and SDK_INTRINSICS_KEYS <= set(c["Intrinsics"])
        assert c["Intrinsics"]["ModelParameterCount"] == len(c["Intrinsics"]["ModelParameters"]) == 14
    imus = {s["SensorType"]: s for s in info["InertialSensors"]}
    assert set(imus) == {"CALIBRATION_InertialSensorType_Gyro", "CALIBRATION_InertialSensorType_Accelerometer"}
    factory = json.loads(FACTORY_JSON.read_text())["CalibrationInformation"]
    real = {s["SensorType"]: s for s in factory["InertialSensors"]}
    for kind, s in imus.items():
        assert SDK_IMU_KEYS <= set(s)
        for key in SDK_IMU_KEYS - {"SensorType", "Rt", "ModelTypeMask", "TemperatureC"}:
            assert len(s[key]) == len(real[kind][key]), key  # the SDK reads fixed-length arrays
        mixing = np.array(s["MixingMatrixTemperatureModel"]).reshape(9, 4)
        np.testing.assert_array_equal(mixing[:, 0].reshape(3, 3), np.eye(3))
        assert not np.any(mixing[:, 1:]) and not np.any(s["BiasTemperatureModel"])


# --------------------------------------------------------------------------- a real factory calibration


def test_the_shipped_factory_calibration_written_again_parses_to_the_same_cameras():
    """pyk4a's device calibration: parsed, written, parsed again: the stored parameters bit for bit, so every
    mode's cameras, T_rgb_depth and the serial are the same."""
    first = load_kinect_calibration(FACTORY_JSON)
    again = _round_trip(first)
    for a, b in ((first.color, again.color), (first.depth, again.depth)):
        np.testing.assert_array_equal(a.params, b.params)
        assert a.sensor_size == b.sensor_size and a.metric_radius == b.metric_radius
        np.testing.assert_array_equal(a.T_cam_depth, b.T_cam_depth)
    for mode in COLOR_MODES:
        assert again.color_camera(mode) == first.color_camera(mode)
    for mode in DEPTH_MODES:
        assert again.depth_camera(mode) == first.depth_camera(mode)
    np.testing.assert_array_equal(again.T_rgb_depth, first.T_rgb_depth)
    assert again.serial == first.serial == "001514394512"


def test_a_legacy_16_9_colour_entry_is_written_as_stored_and_reads_as_the_4_3_one():
    """Early devices stored the colour camera as 4096x2304; the writer keeps the entry, the parser converts it."""
    cal = load_kinect_calibration(FACTORY_JSON)
    p = cal.color.params.copy()
    p[1] = (p[1] * 3072 - 384) / 2304  # the 4:3 entry as a 16:9 one (the inverse of the SDK's conversion)
    p[3] = p[3] * 3072 / 2304
    legacy = RawCamera(cal.color.purpose, (4096, 2304), p, cal.color.model_type, 0.0, cal.color.T_cam_depth)
    back = _round_trip(type(cal)(cal.depth, legacy, "legacy", cal.serial))
    assert back.color.sensor_size == (4096, 2304)
    for mode in COLOR_MODES:
        a, b = back.color_camera(mode), cal.color_camera(mode)
        np.testing.assert_allclose([a.fx, a.fy, a.cx, a.cy], [b.fx, b.fy, b.cx, b.cy], rtol=1e-12)


# --------------------------------------------------------------------------- attached to a simulated kinect.mkv


def _frames(n: int = 3, h: int = 36, w: int = 64):
    return [(100_000 + k * 33_333, np.full((h, w, 3), 60 + 40 * k, np.uint8)) for k in range(n)]


def _imu(n: int = 20):
    t = 100_000 + np.arange(n, dtype=np.int64) * 625
    return {"imu_t_us": t, "gyro_rad_s": np.zeros((n, 3)), "acc_m_s2": np.tile([0.0, 0.0, 9.8], (n, 1))}


def test_the_calibration_attached_to_a_written_kinect_mkv_reads_back_as_the_cameras_that_went_in(tmp_path):
    pytest.importorskip("av")
    from rgbde.recordings.imu_kinect import write_kinect_mkv
    from rgbde.recordings.mkv import KinectRecording
    from test_mkv_write import layout

    text = kinect_calibration_json(factory_calibration_from_cameras(RATIONAL_RGB, DEPTH_5, _T_rgb_depth(),
                                                                    serial="000123456789"))
    path = write_kinect_mkv(tmp_path / "kinect.mkv", frames=_frames(), calibration_json=text, **_imu())
    rec = KinectRecording(path)
    assert rec.has_calibration and rec.calibration_json == text
    assert len(list(rec.captures())) == 3
    for cal in (rec.calibration, load_kinect_calibration(path)):
        assert_same_camera(cal.color_camera("720p"), RATIONAL_RGB)
        assert_same_camera(cal.depth_camera("nfov_unbinned"), DEPTH_5)
        np.testing.assert_allclose(cal.T_rgb_depth, _T_rgb_depth(), rtol=0, atol=1e-9)
        assert cal.serial == "000123456789"
    found = layout(path)  # attached as libk4arecord attaches it: the tag targets the attachment
    assert found["attachments"] == [(b"calibration.json", b"application/octet-stream", text)]
    assert ("K4A_CALIBRATION_FILE", "calibration.json", "ATTACHMENT", "attachment") in found["tags"]


def test_a_kinect_mkv_without_calibration_json_has_no_attachment_and_bad_text_is_refused(tmp_path):
    pytest.importorskip("av")
    from rgbde.recordings.imu_kinect import write_kinect_mkv
    from rgbde.recordings.mkv import KinectRecording

    assert not KinectRecording(write_kinect_mkv(tmp_path / "old.mkv", frames=_frames(2), **_imu())).has_calibration
    for bad, says in ((b"{not json", "not JSON"), (b'{"CalibrationInformation": {}}', "no CalibrationInformation"),
                      ("a str", "as bytes")):
        out = tmp_path / "bad.mkv"
        with pytest.raises(InputError, match=says) as err:
            write_kinect_mkv(out, frames=_frames(2), calibration_json=bad, **_imu())
        assert err.value.where == str(out) and not out.exists()


def test_simulate_calibration_attaches_the_cameras_it_rendered_with(tmp_path):
    """``simulate calibration``'s kinect.mkv carries the simulated Kinect's calibration: its colour camera in 720p
    (scaled by rgb_scale, the truth's rgb_camera), its depth camera and T_rgb_depth as in truth.json."""
    pytest.importorskip("av")
    from rgbde.recordings.mkv import KinectRecording
    from rgbde.synth.calibration_recording import CalibrationRecordingConfig, simulate_calibration

    config = CalibrationRecordingConfig(views=1, blinks=1, imu_seconds=0.0, supersample=1, rgb_scale=0.25,
                                        noise=False)
    truth = simulate_calibration(tmp_path / "rec", config, say=lambda *_: None)
    cal = KinectRecording(tmp_path / "rec" / "kinect.mkv").calibration

    def truth_camera(name):
        c = truth[name]
        return CameraModel(c["width"], c["height"], c["fx"], c["fy"], c["cx"], c["cy"], c["model"], c["dist"])

    assert_same_camera(cal.color_camera("720p").scaled(config.rgb_scale), _as_rational(truth_camera("rgb_camera")))
    assert_same_camera(cal.depth_camera("nfov_unbinned"), _as_rational(truth_camera("depth_camera")))
    T_rgb_depth = compose(invert(np.array(truth["T_event_rgb"])), np.array(truth["T_event_depth"]))
    np.testing.assert_allclose(cal.T_rgb_depth, T_rgb_depth, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- what the format cannot hold


def test_a_camera_in_no_kinect_mode_is_refused_naming_it_and_the_sizes():
    with pytest.raises(InputError, match=r"346x260 camera is no Azure Kinect mode.*1280x720") as err:
        factory_calibration_from_cameras(CameraModel(346, 260, 260.0, 260.0, 172.5, 129.5), DEPTH_5, np.eye(4))
    assert err.value.where == "rgb_camera"
    with pytest.raises(InputError, match=r"1280x720 camera is no Azure Kinect mode.*640x576") as err:
        factory_calibration_from_cameras(RATIONAL_RGB, RATIONAL_RGB, np.eye(4))
    assert err.value.where == "depth_camera"


@pytest.mark.parametrize("T,says", [(np.eye(3), r"\(4, 4\) transform"), (np.diag([1.0, 2.0, 1.0, 1.0]), "orthonormal"),
                                    (np.full((4, 4), np.nan), "NaN")])
def test_a_transform_that_is_not_rigid_is_refused(T, says):
    with pytest.raises(InputError, match=says) as err:
        factory_calibration_from_cameras(RATIONAL_RGB, DEPTH_5, T)
    assert err.value.where == "T_rgb_depth"


def _with_colour(**change) -> object:
    cal = factory_calibration_from_cameras(RATIONAL_RGB, DEPTH_5, _T_rgb_depth())
    c = cal.color
    fields = {"purpose": c.purpose, "sensor_size": c.sensor_size, "params": c.params, "model_type": c.model_type,
              "metric_radius": c.metric_radius, "T_cam_depth": c.T_cam_depth} | change
    return type(cal)(cal.depth, RawCamera(**fields), "cal.json")


@pytest.mark.parametrize("change,says", [
    ({"params": np.zeros(12)}, "12 parameters, expected 14"),
    ({"params": np.zeros(15)}, "15 parameters, expected 14"),
    ({"model_type": "CALIBRATION_LensDistortionModelRational6KT"}, "lens model .*Rational6KT.* cannot be written"),
    ({"model_type": "CALIBRATION_LensDistortionModelPolynomial3K"}, "lens model .*Polynomial3K"),
    ({"params": np.r_[np.full(10, 0.5), 0.01, 0.0, 0.0, 0.0]}, "centre of distortion"),
    ({"params": np.r_[np.nan, np.full(13, 0.5)]}, "finite"),
    ({"T_cam_depth": np.diag([2.0, 1.0, 1.0, 1.0])}, "T_cam_depth.*orthonormal"),
])
def test_a_raw_entry_the_format_cannot_hold_is_refused_naming_the_camera(change, says):
    cal = _with_colour(**change)
    before = cal.color.params.copy()
    with pytest.raises(InputError, match=says) as err:
        kinect_calibration_json(cal)
    assert err.value.where.startswith("cal.json: CALIBRATION_CameraPurposePhotoVideo")
    np.testing.assert_array_equal(cal.color.params, before)  # the input is left as it was


def test_the_calibration_keeps_copies_of_its_inputs():
    T = _T_rgb_depth()
    before = T.copy()
    cal = factory_calibration_from_cameras(RATIONAL_RGB, DEPTH_5, T)
    T[0, 3] = 5.0
    np.testing.assert_array_equal(cal.T_rgb_depth, before)
