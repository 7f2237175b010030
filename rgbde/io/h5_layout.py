"""rgbde's own HDF5 layout for long sequences, read lazily and written by streaming.

Layout (``format = "rgbde.sequence"``, ``format_version = 1``; see
``docs/dataset_layouts.md``)::

    /                      attrs: format, format_version, rgb_camera, event_camera,
                           T_event_rgb, meta (JSON strings; floats round-trip exactly)
    /frames/rgb            (N, H, W, 3) uint8, RGB, one chunk per frame, compressed
    /frames/depth          (N, H, W) float32 [m], 0 = missing, one chunk per frame
    /frames/t_us           (N,) int64 [us]
    /poses/T_rgb_obj       (N, 4, 4) float64, OpenCV axes [m]      (absent if unknown)
    /aps/frames, /aps/t_us (K, h, w) uint8, (K,) int64 [us]         (absent if none)
    /events/x, y, t, p     (M,) uint16, uint16, int64 [us], int8 in {-1, +1}
    /events/ms_to_idx      (L,) int64; attr t_offset_us

``ms_to_idx[m]`` is the index of the first event with ``t >= t_offset_us + 1000 m``
(as in DSEC); ``t_offset_us`` is the first event's time and the last entry is
``M``. A time window therefore narrows to about one millisecond of events by a
table look-up, and a binary search inside that millisecond finds its exact
bounds: reading a window reads only its own events.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import h5py
import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.geometry import CameraModel, validate_pose
from rgbde.geometry.conventions import US_PER_MS
from rgbde.io.h5_file import (
    H5_READ_ERRORS,
    AtomicH5Writer,
    check_dataset,
    first_index_at,
    ms_to_idx_entries,
    open_h5,
    read_int,
    read_text,
    short_text,
)
from rgbde.io.sequence_container import (
    EVENT_CHUNK,
    Sequence,
    check_camera,
    check_depth_values,
    check_event_array,
    pose_from_json,
)

FORMAT = "rgbde.sequence"
FORMAT_VERSION = 1
EVENT_FIELDS = ("x", "y", "t", "p")
COMPRESSIONS = ("gzip", "lzf", None)

#: Events per HDF5 chunk (x: 64 KiB, t: 256 KiB uncompressed): about one 33 ms
#: window of a busy scene, and small enough for HDF5's 1 MiB chunk cache. The
#: writer buffers packets into whole chunks so no compressed chunk is rewritten.
H5_EVENT_CHUNK = 1 << 15


# --------------------------------------------------------------------------- lazy reading


class H5Handle:
    """A read-only HDF5 file opened on first use, reopened in a forked worker.

    Pickling keeps only the path, so lazy sources can go to DataLoader workers.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._file: h5py.File | None = None
        self._pid: int | None = None
        self._datasets: dict[str, h5py.Dataset] = {}

    def get(self) -> h5py.File:
        if self._file is None or self._pid != os.getpid() or not self._file.id.valid:
            self._file = open_h5(self.path)
            self._pid = os.getpid()
            self._datasets = {}
        return self._file

    def dataset(self, name: str) -> h5py.Dataset:
        """An open dataset, kept open: HDF5's chunk cache lives as long as the
        dataset, so consecutive windows do not decompress the same chunk again."""
        f = self.get()
        ds = self._datasets.get(name)
        if ds is None:
            try:
                ds = self._datasets[name] = f[name]
            except KeyError as exc:
                raise InputError(self.path, f"is damaged: cannot open /{name} ({exc})") from None
        return ds

    def read(self, name: str, key) -> np.ndarray:
        """``dataset(name)[key]`` as an array; a damaged chunk is an ``InputError`` naming the file."""
        try:
            return np.asarray(self.dataset(name)[key])
        except H5_READ_ERRORS as exc:
            raise InputError(self.path, f"is damaged: cannot read /{name.lstrip('/')} ({exc})") from None

    def close(self) -> None:
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None
        self._datasets = {}

    def __getstate__(self) -> dict:
        return {"path": self.path}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["path"])


