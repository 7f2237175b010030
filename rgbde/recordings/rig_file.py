"""The rig file of ``rgbde convert``: cameras, extrinsics, depth correction and sync of an RGB-D-E rig.

JSON, SI units, the layout of the rig file that ``rgbde calibrate`` writes (so
its output feeds ``rgbde convert`` as is), plus two optional sections::

    {
      "reference": "depth",                 # the frame every T_cam_ref maps into
      "cameras": {
        "event": {"camera": {...}, "T_cam_ref": [[4 x 4]]},   # required
        "rgb":   {"camera": {...}, "T_cam_ref": [[4 x 4]]},   # optional
        "depth": {"camera": {...}, "T_cam_ref": [[4 x 4]]}    # optional
      },
      "depth_correction": {"coeffs_ascending_m": [...], "z_range_m": [lo, hi]},   # optional
      "sync": {"fps": 30, "delta_frames": 7, "event_t0_us": 0}                    # optional
    }

* A camera entry is ``{"camera": CameraModel.to_dict()}`` or the calibration's
  ``{fx, fy, cx, cy, width, height, dist, model}`` (``rgbde.calib.io.camera_from_json``).
* ``T_cam_ref`` maps points of the reference frame into the camera [m], OpenCV
  axes (``docs/conventions.md``); the reference camera needs no entry (identity).
* A camera left out comes from the recording's factory calibration: the colour
  and depth cameras for its modes and ``T_rgb_depth``. So the smallest rig file
  is the event camera and ``T_cam_ref`` with ``reference`` ``rgb`` (or
  ``depth``, then the factory ``T_rgb_depth`` links it to the colour camera).
* ``depth_correction`` (``rgbde.calib.DepthCorrection.to_dict()``) is applied
  to every depth map, in the depth camera, before registration.
* ``sync`` pairs the clocks (``docs/recordings.md``). The paper's rule (section
  3.3): the Kinect emits a sync pulse per frame, the DAVIS starts at the first
  pulse, RGB-D frame i pairs with the event window after pulse ``i + delta``,
  ``delta = floor(t0 * fps)`` with ``t0`` the first frame's device timestamp.
  Keys: ``fps`` (default: the recording's), ``delta_frames`` (default: computed
  by ``rgbde.calib.sync.paper_offset``), ``event_t0_us`` (the DAVIS time of
  pulse 0; default: the pulses' times from the event file's external triggers,
  else its first event). Or give ``{"offset_us": N}``: event time =
  Kinect device time + N; with the clock drift that ``rgbde calibrate sync
  --imu`` measures, ``{"offset_us": N, "drift_ppm": D, "ref_device_us": R}``:
  event time = device time + N + D * 1e-6 * (device time - R) (``drift_ppm``
  0 and ``ref_device_us`` 0 when left out, so older rig files read as before).

A top-level ``T_event_rgb`` / ``T_rgb_depth`` / ``T_event_depth`` (which the
calibration also writes) must agree with the cameras' ``T_cam_ref`` to 1e-6.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import ratio_from_ppm
from rgbde.geometry import CameraModel, compose, invert, validate_pose
from rgbde.io.atomic import atomic_write_path, check_can_write_file
from rgbde.io.json_object import load_json_object
from rgbde.io.sequence import pose_from_json

CAMERA_NAMES = ("rgb", "depth", "event")
AGREE_ATOL = 1e-6
SYNC_KEYS_PAPER = ("fps", "delta_frames", "event_t0_us")
SYNC_KEYS_OFFSET = ("offset_us", "drift_ppm", "ref_device_us")
#: Largest clock drift a rig file may give [ppm] (crystal oscillators drift tens of ppm; 1e4 is a typo).
MAX_DRIFT_PPM = 10_000.0


@dataclass(frozen=True)
class SyncSpec:
    """How event time relates to Kinect device time (see the module docstring)."""

    offset_us: int | None = None  # event time = device time + offset_us (+ the drift term)
    fps: float | None = None
    delta_frames: int | None = None
    event_t0_us: int | None = None
    drift_ppm: float | None = None  # with offset_us: the event clock runs drift_ppm fast against the device's
    ref_device_us: int | None = None  # with drift_ppm: the device time where the offset holds

    def event_time_us(self, device_t_us):
        """Device time(s) [us] -> event-clock time(s) [us] (int64), by ``offset_us`` and the drift.

        Example:
            >>> SyncSpec(offset_us=1_000, drift_ppm=50.0, ref_device_us=0).event_time_us([0, 10_000_000])
            array([    1000, 10001500])
        """
        if self.offset_us is None:
            raise InputError("sync", "has no offset_us: the paper's rule pairs the clocks (rgbde.recordings.convert)")
        d = np.asarray(device_t_us, dtype=np.int64)
        rel = (d - (self.ref_device_us or 0)).astype(np.float64)
        return d + self.offset_us + np.rint(ratio_from_ppm(self.drift_ppm or 0.0) * rel).astype(np.int64)

    def to_dict(self) -> dict:
        if self.offset_us is not None:
            out = {"offset_us": self.offset_us}
            if self.drift_ppm is not None:
                out.update(drift_ppm=self.drift_ppm, ref_device_us=self.ref_device_us or 0)
            return out
        return {k: getattr(self, k) for k in SYNC_KEYS_PAPER if getattr(self, k) is not None}


@dataclass(frozen=True)
class RigFile:
    """A parsed rig file; cameras and transforms it does not give are None (see ``resolve``)."""

    source: str
    reference: str
    cameras: dict  # name -> CameraModel
    T_cam_ref: dict  # name -> (4, 4)
    depth_correction: object | None = None  # rgbde.calib.DepthCorrection
    sync: SyncSpec = field(default_factory=SyncSpec)

    def T(self, a: str, b: str) -> np.ndarray | None:
        """``T_a_b`` when both frames are known to the file, else None."""
        Ta, Tb = self._T_ref(a), self._T_ref(b)
        if Ta is None or Tb is None:
            return None
        return compose(Ta, invert(Tb))

    def _T_ref(self, name: str) -> np.ndarray | None:
        if name == self.reference:
            return np.eye(4)
        return self.T_cam_ref.get(name)

    def resolve(self, recording=None) -> "ResolvedRig":
        """All cameras and transforms, the missing ones from ``recording``'s factory calibration."""
        rgb_cam = self.cameras.get("rgb")
        depth_cam = self.cameras.get("depth")
        T_rgb_depth = self.T("rgb", "depth")
        T_event_rgb = self.T("event", "rgb")
        need_factory = rgb_cam is None or depth_cam is None or T_rgb_depth is None
        if need_factory and recording is None:
            raise InputError(self.source, "gives no rgb/depth camera or T_rgb_depth and no recording to take them from")
        if rgb_cam is None:
            rgb_cam = recording.rgb_camera
        if depth_cam is None:
            depth_cam = recording.depth_camera
        if T_rgb_depth is None:
            T_rgb_depth = recording.T_rgb_depth
        if T_event_rgb is None:
            T_event_depth = self.T("event", "depth")
            if T_event_depth is None:  # cannot happen: event is in cameras and the reference is rgb or depth
                raise InputError(self.source, "cannot relate the event camera to the colour camera")
            T_event_rgb = compose(T_event_depth, invert(T_rgb_depth))
        return ResolvedRig(rgb_cam, depth_cam, self.cameras["event"], T_rgb_depth, T_event_rgb,
                           self.depth_correction, self.sync, self.source)


