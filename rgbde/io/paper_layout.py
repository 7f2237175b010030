"""Reader and writer of the paper's per-sequence folder (the RGB-D-E dataset layout).

Every unit and axis conversion between that layout and rgbde's conventions
happens here, with the functions of ``rgbde.geometry.conventions``. What each
file holds, and what a round trip loses, is written up in
``docs/dataset_layouts.md``. In short:

==========================  =====================================================
``camera.json``/``dvs.json``  focalX, focalY, centerX, centerY [px], width, height,
                            distortion (OpenCV order, length 0, 4, 5 or 8)
``transfo_mat.npy``         (4, 4) T_event<-rgb, OpenCV axes, translation [mm]
``fevents.npz``             (N, 4) [t_us, x, y, p], p > 0 means positive
``frames.npz``              (N, H, W, 4): B, G, R, depth [mm]
``ts_frames.npz``           (N,) frame timestamps [us]
``poses.npy``               (N, 6) [t (m), rotation vector (deg)], OpenGL camera axes
``davis_frame.npz``         (K, h, w) APS frames (optional)
``davis_frame_ts.npz``      (K,) APS timestamps [us] (optional)
``poses_T_rgb_obj.npy``     ours: (N, 4, 4) float64 exact poses, OpenCV axes [m]
``rgbde.json``              ours: meta dict, exact extrinsics, distortion model names
==========================  =====================================================
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from rgbde.errors import NUMPY_READ_ERRORS, InputError, exception_text
from rgbde.events import make_events
from rgbde.geometry import (
    CameraModel,
    DISTORTION_MODELS,
    deg_from_rad,
    flip_cv_gl,
    m_from_mm,
    mm_from_m,
    pose_from_rotvec_translation,
    rad_from_deg,
    rotvec_translation_from_pose,
)
from rgbde.io.atomic import atomic_dir
from rgbde.io.json_object import load_json_object
from rgbde.io.sequence_container import (
    Sequence,
    check_depth_values,
    check_event_array,
    check_frame_times,
    check_poses,
)

CAMERA_FILE = "camera.json"
DVS_FILE = "dvs.json"
EXTRINSICS_FILE = "transfo_mat.npy"
EVENTS_FILE = "fevents.npz"
FRAMES_FILE = "frames.npz"
FRAME_TS_FILE = "ts_frames.npz"
POSES_FILE = "poses.npy"
APS_FILE = "davis_frame.npz"
APS_TS_FILE = "davis_frame_ts.npz"
EXACT_POSES_FILE = "poses_T_rgb_obj.npy"
EXTRAS_FILE = "rgbde.json"

EXTRAS_FORMAT = "rgbde.paper-extras"
EXTRAS_VERSION = 1

#: Lengths of the paper's ``distortion`` list that we read (OpenCV's layouts).
DISTORTION_LENGTHS = (0, 4, 5, 8)

#: An exact copy (poses_T_rgb_obj.npy, rgbde.json extrinsics) must agree with the
#: paper's own file to this much [m, and rotation-matrix entries]; else the
#: folder was edited by hand and we refuse to guess which file is right.
EXACT_COPY_ATOL = 1e-6

#: Largest depth a uint16 millimetre channel holds [mm].
MAX_DEPTH_MM = np.iinfo(np.uint16).max


# --------------------------------------------------------------------------- small file readers


def _require(path: Path) -> Path:
    if not path.is_file():
        raise InputError(path, "missing: the paper layout needs this file")
    return path


#: How numpy's files start: ``.npy`` its own magic, ``.npz`` a zip archive (an empty one: end record).
NPY_MAGIC = b"\x93NUMPY"
NPZ_MAGICS = (b"PK\x03\x04", b"PK\x05\x06")


def numpy_file_kind(path: str | os.PathLike) -> str | None:
    """``"npy"``, ``"npz"`` or None (anything else), from the first bytes of the file at ``path``."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(NPY_MAGIC))
    except OSError as exc:
        raise InputError(path, f"cannot be read: {exception_text(exc)}") from None
    if head.startswith(NPY_MAGIC):
        return "npy"
    if head.startswith(NPZ_MAGICS):
        return "npz"
    return None


def file_start(path: str | os.PathLike) -> str:
    """The first bytes of a file, for a message that says what it is not."""
    with open(path, "rb") as f:
        head = f.read(8)
    return f"it starts with {head!r}" if head else "it is empty"