class H5Frames:
    """``FrameSource`` over one frame dataset: ``src[i]``, ``src[i:j]``, ``np.asarray(src)``."""

    def __init__(self, handle: H5Handle, name: str):
        self._handle = handle
        self._name = name
        ds = handle.get()[name]
        self._shape = tuple(ds.shape)
        self._dtype = ds.dtype

    @property
    def shape(self) -> tuple[int, ...]:
        return self._shape

    @property
    def dtype(self) -> np.dtype:
        return self._dtype

    @property
    def ndim(self) -> int:
        return len(self._shape)

    def __len__(self) -> int:
        return self._shape[0]

    def __getitem__(self, key) -> np.ndarray:
        if isinstance(key, (int, np.integer)):
            key = int(key)
            if not -len(self) <= key < len(self):
                raise IndexError(f"frame {key} out of range for {len(self)} frames")
            key %= len(self)
        return self._handle.read(self._name, key)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        a = self[:]
        return a if dtype is None else a.astype(dtype)

    def close(self) -> None:
        self._handle.close()


class H5EventSource:
    """``EventSource`` reading only the events a window or index range needs."""

    def __init__(self, handle: H5Handle):
        self._handle = handle
        f = handle.get()
        where = handle.path
        g = _group(f, "events", where)
        lengths = {name: _dataset(g, name, where).shape for name in EVENT_FIELDS}
        if len(set(lengths.values())) != 1 or len(lengths["t"]) != 1:
            raise InputError(where, f"/events/x, y, t, p must be 1-D of one length, got {lengths}")
        for name in EVENT_FIELDS:
            check_dataset(g[name], where, kinds="iu", ndim=1)
        self._n = int(lengths["t"][0])
        idx_ds = check_dataset(_dataset(g, "ms_to_idx", where), where, kinds="iu", ndim=1)
        self._ms_to_idx = np.asarray(idx_ds[...]).astype(np.int64)
        self._t_offset = read_int(g.attrs.get("t_offset_us", 0), where, "/events attribute t_offset_us")
        idx = self._ms_to_idx
        if idx.ndim != 1 or idx.size == 0 or idx[0] != 0 or idx[-1] != self._n or np.any(np.diff(idx) < 0):
            raise InputError(where, f"/events/ms_to_idx is corrupt (must rise from 0 to {self._n})")
        t = g["t"]
        self._t_range = (int(t[0]), int(t[-1]) + 1) if self._n else (0, 0)

    def __len__(self) -> int:
        return self._n

    @property
    def t_range(self) -> tuple[int, int]:
        return self._t_range

    def _read_t(self, i0: int, i1: int) -> np.ndarray:
        return self._handle.read("events/t", slice(i0, i1))

    def window(self, t0_us: int, t1_us: int) -> np.ndarray:
        if t1_us <= t0_us:
            return np.zeros(0, dtype=EVENT_DTYPE)
        i0 = first_index_at(t0_us, self._ms_to_idx, self._t_offset, self._read_t)
        i1 = first_index_at(t1_us, self._ms_to_idx, self._t_offset, self._read_t)
        return self.slice(i0, i1)

    def slice(self, i0: int, i1: int) -> np.ndarray:
        i0, i1 = max(0, int(i0)), min(self._n, int(i1))
        out = np.empty(max(0, i1 - i0), dtype=EVENT_DTYPE)
        if out.size:
            for name in EVENT_FIELDS:
                out[name] = self._handle.read(f"events/{name}", slice(i0, i1))
        return out

    def close(self) -> None:
        self._handle.close()


def _group(f, name: str, where: Path):
    if name not in f or not isinstance(f[name], h5py.Group):
        raise InputError(where, f"lacks group /{name}")
    return f[name]


def _dataset(g, name: str, where: Path) -> h5py.Dataset:
    if name not in g or not isinstance(g[name], h5py.Dataset):
        raise InputError(where, f"lacks dataset {g.name.rstrip('/')}/{name}")
    return g[name]


def _json_attr(f, name: str, where: Path):
    if name not in f.attrs:
        raise InputError(where, f"lacks attribute {name!r}")
    try:
        return json.loads(f.attrs[name])
    except (TypeError, RecursionError, json.JSONDecodeError) as exc:
        raise InputError(where, f"attribute {name!r} is not valid JSON: {exc}") from None


