"""Event files in the DSEC-style HDF5 layout: read by time window, written by streaming.

The layout of DSEC's ``events.h5`` (Gehrig et al., 2021)::

    /events/x     (M,) uint16   pixel column
    /events/y     (M,) uint16   pixel row
    /events/t     (M,) integer  timestamp [us] relative to /t_offset, sorted
    /events/p     (M,) uint8    polarity, 1 = ON (brighter), 0 = OFF
    /ms_to_idx    (L,) uint64   ms_to_idx[m] = index of the first event with t >= 1000 m
    /t_offset     ()   int64    add to /events/t for the absolute time [us]

Also read: rgbde's own sequence files (``/events/ms_to_idx`` with attribute
``t_offset_us``, absolute ``t``, ``p`` in {-1, +1}) and files without any
index (a window then finds its bounds by binary search of ``/events/t``).
Polarity is positive when ``p > 0``.

Written by ``H5EventWriter`` / ``write_events_h5``: exactly DSEC's layout, with
``t`` stored as int64 (DSEC uses uint32, which ends after 71 minutes),
``t_offset`` = the first event's time, gzip compression (no plugin needed to
read it), and root attributes ``format = "rgbde.events"``, ``format_version``,
``width`` and ``height`` (the sensor size, which DSEC files do not store).

DSEC's published files are compressed with Blosc; reading them needs the
``hdf5plugin`` package installed (it is imported when present).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterable
from pathlib import Path

import h5py
import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE, validate_events
from rgbde.geometry.conventions import US_PER_MS, s_from_us
from rgbde.io.h5_file import (
    AtomicH5Writer,
    check_dataset,
    ms_to_idx_entries,
    open_h5,
    read_int,
    read_text,
    reading_h5,
)
from rgbde.io.sequence import EVENT_CHUNK, EventSource
from rgbde.recordings.event_stream import PacketChecker

FORMAT = "rgbde.events"
FORMAT_VERSION = 1
H5_EVENT_CHUNK = 1 << 15

with contextlib.suppress(ImportError):  # registers Blosc & co. for DSEC's own files
    import hdf5plugin  # noqa: F401


def is_event_h5(path: str | os.PathLike) -> bool:
    """True for an HDF5 file with ``/events/{x, y, t, p}`` that is not an rgbde sequence."""
    path = Path(path)
    if not path.is_file() or not h5py.is_hdf5(path):
        return False
    try:
        with open_h5(path) as f, reading_h5(path):
            if read_text(f.attrs.get("format")) == "rgbde.sequence":
                return False
            g = f.get("events")
            return isinstance(g, h5py.Group) and all(isinstance(g.get(k), h5py.Dataset) for k in "xytp")
    except OSError:
        return False


class H5Events:
    """``EventSource`` over a DSEC-style HDF5 event file; a window reads only its own events.

    Example:
        >>> from rgbde.events import make_events
        >>> with H5EventWriter("events.h5", width=640, height=480, overwrite=True) as w:
        ...     w.add(make_events([10, 20, 30], [5, 6, 7], [1_000, 40_000, 90_000], [1, -1, 1]))
        >>> src = H5Events("events.h5", sensor_size=(640, 480))
        >>> src.window(0, 50_000)["t"].tolist()
        [1000, 40000]

    ``sensor_size`` (width, height) defaults to the file's ``width``/``height``
    attributes; with ``check=True`` (default) every event is scanned once on
    opening (sorted, inside the sensor, polarity 0/1 or -1/+1), chunk by chunk.
    The file is opened on each read and closed after it (safe to pickle and to
    use from worker processes).
    """

    def __init__(self, path: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None, check: bool = True):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "no such file")
        with open_h5(self.path) as f, reading_h5(self.path):
            g = f.get("events")
            if not isinstance(g, h5py.Group):
                raise InputError(self.path, "lacks group /events (a DSEC-style event file has /events/x, y, t, p)")
            shapes = {}
            for k in "xytp":
                if not isinstance(g.get(k), h5py.Dataset):
                    raise InputError(self.path, f"lacks dataset /events/{k}")
                if g[k].dtype.kind not in "iub":
                    raise InputError(self.path, f"/events/{k} must hold integers, got dtype {g[k].dtype}")
                shapes[k] = g[k].shape
            if len(set(shapes.values())) != 1 or len(shapes["t"]) != 1:
                raise InputError(self.path, f"/events/x, y, t, p must be 1-D of one length, got {shapes}")
            self._n = int(shapes["t"][0])
            self._t_offset, self._relative, idx = self._read_index(f, g)
            if sensor_size is None and "width" in f.attrs and "height" in f.attrs:
                sensor_size = (read_int(f.attrs["width"], self.path, "attribute width"),
                               read_int(f.attrs["height"], self.path, "attribute height"))
                if sensor_size[0] <= 0 or sensor_size[1] <= 0:
                    raise InputError(self.path, f"sensor size (attributes width, height) must be positive, got "
                                                f"{sensor_size[0]}x{sensor_size[1]}")
            self.sensor_size = None if sensor_size is None else (int(sensor_size[0]), int(sensor_size[1]))
            self._ms_to_idx = idx
            t = g["t"]
            self._t_range = (self._abs(t[0]), self._abs(t[-1]) + 1) if self._n else (0, 0)
            if not -(2**63) <= self._t_range[0] <= self._t_range[1] - 1 < 2**63 - 1:
                raise InputError(self.path, f"event times {self._t_range[0]} .. {self._t_range[1] - 1} us (t plus "
                                            "/t_offset) are not sorted or do not fit int64")
        if check:
            self.check()

    def _read_index(self, f: h5py.File, g: h5py.Group) -> tuple[int, bool, np.ndarray | None]:
        """(t_offset [us], whether t is relative to it, ms_to_idx or None)."""
        if isinstance(f.get("ms_to_idx"), h5py.Dataset) or isinstance(f.get("t_offset"), h5py.Dataset):
            offset = read_int(self._dataset(f, "t_offset")[()], self.path, "/t_offset") if "t_offset" in f else 0
            idx = self._index(self._dataset(f, "ms_to_idx")) if "ms_to_idx" in f else None
            relative = True
        elif isinstance(g.get("ms_to_idx"), h5py.Dataset):  # rgbde's sequence layout
            offset = read_int(g["ms_to_idx"].attrs.get("t_offset_us", g.attrs.get("t_offset_us", 0)), self.path,
                              "/events/ms_to_idx attribute t_offset_us")
            idx = self._index(g["ms_to_idx"])
            relative = False
        else:
            return 0, False, None
        if idx is not None:
            if idx.ndim != 1 or idx.size == 0 or idx[0] < 0 or idx.max() > self._n or np.any(np.diff(idx) < 0):
                raise InputError(self.path, f"ms_to_idx is corrupt (must rise from >= 0 to at most {self._n})")
        return offset, relative, idx

    def _dataset(self, f: h5py.File, name: str) -> h5py.Dataset:
        if not isinstance(f.get(name), h5py.Dataset):
            raise InputError(self.path, f"/{name} must be a dataset")
        return f[name]

    def _index(self, ds: h5py.Dataset) -> np.ndarray:
        return np.asarray(check_dataset(ds, self.path, kinds="iu", ndim=1)[...]).astype(np.int64)

    def _abs(self, t) -> int:
        return int(t) + (self._t_offset if self._relative else 0)

    # ------------------------------------------------------------------ EventSource

    def __len__(self) -> int:
        return self._n

    @property
    def t_range(self) -> tuple[int, int]:
        return self._t_range

    def _first_at(self, f: h5py.File, t_us: int) -> int:
        """Index of the first event with absolute ``t >= t_us``."""
        t_ds = f["events/t"]
        rel = int(t_us) - self._t_offset
        target = rel if self._relative else int(t_us)
        lo, hi = 0, self._n
        idx = self._ms_to_idx
        if idx is not None:
            m = rel // US_PER_MS
            last = idx.size - 1
            if m < 0:
                hi = int(idx[0])
            else:
                lo = int(idx[min(m, last)])
                hi = int(idx[m + 1]) if m + 1 <= last else self._n
        if hi <= lo:
            return lo
        if hi - lo <= EVENT_CHUNK:
            return lo + int(np.searchsorted(t_ds[lo:hi], target, side="left"))
        while hi - lo > 4096:  # bisect on the file, reading one value per step
            mid = (lo + hi) // 2
            if int(t_ds[mid]) < target:
                lo = mid + 1
            else:
                hi = mid
        return lo + int(np.searchsorted(t_ds[lo:hi], target, side="left"))

    def _open(self) -> h5py.File:
        return open_h5(self.path)

    def window(self, t0_us: int, t1_us: int) -> np.ndarray:
        if t1_us <= t0_us or self._n == 0:
            return np.zeros(0, dtype=EVENT_DTYPE)
        with self._open() as f, reading_h5(self.path):
            i0 = self._first_at(f, t0_us)
            i1 = self._first_at(f, t1_us)
            return self._read(f, i0, i1)

    def slice(self, i0: int, i1: int) -> np.ndarray:
        with self._open() as f, reading_h5(self.path):
            return self._read(f, i0, i1)

    def _read(self, f: h5py.File, i0: int, i1: int) -> np.ndarray:
        i0, i1 = max(0, int(i0)), min(self._n, int(i1))
        out = np.empty(max(0, i1 - i0), dtype=EVENT_DTYPE)
        if out.size:
            g = f["events"]
            try:
                out["x"] = g["x"][i0:i1]
                out["y"] = g["y"][i0:i1]
                t = g["t"][i0:i1].astype(np.int64)
                out["t"] = t + self._t_offset if self._relative else t
                out["p"] = np.where(g["p"][i0:i1].astype(np.int16) > 0, 1, -1)
            except OSError as exc:  # e.g. a Blosc-compressed DSEC file without hdf5plugin
                raise InputError(self.path, f"cannot read its events ({exc}); DSEC's files need "
                                            "`pip install hdf5plugin`") from None
        return out

    def check(self) -> None:
        """Scan all events chunk by chunk: sorted, inside the sensor, polarity in {0, 1} or {-1, +1}."""
        w, h = self.sensor_size if self.sensor_size is not None else (None, None)
        checker = PacketChecker(self.path, w, h)
        with self._open() as f, reading_h5(self.path):
            p_ds = f["events/p"]
            for i0 in range(0, self._n, EVENT_CHUNK):
                i1 = min(self._n, i0 + EVENT_CHUNK)
                p = p_ds[i0:i1].astype(np.int16)
                bad = np.flatnonzero((p != 0) & (p != 1) & (p != -1))
                if bad.size:
                    i = int(bad[0])
                    raise InputError(self.path, f"event {i0 + i} has polarity {int(p[i])}; expected 0/1 or -1/+1")
                checker.check(self._read(f, i0, i1), first_index=i0)

    def close(self) -> None:
        """Nothing is held open between reads."""

    def __getstate__(self) -> dict:
        return dict(self.__dict__)


class H5EventWriter(AtomicH5Writer):
    """Stream events into a DSEC-style HDF5 file, atomically.

    Packets go to a temporary sibling ``.<name>.tmp-<pid>``; ``close()`` writes
    ``ms_to_idx`` and ``t_offset`` and renames it over ``path``; an exception
    (or ``abort()``) deletes it, leaving any existing ``path`` untouched. Each
    packet is checked (sorted, after the previous one, inside the sensor)
    before anything of it is written.

    Example:
        >>> from rgbde.events import make_events
        >>> with H5EventWriter("events.h5", width=346, height=260, overwrite=True) as w:
        ...     for packet in (make_events([1], [2], [100], [1]), make_events([3], [4], [250], [-1])):
        ...         w.add(packet)
        >>> len(H5Events("events.h5"))
        2
    """

    def __init__(self, path: str | os.PathLike, *, width: int, height: int, overwrite: bool = False,
                 compression: str | None = "gzip"):
        self.path = Path(path)
        self.width, self.height = int(width), int(height)
        if self.width <= 0 or self.height <= 0:
            raise InputError("sensor size", f"must be positive, got {self.width}x{self.height}")
        self._start(self.path, overwrite=overwrite)
        self._checker = PacketChecker(self.path, self.width, self.height)
        self._t_offset: int | None = None
        self._next_ms = 0
        self._ms_parts: list[np.ndarray] = []
        g = self._file.create_group("events")
        opts = {"chunks": (H5_EVENT_CHUNK,), "compression": compression}
        if compression is not None:
            opts["shuffle"] = True
        for name, dtype in (("x", np.uint16), ("y", np.uint16), ("t", np.int64), ("p", np.uint8)):
            g.create_dataset(name, (0,), dtype, maxshape=(None,), **opts)

    def add(self, events: np.ndarray) -> None:
        """Append a packet (``EVENT_DTYPE``), sorted and not before the previous packet."""
        self._check_open()
        events = np.asarray(events)
        if events.dtype != EVENT_DTYPE:
            raise InputError(self.path, f"events must have dtype EVENT_DTYPE, got {events.dtype}")
        if events.size == 0:
            return
        bad = np.flatnonzero((events["p"] != 1) & (events["p"] != -1))
        if bad.size:
            raise InputError(self.path, f"event {self._checker.n + int(bad[0])} has polarity "
                                        f"{int(events['p'][bad[0]])}; expected -1 or +1")
        base = self._checker.n
        self._checker.check(events)
        if self._t_offset is None:
            self._t_offset = int(events["t"][0])
        entries = ms_to_idx_entries(events["t"], base, self._t_offset, self._next_ms)
        if entries.size:
            self._ms_parts.append(entries)
            self._next_ms += entries.size
        g = self._file["events"]
        n = g["t"].shape[0]
        columns = {"x": events["x"], "y": events["y"], "t": events["t"] - self._t_offset,
                   "p": (events["p"] > 0).astype(np.uint8)}
        for name, column in columns.items():
            g[name].resize(n + events.size, axis=0)
            g[name][n:] = column

    def _finish(self) -> None:
        """At ``close()``: ``ms_to_idx``, ``t_offset`` and the attributes (then renamed into place)."""
        n = self._checker.n
        if n == 0:
            idx, offset = np.zeros(1, dtype=np.uint64), 0
        else:
            idx = np.concatenate(self._ms_parts + [np.array([n], dtype=np.int64)]).astype(np.uint64)
            offset = self._t_offset
        self._file.create_dataset("ms_to_idx", data=idx, chunks=(min(idx.size, 1 << 16),), compression="gzip")
        self._file.create_dataset("t_offset", data=np.int64(offset))
        attrs = self._file.attrs
        attrs["format"] = FORMAT
        attrs["format_version"] = FORMAT_VERSION
        attrs["width"] = self.width
        attrs["height"] = self.height


def iter_packets(events, chunk: int = EVENT_CHUNK) -> Iterable[np.ndarray]:
    """Packets of an event array, an ``EventSource`` (anything with ``packets()`` or ``slice``),
    or an iterable of arrays."""
    if isinstance(events, np.ndarray):
        for i0 in range(0, events.shape[0], chunk):
            yield events[i0:i0 + chunk]
        return
    if hasattr(events, "packets") and callable(events.packets):
        yield from events.packets()
        return
    if isinstance(events, EventSource):
        for i0 in range(0, len(events), chunk):
            yield events.slice(i0, i0 + chunk)
        return
    yield from events


def write_events_h5(events, path: str | os.PathLike, *, width: int, height: int, overwrite: bool = False,
                    compression: str | None = "gzip") -> Path:
    """Write events (array, ``EventSource`` or iterable of packets) as a DSEC-style HDF5 file."""
    with H5EventWriter(path, width=width, height=height, overwrite=overwrite, compression=compression) as w:
        for packet in iter_packets(events):
            packet = np.asarray(packet)
            if packet.dtype != EVENT_DTYPE:
                packet = validate_events(packet, str(path))
            w.add(packet)
    return Path(path)


def summarise_event_h5(path: str | os.PathLike) -> dict:
    """JSON-able summary of a DSEC-style event file (no full scan)."""
    src = H5Events(path, check=False)
    t0, t1 = src.t_range
    n = len(src)
    span = float(s_from_us(t1 - 1 - t0)) if n else 0.0
    return {"format": "dsec-h5", "path": str(src.path), "num_events": n,
            "t_first_us": t0 if n else None, "t_last_us": t1 - 1 if n else None,
            "duration_s": span, "event_rate_per_s": n / span if span > 0 else None,
            "sensor_size": None if src.sensor_size is None else list(src.sensor_size),
            "t_offset_us": src._t_offset,
            "ms_to_idx_entries": None if src._ms_to_idx is None else int(src._ms_to_idx.size)}


__all__ = ["H5EventWriter", "H5Events", "is_event_h5", "iter_packets", "summarise_event_h5", "write_events_h5"]