def _require_kind(path: Path, kind: str) -> None:
    if numpy_file_kind(path) != kind:
        raise InputError(path, f"cannot be read as .{kind}: not a numpy .{kind} file ({file_start(path)})")


def load_npz_single(path: str | os.PathLike) -> np.ndarray:
    """The one array an ``.npz`` file holds, whatever its key (``arr_0``, ...)."""
    path = _require(Path(path))
    _require_kind(path, "npz")
    try:
        with np.load(path, allow_pickle=False) as data:
            keys = list(data.files)
            if len(keys) != 1:
                raise InputError(path, f"must hold exactly one array, holds {len(keys)}: {keys}")
            return data[keys[0]]
    except InputError:
        raise
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"cannot be read as .npz: {exception_text(exc)}") from None


def load_npy(path: str | os.PathLike) -> np.ndarray:
    """An ``.npy`` array (no pickles)."""
    path = _require(Path(path))
    _require_kind(path, "npy")
    try:
        return np.load(path, allow_pickle=False)
    except NUMPY_READ_ERRORS as exc:
        raise InputError(path, f"cannot be read as .npy: {exception_text(exc)}") from None


def load_json(path: str | os.PathLike) -> dict:
    """A paper-layout JSON object file (``camera.json``); missing, it is named as the layout's."""
    return load_json_object(path, missing="missing: the paper layout needs this file")


def _numeric(a: np.ndarray, where: Path, what: str) -> np.ndarray:
    if a.dtype.kind not in "biuf":
        raise InputError(where, f"{what} must be numeric, got dtype {a.dtype}")
    return a


def _as_integers(a: np.ndarray, where: Path, what: str, *, lo: int, hi: int, dtype=np.int64) -> np.ndarray:
    """Whole numbers in [lo, hi] -> ``dtype``; float input must hold whole numbers."""
    a = _numeric(np.asarray(a), where, what)
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)):
            raise InputError(where, f"{what} contains NaN or inf")
        if np.any(a != np.rint(a)):
            raise InputError(where, f"{what} must be whole numbers, got fractional values")
    if a.size and a.min() < lo:
        raise InputError(where, f"{what} must be >= {lo}, got minimum {a.min()}")
    if a.size and a.max() > hi:
        raise InputError(where, f"{what} must be <= {hi}, got maximum {a.max()}")
    return a.astype(dtype)


#: Float timestamps [us] must lie in [-2^63, 2^63) to become int64 (a cast would wrap them silently).
INT64_LIMIT = float(2**63)


def as_timestamps_us(a, where: str | os.PathLike, what: str) -> np.ndarray:
    """Timestamps [us] (any numeric array) -> int64; floats are rounded to the nearest microsecond.

    NaN, inf and values beyond int64 (about 292,000 years of microseconds) are
    refused, naming ``where`` and the first such value.
    """
    a = _numeric(np.asarray(a), where, what)
    if a.dtype.kind == "f":
        if not np.all(np.isfinite(a)):
            raise InputError(where, f"{what} contain NaN or inf")
        a = np.rint(a)
        bad = np.flatnonzero((a < -INT64_LIMIT) | (a >= INT64_LIMIT))
    elif a.dtype.kind == "u":
        bad = np.flatnonzero(a > np.iinfo(np.int64).max)
    else:
        bad = np.zeros(0, dtype=np.int64)
    if bad.size:
        i = int(bad[0])
        raise InputError(where, f"{what}: entry {i} is {float(a.flat[i]):g} us, beyond the range of int64 "
                                f"microseconds (|t| < 9.2e18 us)")
    return a.astype(np.int64)


# --------------------------------------------------------------------------- cameras


def camera_from_paper(d: dict, where: Path) -> CameraModel:
    """``camera.json``/``dvs.json`` dict -> ``CameraModel`` (distortion via ``from_opencv``)."""
    try:
        fx, fy, cx, cy = (float(d[k]) for k in ("focalX", "focalY", "centerX", "centerY"))
        width, height = int(d["width"]), int(d["height"])
    except KeyError as exc:
        needs = "focalX, focalY, centerX, centerY, width, height"
        raise InputError(where, f"lacks key {exc.args[0]!r} (needs {needs})") from None
    except (TypeError, ValueError) as exc:
        raise InputError(where, f"has a non-numeric camera value: {exc}") from None
    dist = np.asarray(d.get("distortion", []), dtype=object).ravel()
    if dist.size not in DISTORTION_LENGTHS:
        raise InputError(
            where, f"distortion has {dist.size} coefficients; expected one of {DISTORTION_LENGTHS} (OpenCV order)"
        )
    try:
        dist = dist.astype(np.float64)
    except (TypeError, ValueError):
        raise InputError(where, "distortion coefficients must be numbers") from None
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    try:
        return CameraModel.from_opencv(K, dist, width, height)
    except InputError as exc:
        raise InputError(where, exc.problem) from None