@dataclass(frozen=True)
class ResolvedRig:
    """Everything ``rgbde convert`` needs: cameras, extrinsics [m], depth correction, sync."""

    rgb_camera: CameraModel
    depth_camera: CameraModel
    event_camera: CameraModel
    T_rgb_depth: np.ndarray
    T_event_rgb: np.ndarray
    depth_correction: object | None
    sync: SyncSpec
    source: str


def _integer(value, where: str, name: str) -> int:
    """A whole number of the sync section, within int64 (it becomes microseconds or a frame count)."""
    if (isinstance(value, bool) or not isinstance(value, (int, float))
            or (isinstance(value, float) and not math.isfinite(value)) or value != int(value)):
        raise InputError(where, f"sync.{name} must be a whole number, got {value!r}")
    if not -(2**63) <= int(value) < 2**63:
        raise InputError(where, f"sync.{name} = {value!r} is beyond the range of int64")
    return int(value)


def parse_sync(d, where: str) -> SyncSpec:
    if d is None:
        return SyncSpec()
    if not isinstance(d, dict):
        raise InputError(where, f"sync must be an object, got {type(d).__name__}")
    unknown = set(d) - set(SYNC_KEYS_PAPER) - set(SYNC_KEYS_OFFSET)
    if unknown:
        raise InputError(where, f"sync has unknown keys {sorted(unknown)}; "
                                f"expected {list(SYNC_KEYS_OFFSET)}, or {list(SYNC_KEYS_PAPER)}")
    if "offset_us" in d:
        if set(d) & set(SYNC_KEYS_PAPER):
            raise InputError(where, "sync: give either offset_us alone (with drift_ppm and ref_device_us where "
                                    "calibrated) or the paper's fps / delta_frames / event_t0_us")
        drift = d.get("drift_ppm")
        if drift is not None and (isinstance(drift, bool) or not isinstance(drift, (int, float))
                                  or not abs(drift) <= MAX_DRIFT_PPM):
            raise InputError(where, f"sync.drift_ppm must be a number within +-{MAX_DRIFT_PPM:g} [ppm], got {drift!r}")
        ref = d.get("ref_device_us")
        return SyncSpec(offset_us=_integer(d["offset_us"], where, "offset_us"),
                        drift_ppm=None if drift is None else float(drift),
                        ref_device_us=None if ref is None else _integer(ref, where, "ref_device_us"))
    if set(d) & {"drift_ppm", "ref_device_us"}:
        raise InputError(where, "sync.drift_ppm and sync.ref_device_us need sync.offset_us")
    fps = d.get("fps")
    if fps is not None:
        if isinstance(fps, bool) or not isinstance(fps, (int, float)) or not (0 < fps < math.inf):
            raise InputError(where, f"sync.fps must be a positive number [Hz], got {fps!r}")
        fps = float(fps)
    delta = d.get("delta_frames")
    if delta is not None:
        delta = _integer(delta, where, "delta_frames")
        if delta < 0:
            raise InputError(where, f"sync.delta_frames must be >= 0, got {delta}")
    t0 = d.get("event_t0_us")
    return SyncSpec(fps=fps, delta_frames=delta, event_t0_us=None if t0 is None else _integer(t0, where, "event_t0_us"))


