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
import warnings
from pathlib import Path

import numpy as np

from rgbde.errors import NUMPY_READ_ERRORS, InputError, exception_text
from rgbde.geometry import CameraModel, m_from_mm
from rgbde.io.atomic import atomic_write_path
from rgbde.io.paper_layout import as_timestamps_us, events_from_columns, events_from_paper, file_start, numpy_file_kind
from rgbde.io.json_object import load_json_object
from rgbde.io.sequence import pose_from_json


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
    """Read a JSON object; ``InputError`` naming the file when missing or malformed
    (``rgbde.io.json_object.load_json_object``)."""
    return load_json_object(path)


def camera_from_json(data: dict, *, where: str = "camera") -> CameraModel:
    """A ``CameraModel`` from our intrinsics JSON (``model, width, height, fx, fy, cx, cy, dist``),
    from a ``camera`` entry (``CameraModel.to_dict``), or from a rig file's camera entry."""
    if not isinstance(data, dict):
        raise InputError(where, f"a camera description must be a JSON object, got {type(data).__name__}")
    try:
        return _camera_from_json(data, where)
    except InputError:
        raise
    except (TypeError, ValueError, OverflowError) as exc:  # a value of the wrong kind: a list for a number, ...
        raise InputError(where, f"bad camera description: {exception_text(exc)}") from None


def _camera_from_json(data: dict, where: str) -> CameraModel:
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


def rig_cameras(data: dict, source: str, *, names: tuple[str, ...] | None = None) -> tuple[dict, dict]:
    """The ``cameras`` section of a rig JSON object (``rgbde calibrate`` writes it, ``rgbde convert`` reads it).

    Returns ``({name: CameraModel}, {name: T_cam_ref (4, 4)})`` for the cameras
    in ``names`` (default: all; others are skipped unread). Every entry must be
    an object with a camera (``camera_from_json``) and, unless it is the
    reference, its ``T_cam_ref`` (points of the reference -> points of the
    camera [m]); the reference's ``T_cam_ref`` is the identity when left out.
    ``data["reference"]`` must be a string and ``data["cameras"]`` an object
    (the callers check which names they need).
    """
    reference, entries = data.get("reference"), data.get("cameras")
    cameras, T_cam_ref = {}, {}
    for name, entry in entries.items():
        if names is not None and name not in names:
            continue  # e.g. extra cameras of a calibration: not used here
        if not isinstance(entry, dict):
            raise InputError(source, f"cameras.{name} must be an object")
        cameras[name] = camera_from_json(entry, where=f"{source}: cameras.{name}")
        if "T_cam_ref" in entry:
            T_cam_ref[name] = pose_from_json(entry["T_cam_ref"], source, f"cameras.{name}.T_cam_ref")
        elif name != reference:
            raise InputError(source, f"cameras.{name} lacks T_cam_ref (points of {reference} -> points of {name}, m)")
    return cameras, T_cam_ref


def load_rig(path: str | os.PathLike) -> tuple[dict, dict, str]:
    """(cameras {name: CameraModel}, T_cam_ref {name: (4, 4)}, reference) of a rig/stereo JSON (``rig_cameras``)."""
    data = load_json(path)
    ref, entries = data.get("reference"), data.get("cameras")
    if not isinstance(ref, str) or not isinstance(entries, dict):
        raise InputError(path, "not a rig file (needs 'reference', the name of a camera, and 'cameras', an object)")
    cams, T = rig_cameras(data, str(path))
    if ref not in cams:
        raise InputError(path, f"reference {ref!r} is not one of its cameras {sorted(cams)}")
    T.setdefault(ref, np.eye(4))
    return cams, {n: T[n] for n in cams}, ref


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
    from rgbde.calib.targets import read_image

    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    d = load_numpy(path, "cannot be read as a depth map") if path.suffix.lower() == ".npy" else read_image(path)
    d = np.asarray(d)
    if d.ndim != 2:
        raise InputError(path, f"a depth map must be one channel (H, W), got shape {d.shape}")
    if d.dtype.kind in "ui":
        return m_from_mm(d).astype(np.float32)
    if d.dtype.kind == "f":
        return np.where(np.isfinite(d), d, 0).astype(np.float32)
    raise InputError(path, f"unsupported depth dtype {d.dtype}")