def camera_to_paper(camera: CameraModel) -> dict:
    """``CameraModel`` -> the paper's camera dict; distortion in OpenCV order."""
    return {
        "focalX": camera.fx,
        "focalY": camera.fy,
        "centerX": camera.cx,
        "centerY": camera.cy,
        "width": camera.width,
        "height": camera.height,
        "distortion": [float(c) for c in camera.opencv_distortion()],
    }


def _with_model(camera: CameraModel, model: str | None) -> CameraModel:
    """Re-express ``camera`` in distortion ``model`` when that loses nothing.

    ``from_opencv`` picks the smallest model holding the non-zero coefficients,
    so a "5" camera with k3 = p1 = p2 = 0 reads back as "k1k2"; the model name
    kept in rgbde.json restores it. Otherwise the camera is returned unchanged.
    """
    if not isinstance(model, str) or model == camera.distortion or model not in DISTORTION_MODELS:
        return camera
    full = np.zeros(8)
    d = camera.opencv_distortion()
    full[: d.size] = d
    if model == "k1k2":
        coeffs, rest = full[:2], full[2:]
    else:
        n = DISTORTION_MODELS[model]
        coeffs, rest = full[:n], full[n:]
    if np.any(rest != 0):
        return camera
    return CameraModel(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, model, tuple(coeffs))


# --------------------------------------------------------------------------- per-file conversions


def events_from_paper(raw: np.ndarray, where: Path) -> np.ndarray:
    """(N, 4) or (4, N) [t_us, x, y, p] -> structured events (p > 0 -> +1, else -1).

    A (4, 4) array is read as N x 4 (the authors' loader's layout).
    """
    raw = _numeric(np.asarray(raw), where, "events")
    if raw.ndim != 2 or 4 not in raw.shape:
        raise InputError(where, f"events must have shape (N, 4) or (4, N) as [t_us, x, y, p], got {raw.shape}")
    cols = raw if raw.shape[1] == 4 else raw.T
    return events_from_columns(cols[:, 0], cols[:, 1], cols[:, 2], cols[:, 3], where)


def events_from_columns(t, x, y, p, where: str | os.PathLike) -> np.ndarray:
    """Columns t [us], x, y [px], p (> 0 positive) of one length -> structured events (not sorted here).

    Each column is checked: numeric, 1-D; t within int64 microseconds; x, y
    whole numbers in [0, 65535].
    """
    columns = {"t": np.asarray(t), "x": np.asarray(x), "y": np.asarray(y), "p": np.asarray(p)}
    shapes = {k: c.shape for k, c in columns.items()}
    if any(len(s) != 1 for s in shapes.values()) or len(set(shapes.values())) != 1:
        raise InputError(where, f"event columns t, x, y, p must be 1-D of one length, got shapes {shapes}")
    t = as_timestamps_us(columns["t"], where, "event timestamps")
    x = _as_integers(columns["x"], where, "event x", lo=0, hi=np.iinfo(np.uint16).max)
    y = _as_integers(columns["y"], where, "event y", lo=0, hi=np.iinfo(np.uint16).max)
    p = _numeric(columns["p"], where, "event polarity")
    if p.dtype.kind == "f" and not np.all(np.isfinite(p)):
        raise InputError(where, "event polarity contains NaN or inf")
    return make_events(x, y, t, p)


def events_to_paper(events: np.ndarray) -> np.ndarray:
    """Structured events -> (N, 4) int64 [t_us, x, y, p] with p in {-1, +1}."""
    out = np.empty((events.shape[0], 4), dtype=np.int64)
    out[:, 0] = events["t"]
    out[:, 1] = events["x"]
    out[:, 2] = events["y"]
    out[:, 3] = events["p"]
    return out