def parse_rig(data: dict, *, source: str = "rig") -> RigFile:
    """A ``RigFile`` from the parsed JSON object (see the module docstring)."""
    from rgbde.calib.io import rig_cameras

    if not isinstance(data, dict):
        raise InputError(source, "expected a JSON object")
    reference = data.get("reference")
    if reference not in ("rgb", "depth"):
        raise InputError(source, f"reference must be 'rgb' or 'depth' (the frame of every T_cam_ref), "
                                 f"got {reference!r}")
    cams = data.get("cameras")
    if not isinstance(cams, dict) or "event" not in cams:
        raise InputError(source, "needs cameras.event (the event camera and its T_cam_ref)")
    cameras, T_cam_ref = rig_cameras(data, source, names=CAMERA_NAMES)
    correction = None
    if data.get("depth_correction") is not None:
        from rgbde.calib.depth_correction import DepthCorrection

        correction = DepthCorrection.from_dict(data["depth_correction"], where=f"{source}: depth_correction")
    rig = RigFile(source, reference, cameras, T_cam_ref, correction, parse_sync(data.get("sync"), source))
    for key in ("T_event_rgb", "T_rgb_depth", "T_event_depth"):
        if key in data:
            given = pose_from_json(data[key], source, key)
            a, b = key[2:].split("_")
            derived = rig.T(a, b)
            if derived is not None and np.abs(derived - given).max() > AGREE_ATOL:
                raise InputError(source, f"{key} disagrees with the cameras' T_cam_ref "
                                         f"(max difference {np.abs(derived - given).max():.3g}); fix one of them")
    return rig