def _camera_attr(f, name: str, where: Path) -> CameraModel:
    """A camera from its JSON attribute; any malformed value is an ``InputError`` naming the file."""
    d = _json_attr(f, name, where)
    if not isinstance(d, dict):
        raise InputError(where, f"attribute {name!r} must be a JSON object (a camera), got {type(d).__name__}")
    try:
        return CameraModel.from_dict(d, where=f"{where} ({name})")
    except InputError as exc:
        raise InputError(exc.where, exc.problem) from None
    except (TypeError, ValueError, OverflowError) as exc:  # a value of the wrong kind
        raise InputError(where, f"attribute {name!r} is not a camera description ({exc})") from None


def _check_format(f, where: Path) -> None:
    fmt = read_text(f.attrs.get("format"))
    if fmt != FORMAT:
        raise InputError(where, f"is not an rgbde sequence file (format attribute {short_text(f.attrs.get('format'))}, "
                                f"expected {FORMAT!r})")
    version = read_int(f.attrs.get("format_version", 0), where, "attribute format_version")
    if version > FORMAT_VERSION:
        raise InputError(where, f"format_version {version} is newer than this rgbde reads ({FORMAT_VERSION})")


def load_h5_sequence(path: str | os.PathLike, *, lazy: bool = True, check_events: bool = True) -> Sequence:
    """Read an rgbde ``.h5`` sequence.

    With ``lazy`` the frames are ``H5Frames`` and the events an
    ``H5EventSource``; the file stays open until ``seq.close()``. Timestamps,
    poses, cameras and APS frames are always read into memory.
    """
    path = Path(path)
    handle = H5Handle(path)
    try:
        f = handle.get()
        _check_format(f, path)
        frames = _group(f, "frames", path)
        # kinds and ranks first (nothing is read before); Sequence.validate checks the sizes
        rgb = H5Frames(handle, check_dataset(_dataset(frames, "rgb", path), path, kinds="u", ndim=4).name)
        depth = H5Frames(handle, check_dataset(_dataset(frames, "depth", path), path, kinds="f", ndim=3).name)
        frame_t_us = check_dataset(_dataset(frames, "t_us", path), path, kinds="iu", ndim=1)[...]
        T_rgb_obj = None
        if "poses" in f:
            poses = check_dataset(_dataset(_group(f, "poses", path), "T_rgb_obj", path), path, kinds="f", ndim=3)
            T_rgb_obj = np.asarray(poses[...])
        aps = aps_t_us = None
        if "aps" in f:
            g = _group(f, "aps", path)
            aps = check_dataset(_dataset(g, "frames", path), path, kinds="u", ndim=3)[...]
            aps_t_us = check_dataset(_dataset(g, "t_us", path), path, kinds="iu", ndim=1)[...]
        events = H5EventSource(handle)
        rgb_camera = _camera_attr(f, "rgb_camera", path)
        event_camera = _camera_attr(f, "event_camera", path)
        seq = Sequence(
            rgb=rgb,
            depth=depth,
            frame_t_us=np.asarray(frame_t_us),
            events=events,
            rgb_camera=rgb_camera,
            event_camera=event_camera,
            T_event_rgb=pose_from_json(_json_attr(f, "T_event_rgb", path), str(path), "attribute T_event_rgb"),
            T_rgb_obj=T_rgb_obj,
            aps=aps,
            aps_t_us=aps_t_us,
            meta=_json_attr(f, "meta", path),
        )
        if not lazy:
            seq.validate(path, check_events=False)  # shapes, kinds and meta before everything is read
            seq = seq.in_memory()
            handle.close()
        seq.validate(path, check_events=check_events)
        return seq
    except H5_READ_ERRORS as exc:
        handle.close()
        raise InputError(path, f"is damaged: HDF5 could not read it ({exc})") from None
    except BaseException:
        handle.close()
        raise


# --------------------------------------------------------------------------- writing