def load_numpy(path: Path, problem: str, *, single: bool = True):
    """The array of a ``.npy`` file, or of a one-array ``.npz`` (with ``single=False``: the open
    ``NpzFile``); any other file (told by its first bytes, whatever its name) is
    ``InputError(path, f"{problem}: not a numpy .npy or .npz file (...)")``."""
    kind = numpy_file_kind(path)
    if kind is None:
        raise InputError(path, f"{problem}: not a numpy .npy or .npz file ({file_start(path)})")
    try:
        raw = np.load(path, allow_pickle=False)
        if kind == "npz" and single:
            with raw:
                if len(raw.files) != 1:
                    raise InputError(path, f"must hold exactly one array, holds {len(raw.files)}: {raw.files}")
                return raw[raw.files[0]]
        return raw
    except InputError:
        raise
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"cannot be read as .{kind} ({exception_text(exc)})") from None


#: Event files ``load_events_file`` reads through ``rgbde.recordings`` (by suffix).
RECORDING_EVENT_SUFFIXES = (".aedat4", ".h5", ".hdf5", ".txt")


def load_events_file(path: str | os.PathLike) -> np.ndarray:
    """Events (EVENT_DTYPE, sorted by t) of a file: ``.npz``/``.npy`` holding a structured
    array with x, y, t, p, arrays named x, y, t, p, or the paper's N x 4 (or 4 x N)
    ``[t_us, x, y, p]``; or a recording's event file (``.aedat4``, ``.h5``, ``.txt``)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.suffix.lower() in RECORDING_EVENT_SUFFIXES:
        from rgbde.recordings.event_files import read_events

        return read_events(path)
    problem = ("is not an events file of a known kind (.npz/.npy holding x, y, t, p or the paper's N x 4 "
               f"[t_us, x, y, p]; or {', '.join(RECORDING_EVENT_SUFFIXES)})")
    raw = load_numpy(path, problem, single=False)
    if isinstance(raw, np.lib.npyio.NpzFile):
        with raw:
            keys = set(raw.files)
            try:
                if {"x", "y", "t", "p"} <= keys:
                    columns = {k: raw[k] for k in "txyp"}
                elif len(raw.files) == 1:
                    raw = raw[raw.files[0]]
                    columns = None
                else:
                    raise InputError(path, f"expected arrays x, y, t, p or one event array, got {sorted(keys)}")
            except NUMPY_READ_ERRORS as exc:
                if isinstance(exc, InputError):
                    raise
                raise InputError(path, f"cannot be read as .npz ({exception_text(exc)})") from None
        if columns is not None:
            return _sorted_events(events_from_columns(*columns.values(), path), path)
    a = np.asarray(raw)
    if a.dtype.names:
        if not {"x", "y", "t", "p"} <= set(a.dtype.names):
            raise InputError(path, f"events need fields x, y, t, p; got dtype {a.dtype}")
        return _sorted_events(events_from_columns(a["t"], a["x"], a["y"], a["p"], path), path)
    if a.ndim == 2 and 4 in a.shape:
        return _sorted_events(events_from_paper(a, path), path)
    raise InputError(path, f"cannot read events from an array of shape {a.shape} and dtype {a.dtype}")


def _sorted_events(events: np.ndarray, path: Path) -> np.ndarray:
    from rgbde.events import validate_events

    return validate_events(events[np.argsort(events["t"], kind="stable")], str(path))


def load_timestamps_us(path: str | os.PathLike) -> np.ndarray:
    """Frame timestamps [us] (int64) from ``.npy``/``.npz`` (one array) or text (one per line)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    if path.suffix.lower() in (".npy", ".npz"):
        t = np.asarray(load_numpy(path, "cannot read timestamps"))
    else:
        try:
            with warnings.catch_warnings():  # an empty file: "holds no timestamp" below says it
                warnings.filterwarnings("ignore", "loadtxt: input contained no data", UserWarning)
                t = np.loadtxt(path, ndmin=1)
        except (*NUMPY_READ_ERRORS, UnicodeDecodeError) as exc:
            raise InputError(path, f"cannot read timestamps ({exception_text(exc)})") from None
    if t.ndim > 1 and sum(n > 1 for n in t.shape) > 1:
        raise InputError(path, f"expected one column of timestamps, got an array of shape {t.shape}")
    t = t.ravel()
    if t.size == 0:
        raise InputError(path, "holds no timestamp")
    if not np.issubdtype(t.dtype, np.number) or not np.all(np.isfinite(t)):
        raise InputError(path, "timestamps must be finite numbers (microseconds)")
    t = as_timestamps_us(t, path, "timestamps")
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0])
        raise InputError(path, f"timestamps must increase; entry {k + 1} ({t[k + 1]}) follows {t[k]}")
    return t


__all__ = [
    "camera_from_json",
    "load_camera",
    "load_events_file",
    "load_json",
    "load_numpy",
    "load_rig",
    "rig_cameras",
    "load_timestamps_us",
    "read_depth_map",
    "read_opencv_yaml_camera",
    "save_json",
    "write_opencv_yaml",
]