def load_sync_file(path: str | os.PathLike) -> SyncSpec:
    """The clock sync of a JSON file: ``rgbde calibrate sync --imu``'s output (its ``rig_sync``), a rig file (its
    ``sync``), or a bare sync object (``{"offset_us": ..., "drift_ppm": ..., "ref_device_us": ...}``)."""
    path = Path(path)
    d = load_json_object(path)
    for key in ("rig_sync", "sync"):
        if key in d:
            return parse_sync(d[key], str(path))
    return parse_sync(d, str(path))


def with_sync(rig: RigFile, sync: SyncSpec) -> RigFile:
    """``rig`` with its sync section replaced by ``sync``."""
    from dataclasses import replace

    return replace(rig, sync=sync)


def load_rig_file(path: str | os.PathLike) -> RigFile:
    """Read a rig JSON file; every problem is an ``InputError`` naming it."""
    path = Path(path)
    return parse_rig(load_json_object(path), source=str(path))


def rig_dict(*, event_camera: CameraModel, T_event_rgb: np.ndarray, rgb_camera: CameraModel | None = None,
             depth_camera: CameraModel | None = None, T_rgb_depth: np.ndarray | None = None,
             depth_correction=None, sync: SyncSpec | dict | None = None) -> dict:
    """The rig file's JSON object, with ``rgb`` as the reference."""
    T_er = validate_pose(np.asarray(T_event_rgb, dtype=np.float64), "T_event_rgb")
    cams = {"event": {"camera": event_camera.to_dict(), "T_cam_ref": T_er.tolist()}}
    if rgb_camera is not None:
        cams["rgb"] = {"camera": rgb_camera.to_dict(), "T_cam_ref": np.eye(4).tolist()}
    if depth_camera is not None or T_rgb_depth is not None:
        if depth_camera is None or T_rgb_depth is None:
            raise InputError("rig", "give depth_camera and T_rgb_depth together")
        T_dr = invert(validate_pose(np.asarray(T_rgb_depth, dtype=np.float64), "T_rgb_depth"))
        cams["depth"] = {"camera": depth_camera.to_dict(), "T_cam_ref": T_dr.tolist()}
    d = {"format": "rgbde.rig", "reference": "rgb", "cameras": cams}
    if depth_correction is not None:
        d["depth_correction"] = depth_correction.to_dict()
    if sync is not None:
        d["sync"] = sync.to_dict() if isinstance(sync, SyncSpec) else dict(sync)
    parse_rig(d, source="rig")  # what we write, we read
    return d


def save_rig_file(path: str | os.PathLike, *, overwrite: bool = False, **parts) -> Path:
    """Write a rig file (``rig_dict``'s keywords), atomically."""
    path = Path(path)
    text = json.dumps(rig_dict(**parts), indent=2)
    check_can_write_file(path, overwrite=overwrite)
    with atomic_write_path(path) as tmp:
        tmp.write_text(text + "\n")
    return path


__all__ = ["ResolvedRig", "RigFile", "SyncSpec", "load_rig_file", "load_sync_file", "parse_rig", "parse_sync",
           "rig_dict", "save_rig_file", "with_sync"]