def frames_from_paper(raw: np.ndarray, where: Path) -> tuple[np.ndarray, np.ndarray]:
    """(N, H, W, 4) BGR + depth [mm] -> rgb (N, H, W, 3) uint8, depth (N, H, W) float32 [m].

    Non-finite depth is read as missing (0).
    """
    raw = _numeric(np.asarray(raw), where, "frames")
    if raw.ndim != 4 or raw.shape[3] != 4:
        raise InputError(where, f"frames must have shape (N, H, W, 4) as B, G, R, depth [mm], got {raw.shape}")
    bgr = _as_integers(raw[..., :3], where, "frames' B, G, R channels", lo=0, hi=255, dtype=np.uint8)
    rgb = np.ascontiguousarray(bgr[..., ::-1])
    depth_mm = raw[..., 3].astype(np.float64)
    depth_mm[~np.isfinite(depth_mm)] = 0.0
    depth = m_from_mm(depth_mm).astype(np.float32)
    check_depth_values(depth, where)
    return rgb, depth


def frames_to_paper(rgb, depth, where: Path) -> np.ndarray:
    """rgb (N, H, W, 3) uint8 and depth (N, H, W) [m] -> (N, H, W, 4) uint16 BGR + depth [mm].

    Depth is rounded to the nearest millimetre (exact for depth = k / 1000 m);
    more than 65.535 m cannot be stored. Frames are read one at a time so a lazy
    source is never loaded twice.
    """
    n, h, w = rgb.shape[:3]
    out = np.empty((n, h, w, 4), dtype=np.uint16)
    for i in range(n):
        out[i, ..., :3] = np.asarray(rgb[i])[..., ::-1]
        mm = np.rint(mm_from_m(np.asarray(depth[i])))
        if mm.size and mm.max() > MAX_DEPTH_MM:
            reach = f"{mm.max():.0f} mm"
            raise InputError(where, f"depth of frame {i} reaches {reach}; uint16 mm holds at most {MAX_DEPTH_MM} mm")
        out[i, ..., 3] = mm
    return out


def poses_from_paper(raw: np.ndarray, where: Path) -> np.ndarray:
    """(N, 6) [t (m), rotation vector (deg)] in OpenGL camera axes -> (N, 4, 4) T_rgb_obj, OpenCV axes."""
    raw = _numeric(np.asarray(raw), where, "poses")
    if raw.ndim != 2 or raw.shape[1] != 6:
        raise InputError(where, f"poses must have shape (N, 6) as [tx, ty, tz (m), rx, ry, rz (deg)], got {raw.shape}")
    raw = raw.astype(np.float64)
    if not np.all(np.isfinite(raw)):
        i = int(np.flatnonzero(~np.isfinite(raw).all(axis=1))[0])
        raise InputError(where, f"pose {i} contains NaN or inf")
    T_glrgb_obj = pose_from_rotvec_translation(rad_from_deg(raw[:, 3:]), raw[:, :3])
    return flip_cv_gl(T_glrgb_obj)


def poses_to_paper(T_rgb_obj: np.ndarray) -> np.ndarray:
    """(N, 4, 4) T_rgb_obj in OpenCV axes -> (N, 6) [t (m), rotation vector (deg)] in OpenGL axes."""
    rotvec, t = rotvec_translation_from_pose(flip_cv_gl(np.asarray(T_rgb_obj, dtype=np.float64)))
    return np.concatenate([t, deg_from_rad(rotvec)], axis=1)


def extrinsics_from_paper(raw: np.ndarray, where: Path) -> np.ndarray:
    """(4, 4) T_event<-rgb with translation [mm] -> metres (axes unchanged: OpenCV)."""
    raw = _numeric(np.asarray(raw), where, "extrinsics")
    if raw.shape != (4, 4):
        raise InputError(where, f"extrinsics must have shape (4, 4), got {raw.shape}")
    T = raw.astype(np.float64)
    T[:3, 3] = m_from_mm(T[:3, 3])
    return check_poses(T, None, str(where), name="extrinsics")


def extrinsics_to_paper(T_event_rgb: np.ndarray) -> np.ndarray:
    """(4, 4) T_event_rgb [m] -> the paper's (4, 4) with translation [mm]."""
    T = np.array(T_event_rgb, dtype=np.float64)
    T[:3, 3] = mm_from_m(T[:3, 3])
    return T


def _prefer_exact(exact: np.ndarray, approx: np.ndarray, exact_file: Path, approx_file: Path) -> np.ndarray:
    """Use our exact copy, but only if it says the same as the paper's file."""
    if exact.shape != approx.shape:
        raise InputError(exact_file, f"shape {exact.shape} disagrees with {approx_file.name} {approx.shape}")
    diff = float(np.abs(exact - approx).max()) if exact.size else 0.0
    if diff > EXACT_COPY_ATOL:
        raise InputError(
            exact_file,
            f"disagrees with {approx_file.name} (max difference {diff:.3g}); one was edited: delete the stale one",
        )
    return exact


