"""Calibration files: JSON in SI units, OpenCV-readable YAML, depth maps.

JSON (ours): lengths in metres, angles in names that say ``_deg``, image
quantities in pixels (``_px``); poses are 4x4 lists named ``T_a_b`` (points
in b -> points in a). OpenCV YAML (``cv2.FileStorage``): ``camera_matrix``,
``distortion_coefficients``, ``image_width``, ``image_height`` per camera (with
the camera name as a prefix in rig files) and, for a pair, ``R`` and ``T``
(metres) of the second camera relative to the first, as ``cv2.stereoCalibrate``
returns them. Every write is atomic (a temporary sibling renamed into place).
This module converts and writes; it does no calibration maths.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from rgbde.errors import NUMPY_READ_ERRORS, InputError, exception_text
from rgbde.geometry import CameraModel, m_from_mm
from rgbde.io.atomic import atomic_write_path


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, Path):
        return str(x)
    if isinstance(x, (set, tuple)):
        return list(x)
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def save_json(path: str | os.PathLike, data: dict) -> Path:
    """Write ``data`` as indented JSON (NaN written as null), atomically."""
    path = Path(path)
    text = json.dumps(_nan_to_none(data), indent=2, default=_jsonable, allow_nan=False)
    with atomic_write_path(path) as tmp:
        tmp.write_text(text + "\n")
    return path


def _nan_to_none(x):
    if isinstance(x, dict):
        return {k: _nan_to_none(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_nan_to_none(v) for v in x]
    if isinstance(x, np.ndarray):
        return _nan_to_none(x.tolist())
    if isinstance(x, (float, np.floating)) and not np.isfinite(x):
        return None
    return x


def load_json(path: str | os.PathLike) -> dict:
    """Read a JSON object; ``InputError`` naming the file when missing or malformed."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(path, f"not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InputError(path, "expected a JSON object")
    return data


def camera_from_json(data: dict, *, where: str = "camera") -> CameraModel:
    """A ``CameraModel`` from our intrinsics JSON (``model, width, height, fx, fy, cx, cy, dist``),
    from a ``camera`` entry (``CameraModel.to_dict``), or from a rig file's camera entry."""
    if "camera" in data and isinstance(data["camera"], dict):
        return CameraModel.from_dict(data["camera"], where=where)
    if "distortion" in data and "coeffs" in data:
        return CameraModel.from_dict(data, where=where)
    try:
        K = np.array([[data["fx"], 0, data["cx"]], [0, data["fy"], data["cy"]], [0, 0, 1]], dtype=np.float64)
        cam = CameraModel.from_opencv(K, np.asarray(data.get("dist", []), dtype=np.float64), data["width"], data["height"])
    except KeyError as exc:
        raise InputError(where, f"camera description lacks key {exc.args[0]!r}") from None
    model = data.get("model")
    if model in ("k1k2", "5", "rational") and model != cam.distortion:
        # keep the model that was fitted, even when some coefficients are 0
        full = cam._full_coeffs()
        coeffs = {"k1k2": full[:2], "5": full[:5], "rational": full}[model]
        cam = CameraModel(cam.width, cam.height, cam.fx, cam.fy, cam.cx, cam.cy, model, tuple(coeffs))
    return cam


def load_camera(path: str | os.PathLike, *, name: str | None = None) -> CameraModel:
    """The camera of an intrinsics JSON, or camera ``name`` of a stereo/rig JSON."""
    data = load_json(path)
    if "cameras" in data and isinstance(data["cameras"], dict):
        cams = data["cameras"]
        if name is None:
            if len(cams) != 1:
                raise InputError(path, f"holds cameras {sorted(cams)}; say which one")
            name = next(iter(cams))
        if name not in cams:
            raise InputError(path, f"has no camera {name!r}; it holds {sorted(cams)}")
        return camera_from_json(cams[name], where=f"{path}: {name}")
    return camera_from_json(data, where=str(path))


def load_rig(path: str | os.PathLike) -> tuple[dict, dict, str]:
    """(cameras {name: CameraModel}, T_cam_ref {name: (4, 4)}, reference) of a rig/stereo JSON."""
    data = load_json(path)
    try:
        ref = data["reference"]
        cams = {n: camera_from_json(c, where=f"{path}: {n}") for n, c in data["cameras"].items()}
        T = {n: np.asarray(c["T_cam_ref"], dtype=np.float64) for n, c in data["cameras"].items()}
    except (KeyError, TypeError) as exc:
        raise InputError(path, f"not a rig file (missing {exc})") from None
    return cams, T, ref


def write_opencv_yaml(path: str | os.PathLike, cameras: dict, *, extrinsics: dict | None = None,
                      stereo: tuple[np.ndarray, np.ndarray] | None = None, scalars: dict | None = None,
                      prefix_names: bool | None = None) -> Path:
    """OpenCV-readable YAML (``cv2.FileStorage``) of cameras and extrinsics.

    ``cameras``: {name: CameraModel}; with one camera and ``prefix_names`` unset,
    keys are OpenCV's sample names (``camera_matrix`` ...), else prefixed
    ``<name>_camera_matrix``. ``extrinsics``: {key: (4, 4)} written as matrices;
    ``stereo``: (R (3, 3), t (3,) [m]) written as ``R`` and ``T``.
    """
    import cv2

    path = Path(path)
    prefix = len(cameras) > 1 if prefix_names is None else prefix_names
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.tmp-{os.getpid()}{path.suffix or '.yaml'}")
    fs = cv2.FileStorage(str(tmp), cv2.FILE_STORAGE_WRITE)
    if not fs.isOpened():
        raise InputError(path, "cannot be written")
    try:
        for name, cam in cameras.items():
            p = f"{name}_" if prefix else ""
            fs.write(p + "image_width", int(cam.width))
            fs.write(p + "image_height", int(cam.height))
            fs.write(p + "camera_matrix", cam.K)
            fs.write(p + "distortion_coefficients", cam.opencv_distortion().reshape(1, -1))
            fs.write(p + "distortion_model", cam.distortion)
        for key, T in (extrinsics or {}).items():
            fs.write(key, np.asarray(T, dtype=np.float64))
        if stereo is not None:
            fs.write("R", np.asarray(stereo[0], dtype=np.float64))
            fs.write("T", np.asarray(stereo[1], dtype=np.float64).reshape(3, 1))
        for key, value in (scalars or {}).items():
            fs.write(key, float(value) if isinstance(value, (float, np.floating)) else value)
    finally:
        fs.release()
    os.replace(tmp, path)
    return path


