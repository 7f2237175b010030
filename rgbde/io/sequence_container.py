"""One recorded (or simulated) RGB-D-E sequence as a typed container, and the checks its readers share.

The layouts (``rgbde.io.h5_layout``, ``rgbde.io.paper_layout``) build on this module;
``rgbde.io.sequence`` picks between them and re-exports everything here, so neither
layout imports the module that dispatches to it.

Convention: every array inside a ``Sequence`` is in rgbde's units and axes
(``docs/conventions.md``): metres, OpenCV camera axes (x right, y down, z
forward), integer microseconds for time, RGB channel order. File formats with
other conventions are converted by their reader/writer
(``rgbde.io.paper_layout``, ``rgbde.io.h5_layout``) and nowhere else.

Lazily backed data. A long sequence need not fit in memory:

* ``Sequence.events`` is whatever the producer gave: an in-memory structured
  array (``rgbde.events.EVENT_DTYPE``) or an ``EventSource`` (e.g. the HDF5
  reader's, which reads only the slice a time window needs).
  ``Sequence.event_source`` always gives an ``EventSource``;
  ``Sequence.event_array()`` always materialises a structured array;
  ``Sequence.events_between(t0, t1)`` reads one window either way.
* ``Sequence.rgb``, ``depth`` and ``aps`` are numpy arrays or any
  ``FrameSource`` (array-like: ``shape``, ``dtype``, ``len``, ``[i]`` and
  ``[i:j]`` give numpy arrays, ``np.asarray`` materialises).
  ``Sequence.frame(i)`` reads one frame either way.

A sequence backed by a file holds it open; ``close()`` it, or use it as a
context manager.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE, validate_events
from rgbde.geometry import CameraModel, validate_pose

#: Events are checked (and materialised by ``EventSource`` users) in chunks of this many.
EVENT_CHUNK = 1 << 20


# --------------------------------------------------------------------------- sources


@runtime_checkable
class EventSource(Protocol):
    """Events sorted by time, read by time window or by index range.

    ``t_range`` is the half-open span ``(t_first, t_last + 1)`` [us] of the
    events, ``(0, 0)`` when there are none, so ``window(*src.t_range)`` gives all
    events. ``window(t0, t1)`` returns the events with ``t0 <= t < t1`` as a
    structured array of ``EVENT_DTYPE`` (empty when ``t1 <= t0``);
    ``slice(i0, i1)`` returns events ``i0 .. i1 - 1``.
    """

    def __len__(self) -> int: ...

    @property
    def t_range(self) -> tuple[int, int]: ...

    def window(self, t0_us: int, t1_us: int) -> np.ndarray: ...

    def slice(self, i0: int, i1: int) -> np.ndarray: ...


@runtime_checkable
class FrameSource(Protocol):
    """Frames ``(N, ...)`` read on demand: ``src[i]`` and ``src[i:j]`` are numpy arrays."""

    @property
    def shape(self) -> tuple[int, ...]: ...

    @property
    def dtype(self) -> np.dtype: ...

    def __len__(self) -> int: ...

    def __getitem__(self, key) -> np.ndarray: ...


class InMemoryEvents:
    """``EventSource`` over a structured event array (sorted by ``t``; not copied).

    Example:
        >>> from rgbde.events import make_events
        >>> src = InMemoryEvents(make_events([1, 2], [3, 4], [10, 20], [1, -1]))
        >>> src.window(0, 15)["t"].tolist(), src.t_range
        ([10], (10, 21))
    """

    def __init__(self, events: np.ndarray):
        events = np.asarray(events)
        if events.dtype != EVENT_DTYPE:
            # Other field layouts are converted once here; Sequence.validate reports bad ones.
            events = validate_events(events, "events")
        self._events = events

    def __len__(self) -> int:
        return int(self._events.shape[0])

    @property
    def t_range(self) -> tuple[int, int]:
        if len(self) == 0:
            return (0, 0)
        return (int(self._events["t"][0]), int(self._events["t"][-1]) + 1)

    def window(self, t0_us: int, t1_us: int) -> np.ndarray:
        if t1_us <= t0_us:
            return self._events[:0].copy()
        t = self._events["t"]
        i0, i1 = np.searchsorted(t, [t0_us, t1_us], side="left")
        return self._events[i0:i1].copy()

    def slice(self, i0: int, i1: int) -> np.ndarray:
        return self._events[i0:i1].copy()


def as_event_source(events: np.ndarray | EventSource) -> EventSource:
    """An ``EventSource`` for an event array or source (a source is returned as is)."""
    if isinstance(events, np.ndarray):
        return InMemoryEvents(events)
    if isinstance(events, EventSource):
        return events
    raise InputError("events", f"expected a structured event array or an EventSource, got {type(events).__name__}")


def read_all_events(source: EventSource) -> np.ndarray:
    """Materialise an ``EventSource`` into one structured array of ``EVENT_DTYPE``."""
    n = len(source)
    out = np.empty(n, dtype=EVENT_DTYPE)
    for i0 in range(0, n, EVENT_CHUNK):
        i1 = min(n, i0 + EVENT_CHUNK)
        out[i0:i1] = source.slice(i0, i1)
    return out


# --------------------------------------------------------------------------- checks


def check_frame_times(t_us, where: str, *, name: str = "frame timestamps") -> np.ndarray:
    """Timestamps (N,) [us]: integers, strictly increasing; returns int64 (N,)."""
    t = np.asarray(t_us)
    if t.ndim != 1:
        raise InputError(where, f"{name} must have shape (N,), got {t.shape}")
    if t.dtype.kind not in "iu":
        raise InputError(where, f"{name} must be integer microseconds, got dtype {t.dtype}")
    t = t.astype(np.int64)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise InputError(where, f"{name} are not strictly increasing: entry {i} has t = {t[i]} us <= {t[i - 1]} us")
    return t


def check_poses(T, n: int | None, where: str, *, name: str = "poses") -> np.ndarray:
    """Poses (n, 4, 4) (or (4, 4) when ``n`` is None): finite, rigid; returns float64."""
    T = np.asarray(T)
    expected = (4, 4) if n is None else (n, 4, 4)
    if T.shape != expected:
        raise InputError(where, f"{name} must have shape {expected}, got {T.shape}")
    try:
        return validate_pose(T, where)
    except InputError as exc:
        raise InputError(where, f"{name}: {exc.problem}") from None


def pose_from_json(value, where: str, name: str) -> np.ndarray:
    """A rigid transform (4, 4) float64 from a JSON 4 x 4 list; ``InputError(where, ...)`` naming ``name``."""
    try:
        T = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        raise InputError(where, f"{name} must be a 4 x 4 list of numbers") from None
    if T.shape != (4, 4):
        raise InputError(where, f"{name} must be 4 x 4, got shape {T.shape}")
    try:
        return validate_pose(T, where)
    except InputError as exc:
        raise InputError(where, f"{name}: {exc.problem}") from None


def check_frames(frames, n: int, camera: CameraModel, where: str, *, name: str, channels: int | None, dtype) -> None:
    """Frames (n, H, W[, channels]) of ``dtype`` with H, W the camera's image size."""
    shape = tuple(frames.shape)
    expected = (n, camera.height, camera.width) + (() if channels is None else (channels,))
    if shape != expected:
        raise InputError(where, f"{name} must have shape {expected} (from the frame count and camera), got {shape}")
    if np.dtype(frames.dtype) != np.dtype(dtype):
        raise InputError(where, f"{name} must have dtype {np.dtype(dtype)}, got {frames.dtype}")