class H5SequenceWriter(AtomicH5Writer):
    """Write an rgbde ``.h5`` sequence frame by frame and packet by packet.

    Everything goes to a temporary sibling file ``.<name>.tmp-<pid>``; ``close()``
    writes the event index and attributes and renames it over ``path``.
    ``abort()`` (or an exception inside ``with``) deletes it, leaving any
    existing ``path`` untouched. Every item is checked before it is written, so
    a rejected item (``InputError``) leaves the writer usable.

    Example:
        >>> from rgbde.events import make_events
        >>> from rgbde.rig import default_rig
        >>> rig = default_rig()
        >>> cam = rig.rgb_camera.scaled(0.125)  # 160 x 90
        >>> rgb, depth = np.zeros((90, 160, 3), np.uint8), np.ones((90, 160), np.float32)
        >>> with H5SequenceWriter("seq.h5", rgb_camera=cam, event_camera=rig.event_camera,
        ...                       T_event_rgb=rig.T_event_rgb, overwrite=True) as w:
        ...     for t_us in (0, 33_333):
        ...         w.add_frame(rgb, depth, t_us, np.eye(4))
        ...     w.add_events(make_events([1, 2], [3, 4], [100, 20_000], [1, -1]))  # packets in time order
        >>> with load_h5_sequence("seq.h5") as seq:
        ...     seq.num_frames, len(seq.event_array())
        (2, 2)
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        rgb_camera: CameraModel,
        event_camera: CameraModel,
        T_event_rgb: np.ndarray,
        meta: dict | None = None,
        compression: str | None = "gzip",
        overwrite: bool = False,
    ):
        self.path = Path(path)
        check_camera(rgb_camera, "rgb_camera", "rgb_camera")
        check_camera(event_camera, "event_camera", "event_camera")
        if compression not in COMPRESSIONS:
            raise InputError("compression", f"unknown compression {compression!r}; expected one of {COMPRESSIONS}")
        T = np.asarray(T_event_rgb, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError("T_event_rgb", f"must have shape (4, 4), got {T.shape}")
        self._T_event_rgb = validate_pose(T, "T_event_rgb").copy()
        self._meta_json = _meta_json(meta or {})
        self.rgb_camera, self.event_camera = rgb_camera, event_camera
        self._compression = compression
        self._start(self.path, overwrite=overwrite)
        self._n_frames = 0
        self._last_frame_t: int | None = None
        self._with_poses: bool | None = None
        self._n_aps = 0
        self._last_aps_t: int | None = None
        self._n_events = 0  # written + buffered
        self._buffer: list[np.ndarray] = []
        self._n_buffered = 0
        self._last_event_t: int | None = None
        self._t_offset: int | None = None
        self._next_ms = 0
        self._ms_parts: list[np.ndarray] = []
        try:
            self._create_datasets()
        except BaseException:
            self.abort()
            raise

    # ------------------------------------------------------------------ setup

    def _opts(self, chunks, *, shuffle: bool = False) -> dict:
        opts = {"chunks": chunks, "compression": self._compression}
        if self._compression is not None and shuffle:
            opts["shuffle"] = True
        return opts

    def _create_datasets(self) -> None:
        h, w = self.rgb_camera.height, self.rgb_camera.width
        fr = self._file.create_group("frames")
        fr.create_dataset("rgb", (0, h, w, 3), np.uint8, maxshape=(None, h, w, 3), **self._opts((1, h, w, 3)))
        fr.create_dataset("depth", (0, h, w), np.float32, maxshape=(None, h, w), **self._opts((1, h, w), shuffle=True))
        fr.create_dataset("t_us", (0,), np.int64, maxshape=(None,), chunks=(4096,))
        ev = self._file.create_group("events")
        for name in EVENT_FIELDS:
            opts = self._opts((H5_EVENT_CHUNK,), shuffle=True)
            ev.create_dataset(name, (0,), EVENT_DTYPE[name], maxshape=(None,), **opts)

    # ------------------------------------------------------------------ items

    def add_frame(self, rgb: np.ndarray, depth: np.ndarray, t_us: int, T_rgb_obj: np.ndarray | None = None) -> None:
        """Append one frame: rgb (H, W, 3) uint8, depth (H, W) float32 [m], t [us], pose (4, 4) or None.

        Either every frame has a pose or none has.
        """
        self._check_open()
        where = f"frame {self._n_frames}"
        rgb, depth = np.asarray(rgb), np.asarray(depth)
        h, w = self.rgb_camera.height, self.rgb_camera.width
        if rgb.shape != (h, w, 3) or rgb.dtype != np.uint8:
            raise InputError(where, f"rgb must be ({h}, {w}, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if depth.shape != (h, w) or depth.dtype != np.float32:
            raise InputError(where, f"depth must be ({h}, {w}) float32 [m], got {depth.shape} {depth.dtype}")
        check_depth_values(depth, where)
        t = _integer(t_us, where, "t_us")
        if self._last_frame_t is not None and t <= self._last_frame_t:
            raise InputError(where, f"frame timestamps must increase: t = {t} us <= previous {self._last_frame_t} us")
        has_pose = T_rgb_obj is not None
        if self._with_poses is not None and has_pose != self._with_poses:
            raise InputError(where, "T_rgb_obj must be given for every frame or for none")
        if has_pose:
            T = np.asarray(T_rgb_obj, dtype=np.float64)
            if T.shape != (4, 4):
                raise InputError(where, f"T_rgb_obj must have shape (4, 4), got {T.shape}")
            validate_pose(T, where)
            if self._with_poses is None:
                self._file.create_dataset(
                    "poses/T_rgb_obj", (0, 4, 4), np.float64, maxshape=(None, 4, 4), chunks=(256, 4, 4)
                )
            _append(self._file["poses/T_rgb_obj"], T[None])
        self._with_poses = has_pose
        fr = self._file["frames"]
        _append(fr["rgb"], rgb[None])
        _append(fr["depth"], depth[None])
        _append(fr["t_us"], np.array([t], dtype=np.int64))
        self._n_frames += 1
        self._last_frame_t = t

    def add_events(self, events: np.ndarray) -> None:
        """Append a packet of events (sorted, none earlier than the previous packet's last)."""
        self._check_open()
        events = np.asarray(events)
        if events.size == 0:
            return
        where = f"events packet starting at event {self._n_events}"
        events = check_event_array(events, self.event_camera, where)
        t = events["t"]
        if self._last_event_t is not None and t[0] < self._last_event_t:
            raise InputError(
                where, f"packet starts at t = {t[0]} us, before the previous packet's last t = {self._last_event_t} us"
            )
        if self._t_offset is None:
            self._t_offset = int(t[0])
        entries = ms_to_idx_entries(t, self._n_events, self._t_offset, self._next_ms)
        if entries.size:
            self._ms_parts.append(entries)
            self._next_ms += entries.size
        self._buffer.append(np.array(events, dtype=EVENT_DTYPE))
        self._n_buffered += events.size
        self._n_events += events.size
        self._last_event_t = int(t[-1])
        if self._n_buffered >= H5_EVENT_CHUNK:
            self._flush_events(final=False)

    def add_aps(self, frame: np.ndarray, t_us: int) -> None:
        """Append one APS grey frame (h, w) uint8 of the event camera at ``t_us`` [us]."""
        self._check_open()
        where = f"APS frame {self._n_aps}"
        frame = np.asarray(frame)
        h, w = self.event_camera.height, self.event_camera.width
        if frame.shape != (h, w) or frame.dtype != np.uint8:
            raise InputError(where, f"must be ({h}, {w}) uint8, got {frame.shape} {frame.dtype}")
        t = _integer(t_us, where, "t_us")
        if self._last_aps_t is not None and t <= self._last_aps_t:
            raise InputError(where, f"APS timestamps must increase: t = {t} us <= previous {self._last_aps_t} us")
        if self._n_aps == 0:
            g = self._file.create_group("aps")
            g.create_dataset("frames", (0, h, w), np.uint8, maxshape=(None, h, w), **self._opts((1, h, w)))
            g.create_dataset("t_us", (0,), np.int64, maxshape=(None,), chunks=(4096,))
        _append(self._file["aps/frames"], frame[None])
        _append(self._file["aps/t_us"], np.array([t], dtype=np.int64))
        self._n_aps += 1
        self._last_aps_t = t

    def _flush_events(self, *, final: bool) -> None:
        """Write buffered events in whole chunks (all of them when ``final``)."""
        if not self._buffer:
            return
        packed = np.concatenate(self._buffer)
        n_write = packed.size if final else (packed.size // H5_EVENT_CHUNK) * H5_EVENT_CHUNK
        ev = self._file["events"]
        for name in EVENT_FIELDS:
            _append(ev[name], packed[name][:n_write])
        rest = packed[n_write:]
        self._buffer = [rest] if rest.size else []
        self._n_buffered = rest.size

    # ------------------------------------------------------------------ end

    def _finish(self) -> None:
        """At ``close()``: flush events, write the index and attributes (then renamed into place)."""
        if self._n_frames == 0:
            raise InputError(self.path, "no frames were added; a sequence needs at least one")
        self._flush_events(final=True)
        self._write_index()
        attrs = self._file.attrs
        attrs["format"] = FORMAT
        attrs["format_version"] = FORMAT_VERSION
        attrs["rgb_camera"] = json.dumps(self.rgb_camera.to_dict())
        attrs["event_camera"] = json.dumps(self.event_camera.to_dict())
        attrs["T_event_rgb"] = json.dumps(self._T_event_rgb.tolist())
        attrs["meta"] = self._meta_json

    def _write_index(self) -> None:
        n = self._n_events
        if n == 0:
            idx, offset = np.zeros(1, dtype=np.int64), 0
        else:
            idx = np.concatenate(self._ms_parts + [np.array([n], dtype=np.int64)])
            offset = self._t_offset
            expected = (self._last_event_t - offset) // US_PER_MS + 2
            if idx.size != expected:  # a bug here would corrupt every window read: refuse to commit
                raise RuntimeError(f"internal error: ms_to_idx has {idx.size} entries, expected {expected}")
        ds = self._file["events"].create_dataset("ms_to_idx", data=idx, **self._opts((min(idx.size, 1 << 16),)))
        ds.attrs["t_offset_us"] = offset
        self._file["events"].attrs["t_offset_us"] = offset


def _append(ds: h5py.Dataset, rows: np.ndarray) -> None:
    n = ds.shape[0]
    ds.resize(n + rows.shape[0], axis=0)
    ds[n:] = rows


def _integer(value, where: str, name: str) -> int:
    v = np.asarray(value)
    if v.shape != () or v.dtype.kind not in "iu":
        raise InputError(where, f"{name} must be one integer [us], got {value!r}")
    return int(v)


def _meta_json(meta: dict) -> str:
    if not isinstance(meta, dict):
        raise InputError("meta", f"must be a dict, got {type(meta).__name__}")
    try:
        return json.dumps(meta, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise InputError("meta", f"is not JSON-serialisable: {exc}") from None


def save_h5_sequence(
    seq: Sequence, path: str | os.PathLike, *, overwrite: bool = False, compression: str | None = "gzip"
) -> Path:
    """Write ``seq`` (in memory or lazy) to an rgbde ``.h5`` file, atomically."""
    seq.validate("sequence")
    T = seq.T_rgb_obj
    with H5SequenceWriter(
        path,
        rgb_camera=seq.rgb_camera,
        event_camera=seq.event_camera,
        T_event_rgb=seq.T_event_rgb,
        meta=seq.meta,
        compression=compression,
        overwrite=overwrite,
    ) as writer:
        for i, t in enumerate(np.asarray(seq.frame_t_us)):
            rgb, depth = seq.frame(i)
            writer.add_frame(rgb, depth, t, None if T is None else T[i])
        source = seq.event_source
        for i0 in range(0, len(source), EVENT_CHUNK):
            writer.add_events(source.slice(i0, i0 + EVENT_CHUNK))
        if seq.aps is not None:
            for frame, t in zip(seq.aps, np.asarray(seq.aps_t_us)):
                writer.add_aps(np.asarray(frame), t)
    return Path(path)