def read_opencv_yaml_camera(path: str | os.PathLike, *, name: str | None = None) -> CameraModel:
    """A camera back from ``write_opencv_yaml`` (or any OpenCV calibration YAML with these keys)."""
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    if not fs.isOpened():
        raise InputError(path, "cannot be read as OpenCV YAML")
    try:
        p = f"{name}_" if name else ""
        K = fs.getNode(p + "camera_matrix").mat()
        D = fs.getNode(p + "distortion_coefficients").mat()
        w = int(fs.getNode(p + "image_width").real())
        h = int(fs.getNode(p + "image_height").real())
    finally:
        fs.release()
    if K is None or D is None:
        raise InputError(path, f"lacks {p}camera_matrix or {p}distortion_coefficients")
    return CameraModel.from_opencv(K, D, w, h)


def read_depth_map(path: str | os.PathLike) -> np.ndarray:
    """Depth map (H, W) float32 [m]: 16-bit PNG/TIFF in millimetres (the Kinect's),
    ``.npy`` float in metres (or integer in millimetres); 0 = no measurement."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.suffix.lower() == ".npy":
        try:
            d = np.load(path, allow_pickle=False)
        except NUMPY_READ_ERRORS as exc:
            raise InputError(path, f"cannot be read as a .npy array ({exception_text(exc)})") from None
    else:
        d = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if d is None:
            raise InputError(path, "cannot be read as an image")
    d = np.asarray(d)
    if d.ndim != 2:
        raise InputError(path, f"a depth map must be one channel (H, W), got shape {d.shape}")
    if d.dtype.kind in "ui":
        return m_from_mm(d).astype(np.float32)
    if d.dtype.kind == "f":
        return np.where(np.isfinite(d), d, 0).astype(np.float32)
    raise InputError(path, f"unsupported depth dtype {d.dtype}")


def load_events_file(path: str | os.PathLike) -> np.ndarray:
    """Events (EVENT_DTYPE) from ``.npz``/``.npy``: a structured array with x, y, t, p,
    arrays named x, y, t, p, or the paper's N x 4 (or 4 x N) ``[t_us, x, y, p]``."""
    from rgbde.events import make_events, validate_events

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        raw = np.load(path, allow_pickle=False)
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"cannot be read as .npy/.npz ({exception_text(exc)})") from None
    if isinstance(raw, np.lib.npyio.NpzFile):
        keys = set(raw.files)
        if {"x", "y", "t", "p"} <= keys:
            ev = make_events(raw["x"], raw["y"], raw["t"], raw["p"])
            return validate_events(ev, str(path))
        if len(raw.files) != 1:
            raise InputError(path, f"expected arrays x, y, t, p or one event array, got {sorted(keys)}")
        raw = raw[raw.files[0]]
    a = np.asarray(raw)
    if a.dtype.names:
        return validate_events(a, str(path))
    if a.ndim == 2 and 4 in a.shape:
        cols = a if a.shape[1] == 4 else a.T
        order = np.argsort(cols[:, 0], kind="stable")
        cols = cols[order]
        return validate_events(make_events(cols[:, 1], cols[:, 2], cols[:, 0].astype(np.int64), cols[:, 3]), str(path))
    raise InputError(path, f"cannot read events from an array of shape {a.shape}")


def load_timestamps_us(path: str | os.PathLike) -> np.ndarray:
    """Frame timestamps [us] (int64) from ``.npy``/``.npz`` (one array) or text (one per line)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    try:
        if path.suffix.lower() in (".npy", ".npz"):
            raw = np.load(path, allow_pickle=False)
            if isinstance(raw, np.lib.npyio.NpzFile):
                raw = raw[raw.files[0]]
            t = np.asarray(raw)
        else:
            t = np.loadtxt(path, ndmin=1)
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"cannot read timestamps ({exception_text(exc)})") from None
    if t.ndim > 1 and sum(n > 1 for n in t.shape) > 1:
        raise InputError(path, f"expected one column of timestamps, got an array of shape {t.shape}")
    t = t.ravel()
    if t.size == 0:
        raise InputError(path, "holds no timestamp")
    if not np.issubdtype(t.dtype, np.number) or not np.all(np.isfinite(t)):
        raise InputError(path, "timestamps must be finite numbers (microseconds)")
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise InputError(path, f"timestamps must increase; entry {k + 1} ({t[k + 1]:g}) follows {t[k]:g}")
    return np.rint(t).astype(np.int64)


__all__ = [
    "camera_from_json",
    "load_camera",
    "load_events_file",
    "load_json",
    "load_rig",
    "load_timestamps_us",
    "read_depth_map",
    "read_opencv_yaml_camera",
    "save_json",
    "write_opencv_yaml",
]