def check_depth_values(depth: np.ndarray, where: str) -> None:
    """Depth [m] must be finite and >= 0 (0 = missing)."""
    finite = np.isfinite(depth)
    if not finite.all():
        idx = np.argwhere(~finite)[0].tolist()
        raise InputError(where, f"depth is NaN or inf at index {idx}; use 0 for missing depth")
    if depth.size and depth.min() < 0:
        idx = np.argwhere(depth < 0)[0].tolist()
        raise InputError(where, f"depth is negative at index {idx}")


def check_event_array(events: np.ndarray, camera: CameraModel, where: str) -> np.ndarray:
    """Structured events: fields, sorted, inside the sensor, polarity in {-1, +1}."""
    events = validate_events(events, where, width=camera.width, height=camera.height)
    p = events["p"]
    bad = np.flatnonzero((p != 1) & (p != -1))
    if bad.size:
        raise InputError(where, f"event {int(bad[0])} has polarity {int(p[bad[0]])}; expected -1 or +1")
    return events


def check_event_source(source: EventSource, camera: CameraModel, where: str) -> None:
    """Scan a source chunk by chunk with the checks of ``check_event_array``."""
    n = len(source)
    prev_t = None
    for i0 in range(0, n, EVENT_CHUNK):
        i1 = min(n, i0 + EVENT_CHUNK)
        chunk = source.slice(i0, i1)
        if chunk.shape != (i1 - i0,):
            raise InputError(where, f"event source gave {chunk.shape[0]} events for index range [{i0}, {i1})")
        try:
            check_event_array(chunk, camera, where)
        except InputError as exc:
            raise InputError(where, f"{exc.problem} (event indices counted from event {i0})") from None
        if prev_t is not None and chunk.size and chunk["t"][0] < prev_t:
            t_first = int(chunk["t"][0])
            raise InputError(where, f"event timestamps are not sorted: event {i0} has t = {t_first} us < {prev_t} us")
        if chunk.size:
            prev_t = int(chunk["t"][-1])
    t0, t1 = source.t_range
    if n and (prev_t is None or t1 != prev_t + 1):
        raise InputError(where, f"event source's t_range {(t0, t1)} disagrees with its last event t = {prev_t} us")


