"""The Azure Kinect factory calibration (``calibration.json``, attached to every
Kinect MKV) as our camera models and extrinsics.

File layout (Azure Kinect Sensor SDK): ``CalibrationInformation.Cameras`` holds
one entry per camera (``Purpose`` ``CALIBRATION_CameraPurposeDepth`` and
``..._PhotoVideo``) with ``SensorWidth``/``SensorHeight``, ``Rt`` (rotation,
row-major 3x3, and translation in metres) and ``Intrinsics.ModelParameters``
normalised by the sensor size and ordered

    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, codx, cody, p2, p1   (p2 before p1!)

with (0, 0) at the *corner* of the top-left pixel. The Brown-Conrady model is
OpenCV's rational model (k1..k6, p1, p2; codx = cody = 0). A capture mode crops
and scales the sensor; as the SDK does, a mode's camera is

    fx' = fx * W_b,  cx' = cx * W_b - crop_x - 0.5    (same for y with H_b)

with ``W_b x H_b`` the sensor resolution binned for the mode and the -0.5
moving the origin to the centre of the top-left pixel (our convention).

``Rt`` of a camera maps depth-camera points into that camera, so the colour
camera's ``Rt`` is ``T_rgb_depth``. Everything is converted here, at the
boundary: lengths in metres, rotations as matrices.

Writing is the inverse (``factory_calibration_from_cameras`` and
``kinect_calibration_json``): a camera in a mode (known by its image size)
becomes the normalised sensor entry that ``mode_camera`` reads back, and the
text holds what the SDK's parser (``calibration.c``,
``calibration_create_from_raw``) looks up: each camera by its ``Location``
(``..._CameraLocationD0``, ``..._PV0``) with ``ModelParameterCount``,
``ModelType``, ``Rt``, ``SensorWidth``/``SensorHeight`` and ``MetricRadius``,
and the two ``InertialSensors`` (``SensorType`` gyroscope and accelerometer)
with every field it reads. The file's translations are metres, as rgbde's (the
SDK turns them into millimetres when it loads them), so nothing is converted.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, make_pose, validate_pose

#: Colour modes: name -> (binned sensor resolution (W, H), crop offset (x, y), output (W, H)).
COLOR_MODES = {
    "720p": ((1280, 960), (0, 120), (1280, 720)),
    "1080p": ((1920, 1440), (0, 180), (1920, 1080)),
    "1440p": ((2560, 1920), (0, 240), (2560, 1440)),
    "1536p": ((2048, 1536), (0, 0), (2048, 1536)),
    "2160p": ((3840, 2880), (0, 360), (3840, 2160)),
    "3072p": ((4096, 3072), (0, 0), (4096, 3072)),
}
#: Depth modes: name -> (binned sensor resolution, crop offset, output).
DEPTH_MODES = {
    "nfov_unbinned": ((1024, 1024), (192, 180), (640, 576)),
    "nfov_2x2binned": ((512, 512), (96, 90), (320, 288)),
    "wfov_unbinned": ((1024, 1024), (0, 0), (1024, 1024)),
    "wfov_2x2binned": ((512, 512), (0, 0), (512, 512)),
    "passive_ir": ((1024, 1024), (0, 0), (1024, 1024)),
}
_ALIASES = {"nfov": "nfov_unbinned", "wfov": "wfov_2x2binned", "nfov_binned": "nfov_2x2binned",
            "wfov_binned": "wfov_2x2binned", "k4a_depth_mode_nfov_unbinned": "nfov_unbinned"}

_PURPOSE = {"depth": "CALIBRATION_CameraPurposeDepth", "color": "CALIBRATION_CameraPurposePhotoVideo"}
#: Where the SDK's parser looks a camera up (its ``Location``), by our name of it.
_LOCATION = {"depth": "CALIBRATION_CameraLocationD0", "color": "CALIBRATION_CameraLocationPV0"}
#: The lens model of every Azure Kinect camera: OpenCV's rational model with the parameters in the SDK's order.
BROWN_CONRADY = "CALIBRATION_LensDistortionModelBrownConrady"
#: Native sensor resolutions (W, H): the colour camera's 4:3 sensor and the depth camera's.
COLOR_SENSOR_SIZE, DEPTH_SENSOR_SIZE = (4096, 3072), (1024, 1024)
#: Parameters of a camera entry (``ModelParameterCount``).
N_MODEL_PARAMETERS = 14


@dataclass(frozen=True)
class RawCamera:
    """One camera of the factory file, as stored (normalised intrinsics)."""

    purpose: str
    sensor_size: tuple[int, int]
    params: np.ndarray  # (14,) cx, cy, fx, fy, k1..k6, codx, cody, p2, p1
    model_type: str
    metric_radius: float
    T_cam_depth: np.ndarray  # (4, 4) [m]


def mode_camera(raw: RawCamera, mode: tuple) -> CameraModel:
    """Our ``CameraModel`` of ``raw`` in a capture ``mode`` (binned resolution, crop, output)."""
    (wb, hb), (ox, oy), (w, h) = mode
    cx, cy, fx, fy, k1, k2, k3, k4, k5, k6, codx, cody, p2, p1 = (float(x) for x in raw.params[:14])
    if codx != 0 or cody != 0:
        raise InputError("calibration", f"{raw.purpose}: a centre of distortion (codx, cody) = ({codx}, {cody}) "
                                        "is not OpenCV's model (only Rational6KT devices have one)")
    return CameraModel(w, h, fx * wb, fy * hb, cx * wb - ox - 0.5, cy * hb - oy - 0.5, "rational",
                       (k1, k2, p1, p2, k3, k4, k5, k6))


@dataclass(frozen=True)
class KinectFactoryCalibration:
    """The factory calibration of one Azure Kinect.

    Example:
        >>> cal = load_kinect_calibration("tests/data/kinect/pyk4a_calibration.json")
        >>> cal.color_camera("720p").size, cal.depth_camera("nfov_unbinned").size
        ((1280, 720), (640, 576))
    """

    depth: RawCamera
    color: RawCamera
    source: str
    serial: str = ""

    def color_camera(self, mode: str = "720p") -> CameraModel:
        """The colour camera in a colour mode: 720p, 1080p, 1440p, 1536p, 2160p, 3072p."""
        key = str(mode).lower().removeprefix("k4a_color_resolution_").removeprefix("color_")
        if key not in COLOR_MODES:
            raise InputError("--color-mode", f"unknown colour mode {mode!r}; expected one of {list(COLOR_MODES)}")
        raw = self.color
        if raw.sensor_size[0] * 9 // 16 == raw.sensor_size[1]:
            raw = _legacy_16_9_to_4_3(raw)
        return mode_camera(raw, COLOR_MODES[key])

    def depth_camera(self, mode: str = "nfov_unbinned") -> CameraModel:
        """The depth/IR camera in a depth mode: nfov_unbinned (640x576), nfov_2x2binned,
        wfov_unbinned, wfov_2x2binned, passive_ir."""
        key = str(mode).lower().removeprefix("k4a_depth_mode_").replace("-", "_")
        key = _ALIASES.get(key, key)
        if key not in DEPTH_MODES:
            raise InputError("--depth-mode", f"unknown depth mode {mode!r}; expected one of {list(DEPTH_MODES)}")
        return mode_camera(self.depth, DEPTH_MODES[key])

    @property
    def T_rgb_depth(self) -> np.ndarray:
        """(4, 4) depth-camera points -> colour-camera points [m] (the colour camera's ``Rt``)."""
        return self.color.T_cam_depth @ np.linalg.inv(self.depth.T_cam_depth)

    def to_dict(self, color_mode: str = "720p", depth_mode: str = "nfov_unbinned") -> dict:
        from rgbde.geometry import deg_from_rad, rotation_angle

        T = self.T_rgb_depth
        return {
            "source": self.source,
            "serial": self.serial,
            "color_mode": color_mode,
            "depth_mode": depth_mode,
            "rgb": self.color_camera(color_mode).to_dict(),
            "depth": self.depth_camera(depth_mode).to_dict(),
            "T_rgb_depth": T.tolist(),
            "baseline_m": float(np.linalg.norm(T[:3, 3])),
            "rotation_deg": float(deg_from_rad(rotation_angle(T[:3, :3]))),
        }


def _legacy_16_9_to_4_3(raw: RawCamera) -> RawCamera:
    """Early devices stored a 16:9 (4096x2304) colour calibration; the SDK turns it into
    4:3 (4096x3072) by shifting cy by 384 rows and renormalising. Same here."""
    (wb, hb), (ox, oy), (w, h) = (4096, 2304), (0, -384), (4096, 3072)
    p = raw.params.copy()
    p[0] = (p[0] * wb - ox) / w
    p[1] = (p[1] * hb - oy) / h
    p[2] = p[2] * wb / w
    p[3] = p[3] * hb / h
    return RawCamera(raw.purpose, (w, h), p, raw.model_type, raw.metric_radius, raw.T_cam_depth)


def _raw_camera(entry: dict, where: str) -> RawCamera:
    try:
        intr = entry["Intrinsics"]
        params = np.asarray(intr["ModelParameters"], dtype=np.float64)
        model_type = str(intr.get("ModelType", ""))
        rt = entry["Rt"]
        R = np.asarray(rt["Rotation"], dtype=np.float64).reshape(3, 3)
        t = np.asarray(rt["Translation"], dtype=np.float64).reshape(3)  # metres in the file
        size = (int(entry["SensorWidth"]), int(entry["SensorHeight"]))
        radius = float(entry.get("MetricRadius", 0.0))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(where, f"camera entry lacks or garbles {exc}") from None
    if params.size < 14:
        raise InputError(where, f"intrinsics have {params.size} parameters, expected 14")
    if "Rational6KT" in model_type:
        raise InputError(where, "Rational6KT lens model (early internal devices) is not supported")
    return RawCamera(str(entry.get("Purpose", "")), size, params, model_type, radius, make_pose(R, t))


def parse_kinect_calibration(data: dict, *, source: str = "calibration") -> KinectFactoryCalibration:
    """``KinectFactoryCalibration`` from the parsed JSON object."""
    try:
        info = data["CalibrationInformation"]
        cams = info["Cameras"]
    except (KeyError, TypeError):
        raise InputError(source, "not an Azure Kinect calibration (no CalibrationInformation.Cameras)") from None
    found = {}
    for entry in cams:
        for key, purpose in _PURPOSE.items():
            if entry.get("Purpose") == purpose:
                found[key] = _raw_camera(entry, f"{source}: {purpose}")
    for key in ("depth", "color"):
        if key not in found:
            raise InputError(source, f"no {_PURPOSE[key]} camera in the calibration")
    serial = str(info.get("Metadata", {}).get("SerialId", ""))
    return KinectFactoryCalibration(found["depth"], found["color"], source, serial)


def load_kinect_calibration(path: str | os.PathLike) -> KinectFactoryCalibration:
    """Read a ``calibration.json`` — or the calibration attached to a Kinect ``.mkv``
    (found by its JSON text inside the Matroska attachment)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    raw = path.read_bytes()
    if path.suffix.lower() == ".mkv":
        text = _json_in_mkv(raw, path)
    else:
        text = raw.decode("utf-8", errors="replace")
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(path, f"not valid JSON ({exc.msg} at line {exc.lineno})") from None
    return parse_kinect_calibration(data, source=str(path))


def _json_in_mkv(raw: bytes, path: Path) -> str:
    """The ``calibration.json`` attachment's text: the balanced JSON object around
    its ``"CalibrationInformation"`` key (Matroska stores attachments unencoded)."""
    key = raw.find(b'"CalibrationInformation"')
    if key < 0:
        raise InputError(path, "has no calibration.json attachment (no CalibrationInformation)")
    start = raw.rfind(b"{", 0, key)
    depth = 0
    for i in range(start, len(raw)):
        ch = raw[i]
        if ch == ord("{"):
            depth += 1
        elif ch == ord("}"):
            depth -= 1
            if depth == 0:
                return raw[start:i + 1].decode("utf-8", errors="replace")
    raise InputError(path, "calibration attachment is truncated")


# --------------------------------------------------------------------------- writing


def _rigid(T, where: str) -> np.ndarray:
    """A float64 copy of ``T``, a (4, 4) rigid transform; ``InputError`` naming ``where`` otherwise."""
    T = np.array(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError(where, f"must be a (4, 4) transform, got shape {T.shape}")
    return validate_pose(T, where)


def _mode_of(camera: CameraModel, modes: dict, where: str) -> tuple:
    """The capture mode whose output size is ``camera``'s (modes of one size crop and bin alike)."""
    for mode in modes.values():
        if tuple(mode[2]) == camera.size:
            return mode
    sizes = sorted({f"{w}x{h}" for _, _, (w, h) in modes.values()}, key=lambda s: int(s.split("x")[0]))
    raise InputError(where, f"a {camera.width}x{camera.height} camera is no Azure Kinect mode; the factory "
                            f"calibration describes the sensor in its modes' sizes {sizes}")


def sensor_camera(camera: CameraModel, mode: tuple, *, purpose: str, sensor_size: tuple[int, int],
                  T_cam_depth: np.ndarray, metric_radius: float = 0.0) -> RawCamera:
    """The factory entry whose camera in capture ``mode`` is ``camera``: the inverse of ``mode_camera``.

    Args:
        camera: the camera in the mode (its size is the mode's output size); any of rgbde's distortion models
            (each is a special case of the rational model the file holds).
        mode: (binned sensor resolution (W, H), crop offset (x, y), output (W, H)), as in ``COLOR_MODES``.
        T_cam_depth: (4, 4) depth-camera points -> this camera's points [m] (identity for the depth camera).
        metric_radius: the radius of valid projection in normalised coordinates; 0 = not estimated (the SDK then
            takes 1.7, about 120 deg).
    """
    (wb, hb), (ox, oy), _ = mode
    k1, k2, p1, p2, k3, k4, k5, k6 = np.pad(camera.opencv_distortion(), (0, 8))[:8]
    params = np.array([(camera.cx + 0.5 + ox) / wb, (camera.cy + 0.5 + oy) / hb, camera.fx / wb, camera.fy / hb,
                       k1, k2, k3, k4, k5, k6, 0.0, 0.0, p2, p1], dtype=np.float64)
    return RawCamera(purpose, tuple(sensor_size), params, BROWN_CONRADY, float(metric_radius),
                     np.array(T_cam_depth, dtype=np.float64))


def factory_calibration_from_cameras(rgb_camera: CameraModel, depth_camera: CameraModel, T_rgb_depth: np.ndarray,
                                     *, serial: str = "", source: str = "rgbde") -> KinectFactoryCalibration:
    """The factory calibration of a Kinect whose cameras, in their modes, are ``rgb_camera`` and ``depth_camera``.

    Args:
        rgb_camera: the colour camera in a colour mode (1280x720 for 720p, ... 4096x3072); written as the 4:3
            sensor (4096x3072), so every colour mode reads back from it.
        depth_camera: the depth/IR camera in a depth mode (640x576 NFOV unbinned, 320x288, 1024x1024, 512x512).
        T_rgb_depth: (4, 4) depth-camera points -> colour-camera points [m], rigid.
        serial: the device's serial number (``Metadata.SerialId``).

    ``color_camera(mode)`` / ``depth_camera(mode)`` of the result give the cameras back (as the rational model;
    to float precision) and ``T_rgb_depth`` the transform. A size that is no Kinect mode, or a transform that is
    not rigid, is an ``InputError`` naming the argument.

    Example:
        >>> from rgbde.rig import default_depth_camera, default_rgb_camera, default_T_rgb_depth
        >>> cal = factory_calibration_from_cameras(default_rgb_camera(), default_depth_camera(), default_T_rgb_depth())
        >>> round(cal.color_camera("720p").fx, 6), cal.color_camera("1080p").size
        (611.8, (1920, 1080))
    """
    T_rgb_depth = _rigid(T_rgb_depth, "T_rgb_depth")
    depth = sensor_camera(depth_camera, _mode_of(depth_camera, DEPTH_MODES, "depth_camera"),
                          purpose=_PURPOSE["depth"], sensor_size=DEPTH_SENSOR_SIZE, T_cam_depth=np.eye(4))
    color = sensor_camera(rgb_camera, _mode_of(rgb_camera, COLOR_MODES, "rgb_camera"), purpose=_PURPOSE["color"],
                          sensor_size=COLOR_SENSOR_SIZE, T_cam_depth=T_rgb_depth)
    return KinectFactoryCalibration(depth, color, source, str(serial))


def _rt_data(T: np.ndarray) -> dict:
    """``Rt`` of a transform: the rotation row-major, the translation in metres (the file's unit and ours)."""
    return {"Rotation": [float(x) for x in T[:3, :3].ravel()], "Translation": [float(x) for x in T[:3, 3]]}


def _camera_data(raw: RawCamera, key: str, where: str) -> dict:
    where = f"{where}: {_PURPOSE[key]}"
    params = np.asarray(raw.params, dtype=np.float64)
    if params.shape != (N_MODEL_PARAMETERS,):
        raise InputError(where, f"intrinsics have {params.size} parameters, expected {N_MODEL_PARAMETERS} "
                                "(cx, cy, fx, fy, k1..k6, codx, cody, p2, p1)")
    if raw.model_type not in ("", BROWN_CONRADY):
        raise InputError(where, f"lens model {raw.model_type!r} cannot be written; the Azure Kinect's is "
                                f"{BROWN_CONRADY}")
    if not np.all(np.isfinite(params)) or not np.isfinite(raw.metric_radius) or raw.metric_radius < 0:
        raise InputError(where, f"intrinsics must be finite (and MetricRadius >= 0), got {params.tolist()}, "
                                f"{raw.metric_radius}")
    if params[10] != 0 or params[11] != 0:
        raise InputError(where, f"a centre of distortion (codx, cody) = ({params[10]}, {params[11]}) is not "
                                "Brown-Conrady's (only Rational6KT devices have one)")
    width, height = (int(n) for n in raw.sensor_size)
    if width <= 0 or height <= 0:
        raise InputError(where, f"sensor size must be positive, got {width}x{height}")
    T = _rigid(raw.T_cam_depth, f"{where}: T_cam_depth")
    return {"Intrinsics": {"ModelParameterCount": N_MODEL_PARAMETERS, "ModelParameters": params.tolist(),
                           "ModelType": BROWN_CONRADY},
            "Location": _LOCATION[key], "Purpose": _PURPOSE[key], "MetricRadius": float(raw.metric_radius),
            "Rt": _rt_data(T), "SensorHeight": height, "SensorWidth": width}


#: The two inertial sensors the SDK's parser needs (by ``SensorType``), with the ``ModelTypeMask`` the Azure
#: Kinect's factory files give them, and their temperature range [deg C] (tests/data/kinect/pyk4a_calibration.json).
_INERTIAL_SENSORS = (("CALIBRATION_InertialSensorType_Gyro", 16), ("CALIBRATION_InertialSensorType_Accelerometer", 56))
_IMU_TEMPERATURE_BOUNDS_C = [5.0, 60.0]


def _ideal_inertial_sensor(sensor_type: str, model_type_mask: int, T_imu_depth: np.ndarray) -> dict:
    """An inertial sensor without bias, scale error or noise, in the layout the SDK reads: per axis a cubic
    temperature model (4 coefficients, constant first) of the bias and of each entry of the 3x3 mixing matrix."""
    mixing = np.zeros((9, 4))
    mixing[[0, 4, 8], 0] = 1.0  # the identity, at every temperature
    return {"BiasTemperatureModel": [0.0] * 12, "BiasUncertainty": [0.0] * 3,
            "Id": "CALIBRATION_InertialSensorId_LSM6DSM", "MixingMatrixTemperatureModel": mixing.ravel().tolist(),
            "ModelTypeMask": model_type_mask, "Noise": [0.0] * 6, "Rt": _rt_data(T_imu_depth),
            "SecondOrderScaling": [0.0] * 9, "SensorType": sensor_type,
            "TemperatureBounds": list(_IMU_TEMPERATURE_BOUNDS_C), "TemperatureC": 0.0}


def kinect_calibration_data(cal: KinectFactoryCalibration, *, T_imu_depth: np.ndarray | None = None) -> dict:
    """The ``calibration.json`` object of ``cal``: the inverse of ``parse_kinect_calibration``.

    Both cameras as stored (a 16:9 colour entry stays one); the inertial sensors ideal (no bias, unit scale,
    no noise; ``KinectFactoryCalibration`` does not keep a device's), mounted at ``T_imu_depth`` (4, 4)
    depth-camera points -> IMU points [m], identity when None. ``InputError`` naming the camera for what the
    format cannot hold: not 14 parameters, another lens model, a centre of distortion, non-finite numbers, a
    transform that is not rigid.
    """
    T_imu_depth = np.eye(4) if T_imu_depth is None else _rigid(T_imu_depth, "T_imu_depth")
    cameras = [_camera_data(cal.depth, "depth", cal.source), _camera_data(cal.color, "color", cal.source)]
    return {"CalibrationInformation": {
        "Cameras": cameras,
        "InertialSensors": [_ideal_inertial_sensor(t, mask, T_imu_depth) for t, mask in _INERTIAL_SENSORS],
        "Metadata": {"SerialId": str(cal.serial), "Notes": "written by rgbde"},
    }}


def kinect_calibration_json(cal: KinectFactoryCalibration, *, T_imu_depth: np.ndarray | None = None) -> bytes:
    """The ``calibration.json`` text of ``cal`` (UTF-8), as the Kinect recorder attaches it to an ``.mkv``;
    ``kinect_calibration_data`` says what it holds. Numbers are written exactly (shortest round-trip repr)."""
    return json.dumps(kinect_calibration_data(cal, T_imu_depth=T_imu_depth), indent=2).encode("utf-8")


__all__ = [
    "BROWN_CONRADY",
    "COLOR_MODES",
    "COLOR_SENSOR_SIZE",
    "DEPTH_MODES",
    "DEPTH_SENSOR_SIZE",
    "KinectFactoryCalibration",
    "RawCamera",
    "factory_calibration_from_cameras",
    "kinect_calibration_data",
    "kinect_calibration_json",
    "load_kinect_calibration",
    "mode_camera",
    "parse_kinect_calibration",
    "sensor_camera",
]