# --------------------------------------------------------------------------- folder


def load_paper_sequence(folder: str | os.PathLike) -> Sequence:
    """Read a paper-layout sequence folder into an in-memory ``Sequence``.

    Converts at this boundary only: BGR -> RGB, depth mm -> m, extrinsics mm ->
    m, poses (t [m], rotvec [deg], OpenGL axes) -> (4, 4) OpenCV axes. Prefers
    ``poses_T_rgb_obj.npy`` and the extrinsics in ``rgbde.json`` (exact float64
    copies we write) when present and consistent with the paper's files.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(folder, "is not a folder")
    extras = _load_extras(folder / EXTRAS_FILE)
    models = extras.get("distortion_models", {})
    rgb_camera = _with_model(_load_camera(folder / CAMERA_FILE), models.get("rgb"))
    event_camera = _with_model(_load_camera(folder / DVS_FILE), models.get("event"))

    frames_path = folder / FRAMES_FILE
    rgb, depth = frames_from_paper(load_npz_single(frames_path), frames_path)
    if rgb.shape[1:3] != (rgb_camera.height, rgb_camera.width):
        raise InputError(
            frames_path,
            f"frames are {rgb.shape[2]}x{rgb.shape[1]} but {CAMERA_FILE} says {rgb_camera.width}x{rgb_camera.height}",
        )
    n = rgb.shape[0]
    ts_path = folder / FRAME_TS_FILE
    frame_t_us = check_frame_times(as_timestamps_us(load_npz_single(ts_path), ts_path, "frame timestamps"),
                                   str(ts_path))
    if frame_t_us.shape[0] != n:
        raise InputError(ts_path, f"holds {frame_t_us.shape[0]} timestamps but {FRAMES_FILE} holds {n} frames")

    ev_path = folder / EVENTS_FILE
    events = check_event_array(events_from_paper(load_npz_single(ev_path), ev_path), event_camera, str(ev_path))

    T_event_rgb = _load_extrinsics(folder, extras)
    T_rgb_obj = _load_poses(folder, n)
    aps, aps_t_us = _load_aps(folder, event_camera)
    seq = Sequence(
        rgb=rgb,
        depth=depth,
        frame_t_us=frame_t_us,
        events=events,
        rgb_camera=rgb_camera,
        event_camera=event_camera,
        T_event_rgb=T_event_rgb,
        T_rgb_obj=T_rgb_obj,
        aps=aps,
        aps_t_us=aps_t_us,
        meta=dict(extras.get("meta", {})),
    )
    seq.validate(folder, check_events=False)  # events were checked above, naming their file
    return seq


def _load_camera(path: Path) -> CameraModel:
    return camera_from_paper(load_json(path), path)


def _load_extras(path: Path) -> dict:
    if not path.is_file():
        return {}
    extras = load_json(path)
    if extras.get("format") != EXTRAS_FORMAT:
        raise InputError(path, f"format is {extras.get('format')!r}, expected {EXTRAS_FORMAT!r}")
    version = extras.get("format_version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise InputError(path, f"format_version must be an integer, got {version!r}")
    if version > EXTRAS_VERSION:
        raise InputError(path, f"format_version {version} is newer than this rgbde reads ({EXTRAS_VERSION})")
    for key in ("meta", "distortion_models"):
        if not isinstance(extras.get(key, {}), dict):
            raise InputError(path, f"{key} must be a JSON object")
    return extras


def _load_extrinsics(folder: Path, extras: dict) -> np.ndarray:
    path = folder / EXTRINSICS_FILE
    T = extrinsics_from_paper(load_npy(path), path)
    if "T_event_rgb" in extras:
        extras_path = folder / EXTRAS_FILE
        try:
            exact = np.array(extras["T_event_rgb"], dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(extras_path, "T_event_rgb must be a 4 x 4 list of numbers") from None
        T = _prefer_exact(exact, T, extras_path, path)
    return T


def _load_poses(folder: Path, n: int) -> np.ndarray | None:
    path = folder / POSES_FILE
    exact_path = folder / EXACT_POSES_FILE
    if not path.is_file():
        if exact_path.is_file():
            raise InputError(path, f"missing while {EXACT_POSES_FILE} is present; the paper layout needs both")
        return None
    T = poses_from_paper(load_npy(path), path)
    if T.shape[0] != n:
        raise InputError(path, f"holds {T.shape[0]} poses but {FRAMES_FILE} holds {n} frames")
    T = check_poses(T, n, str(path))
    if exact_path.is_file():
        exact = load_npy(exact_path)
        if exact.dtype != np.float64:
            raise InputError(exact_path, f"must be float64, got {exact.dtype}")
        T = _prefer_exact(check_poses(exact, n, str(exact_path)), T, exact_path, path)
    return T


def _load_aps(folder: Path, camera: CameraModel) -> tuple[np.ndarray | None, np.ndarray | None]:
    path, ts_path = folder / APS_FILE, folder / APS_TS_FILE
    if not path.is_file() and not ts_path.is_file():
        return None, None
    for present, absent in ((path, ts_path), (ts_path, path)):
        if present.is_file() and not absent.is_file():
            raise InputError(absent, f"missing while {present.name} is present")
    raw = load_npz_single(path)
    if raw.ndim == 4 and raw.shape[3] == 1:
        raw = raw[..., 0]
    if raw.ndim != 3:
        raise InputError(path, f"APS frames must have shape (K, h, w), got {raw.shape}")
    if raw.shape[1:] != (camera.height, camera.width):
        size = f"{camera.width}x{camera.height}"
        raise InputError(path, f"APS frames are {raw.shape[2]}x{raw.shape[1]} but {DVS_FILE} says {size}")
    aps = _as_integers(raw, path, "APS frames", lo=0, hi=255, dtype=np.uint8)
    t = as_timestamps_us(load_npz_single(ts_path), ts_path, "APS timestamps")
    t = check_frame_times(t, str(ts_path), name="APS timestamps")
    if t.shape[0] != aps.shape[0]:
        raise InputError(ts_path, f"holds {t.shape[0]} timestamps but {APS_FILE} holds {aps.shape[0]} frames")
    return aps, t


def save_paper_sequence(seq: Sequence, folder: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write ``seq`` as a paper-layout folder, atomically; returns the folder.

    The sequence is validated first (nothing is created for an invalid one).
    Loses, by the format: depth below 1 mm (rounded, stored as uint16 mm).
    Everything else reads back exactly through ``load_paper_sequence`` thanks to
    the extra files ``poses_T_rgb_obj.npy`` and ``rgbde.json``.
    """
    folder = Path(folder)
    seq.validate("sequence")
    extras = _extras_json(seq, "sequence.meta")
    frames = frames_to_paper(seq.rgb, seq.depth, folder / FRAMES_FILE)
    with atomic_dir(folder, overwrite=overwrite) as tmp:
        _write_json(tmp / CAMERA_FILE, camera_to_paper(seq.rgb_camera))
        _write_json(tmp / DVS_FILE, camera_to_paper(seq.event_camera))
        np.save(tmp / EXTRINSICS_FILE, extrinsics_to_paper(seq.T_event_rgb))
        np.savez_compressed(tmp / EVENTS_FILE, events_to_paper(seq.event_array()))
        np.savez_compressed(tmp / FRAMES_FILE, frames)
        np.savez_compressed(tmp / FRAME_TS_FILE, np.asarray(seq.frame_t_us, dtype=np.int64))
        if seq.T_rgb_obj is not None:
            T = np.asarray(seq.T_rgb_obj, dtype=np.float64)
            np.save(tmp / POSES_FILE, poses_to_paper(T))
            np.save(tmp / EXACT_POSES_FILE, T)
        if seq.aps is not None:
            np.savez_compressed(tmp / APS_FILE, np.asarray(seq.aps[:], dtype=np.uint8))
            np.savez_compressed(tmp / APS_TS_FILE, np.asarray(seq.aps_t_us, dtype=np.int64))
        (tmp / EXTRAS_FILE).write_text(extras)
    return folder


def _extras_json(seq: Sequence, where: str) -> str:
    """rgbde.json text: meta, exact extrinsics [m], distortion model names."""
    extras = {
        "format": EXTRAS_FORMAT,
        "format_version": EXTRAS_VERSION,
        "meta": seq.meta,
        "T_event_rgb": np.asarray(seq.T_event_rgb, dtype=np.float64).tolist(),
        "distortion_models": {"rgb": seq.rgb_camera.distortion, "event": seq.event_camera.distortion},
    }
    try:
        return json.dumps(extras, indent=2, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError(where, f"meta is not JSON-serialisable: {exc}") from None


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2))