def check_camera(camera, where: str, name: str) -> None:
    if not isinstance(camera, CameraModel):
        raise InputError(where, f"{name} must be a CameraModel, got {type(camera).__name__}")


# --------------------------------------------------------------------------- sequence


@dataclass(eq=False)
class Sequence:
    """An RGB-D-E sequence: frames, events, calibration and ground truth.

    Attributes:
        rgb: (N, H, W, 3) uint8, RGB order; numpy array or ``FrameSource``.
        depth: (N, H, W) float32 [m], registered to the RGB camera, 0 = missing;
            numpy array or ``FrameSource``.
        frame_t_us: (N,) int64 [us], strictly increasing, in the event clock.
        events: structured array of ``EVENT_DTYPE`` (x, y [px], t [us], p in
            {-1, +1}, sorted by t) or an ``EventSource``.
        rgb_camera: intrinsics of the RGB camera (image size W x H).
        event_camera: intrinsics of the event camera (sensor size).
        T_event_rgb: (4, 4) float64, maps points from the RGB camera frame to the
            event camera frame [m], OpenCV axes.
        T_rgb_obj: (N, 4, 4) float64 ground-truth object poses in the RGB camera
            frame [m], OpenCV axes; ``None`` when unknown.
        aps: (K, h, w) uint8 grey frames of the event camera (h, w = its sensor
            size), or ``None``.
        aps_t_us: (K,) int64 [us] timestamps of ``aps``, or ``None``.
        meta: free-form JSON-serialisable dict (object name, sync offset, seed, ...).
    """

    rgb: Any
    depth: Any
    frame_t_us: np.ndarray
    events: Any
    rgb_camera: CameraModel
    event_camera: CameraModel
    T_event_rgb: np.ndarray
    T_rgb_obj: np.ndarray | None = None
    aps: Any = None
    aps_t_us: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ views

    @property
    def num_frames(self) -> int:
        return int(np.asarray(self.frame_t_us).shape[0])

    @property
    def event_source(self) -> EventSource:
        """The events as an ``EventSource`` (an in-memory array is wrapped, not copied)."""
        return as_event_source(self.events)

    @property
    def num_events(self) -> int:
        return len(self.event_source)

    def event_array(self) -> np.ndarray:
        """All events as one structured array of ``EVENT_DTYPE`` (a copy)."""
        if isinstance(self.events, np.ndarray):
            return np.array(self.events, dtype=EVENT_DTYPE)
        return read_all_events(self.event_source)

    def events_between(self, t0_us: int, t1_us: int) -> np.ndarray:
        """Events with ``t0_us <= t < t1_us`` (a copy), found by binary search."""
        return self.event_source.window(int(t0_us), int(t1_us))

    def frame(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Frame ``i`` as (rgb (H, W, 3) uint8, depth (H, W) float32 [m])."""
        return np.asarray(self.rgb[i]), np.asarray(self.depth[i])

    def in_memory(self) -> "Sequence":
        """A copy with every frame and event read into numpy arrays."""
        return dataclasses.replace(
            self,
            rgb=np.array(self.rgb[:]),
            depth=np.array(self.depth[:]),
            frame_t_us=np.array(self.frame_t_us),
            events=self.event_array(),
            T_event_rgb=np.array(self.T_event_rgb),
            T_rgb_obj=None if self.T_rgb_obj is None else np.array(self.T_rgb_obj),
            aps=None if self.aps is None else np.array(self.aps[:]),
            aps_t_us=None if self.aps_t_us is None else np.array(self.aps_t_us),
            meta=dict(self.meta),
        )

    # ------------------------------------------------------------------ checks

    def validate(self, where: str | os.PathLike = "sequence", *, check_events: bool = True) -> None:
        """Check shapes, dtypes and consistency; raise ``InputError(where, problem)``.

        Checks: cameras are ``CameraModel``; frame timestamps strictly increasing;
        rgb / depth / poses have one entry per frame and the RGB camera's size;
        depth finite and >= 0 (for in-memory depth); extrinsics and poses finite
        and rigid; APS frames and timestamps agree and match the event sensor;
        events sorted, inside the event sensor, polarity in {-1, +1}
        (``check_events=False`` skips the event scan, e.g. for huge lazy files).
        """
        where = str(where)
        check_camera(self.rgb_camera, where, "rgb_camera")
        check_camera(self.event_camera, where, "event_camera")
        t = check_frame_times(self.frame_t_us, where)
        n = t.shape[0]
        if n == 0:
            raise InputError(where, "a sequence needs at least one frame")
        check_frames(self.rgb, n, self.rgb_camera, where, name="rgb", channels=3, dtype=np.uint8)
        check_frames(self.depth, n, self.rgb_camera, where, name="depth", channels=None, dtype=np.float32)
        if isinstance(self.depth, np.ndarray):
            check_depth_values(self.depth, where)
        check_poses(self.T_event_rgb, None, where, name="T_event_rgb")
        if self.T_rgb_obj is not None:
            check_poses(self.T_rgb_obj, n, where, name="T_rgb_obj")
        self._validate_aps(where)
        if check_events:
            if isinstance(self.events, np.ndarray):
                check_event_array(self.events, self.event_camera, where)
            else:
                check_event_source(self.event_source, self.event_camera, where)
        if not isinstance(self.meta, dict):
            raise InputError(where, f"meta must be a dict, got {type(self.meta).__name__}")

    def _validate_aps(self, where: str) -> None:
        if (self.aps is None) != (self.aps_t_us is None):
            raise InputError(where, "aps and aps_t_us must be given together")
        if self.aps is None:
            return
        t = check_frame_times(self.aps_t_us, where, name="APS timestamps")
        check_frames(self.aps, t.shape[0], self.event_camera, where, name="aps", channels=None, dtype=np.uint8)

    # ------------------------------------------------------------------ lifetime

    def close(self) -> None:
        """Release files held by lazy frame/event sources (no-op for arrays); a later read reopens them."""
        for part in (self.rgb, self.depth, self.events, self.aps):
            close = getattr(part, "close", None)
            if callable(close) and not isinstance(part, np.ndarray):
                close()

    def __enter__(self) -> "Sequence":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
