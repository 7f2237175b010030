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
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry import CameraModel, make_pose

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


__all__ = [
    "COLOR_MODES",
    "DEPTH_MODES",
    "KinectFactoryCalibration",
    "RawCamera",
    "load_kinect_calibration",
    "mode_camera",
    "parse_kinect_calibration",
]
