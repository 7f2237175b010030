"""AEDAT 4 files (iniVation DV: DAVIS346 and other event cameras) through the ``aedat`` decoder.

An AEDAT 4 file holds streams (events, APS frames, IMU, triggers), each
written as a sequence of packets. ``aedat.Decoder`` decodes them one packet at
a time in file order, so everything here streams: memory holds one packet, or
the events of the window asked for, never the file. The decoder cannot seek, so
a window read decodes the file from its start up to the window's end; for many
random windows over a long file convert it once to HDF5
(``rgbde.recordings.write_events_h5``), whose windows are read directly.

Conversions at this boundary (``docs/recordings.md``):

* events: ``t`` uint64 [us] -> int64; polarity ``True`` (ON) -> +1, ``False`` -> -1;
  ``x``, ``y`` unchanged (the sensor size is the stream's);
* APS frames: ``"L"`` (uint8) as is, ``"I;16"`` (uint16) -> uint8 by keeping the
  8 high bits, colour frames -> grey by ITU-R 601 weights; timestamp ``t`` [us];
* triggers: ``t`` [us] and the DV source code (1 = external rising edge,
  3 = external pulse, ...).

Timestamps stay in the camera's clock (DV writes microseconds since the Unix
epoch).
"""

from __future__ import annotations

import contextlib
import os
import struct
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.geometry.conventions import s_from_us
from rgbde.recordings.event_stream import PacketChecker, StreamedEventSource

MAGIC = b"#!AER-DAT4.0"
#: DV trigger sources that mark an external sync pulse (rising edge, pulse).
SYNC_TRIGGER_SOURCES = (1, 3)
TRIGGER_DTYPE = np.dtype([("t", "<i8"), ("source", "u1")])


def check_aedat4(path: str | os.PathLike) -> Path:
    """``path`` as a ``Path`` if it starts like an AEDAT 4 file; else ``InputError``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    with open(path, "rb") as f:
        head = f.read(len(MAGIC))
    if head != MAGIC:
        if head.startswith(b"#!AER-DAT"):
            version = head[len(b"#!AER-DAT"):].decode("ascii", "replace")
            raise InputError(path, f"is AEDAT {version}, not AEDAT 4.0; convert it with DV or jAER first")
        raise InputError(path, f"is not an AEDAT 4 file (it does not start with {MAGIC.decode()!r})")
    return path


@contextlib.contextmanager
def _decoding(path: Path):
    """The ``aedat`` decoder's errors -> ``InputError`` naming the file.

    Besides Python errors, the decoder (Rust, through pyo3) panics on some
    corrupt headers; pyo3 raises a ``PanicException``, a ``BaseException``.
    """
    try:
        yield
    except (RuntimeError, OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(path, f"cannot be decoded as AEDAT 4 (truncated or corrupt?): {exc}") from None
    except BaseException as exc:
        if type(exc).__name__ != "PanicException":
            raise
        raise InputError(path, f"cannot be decoded as AEDAT 4 (corrupt: the decoder failed on {exc})") from None


def check_aedat4_layout(path: Path) -> None:
    """Refuse a file whose header or packet sizes are corrupt, before the decoder sees it.

    The ``aedat`` decoder trusts the file: a header description that is not
    UTF-8 makes it panic inside a panic (the process aborts), and a packet that
    declares more bytes than the file holds is allocated before it is read. So
    the layout is walked here first (AEDAT 4.0: the magic, a uint32 header
    size, the ``IOHE`` flatbuffer header with the compression, the data table's
    position and an XML description; then packets of int32 stream id, uint32
    size and payload up to the data table).
    """
    size = path.stat().st_size
    with open(path, "rb") as f:
        f.seek(len(MAGIC) + 2)  # "#!AER-DAT4.0\r\n"
        head = f.read(4)
        if len(head) < 4:
            raise InputError(path, "is truncated: it ends inside the AEDAT 4 header")
        n_header = struct.unpack("<I", head)[0]
        start = len(MAGIC) + 2 + 4
        if start + n_header > size:
            raise InputError(path, f"is truncated or corrupt: its AEDAT 4 header needs {start + n_header} bytes, "
                                   f"the file has {size}")
        table_pos = _io_header_table_position(path, f.read(n_header))
        end = size if table_pos < 0 else table_pos
        if end > size:
            raise InputError(path, f"is truncated or corrupt: its packets end at byte {end} (the header says), "
                                   f"the file has {size} bytes")
        pos = start + n_header
        while pos < end:
            f.seek(pos)
            head = f.read(8)
            if len(head) < 8 and table_pos < 0:
                return  # an unfinished recording's last, partial packet: the decoder reports it
            n = struct.unpack("<iI", head)[1] if len(head) == 8 else None
            if n is None or pos + 8 + n > end:
                if table_pos < 0:
                    return
                raise InputError(path, f"is corrupt: the packet at byte {pos} declares {n} bytes, past the end "
                                       f"of the packets at byte {end}")
            pos += 8 + n


def _io_header_table_position(path: Path, buf: bytes) -> int:
    """The data table position of the ``IOHE`` flatbuffer header; its XML description must be UTF-8 XML."""
    import xml.etree.ElementTree as ET

    def u32(i: int) -> int:
        if not 0 <= i <= len(buf) - 4:
            raise InputError(path, "is corrupt: its AEDAT 4 header points outside itself")
        return struct.unpack_from("<I", buf, i)[0]

    if buf[4:8] != b"IOHE":
        raise InputError(path, "is corrupt: its header is not an AEDAT 4 IOHeader")
    root = u32(0)
    vtable = root - struct.unpack("<i", struct.pack("<I", u32(root)))[0]
    if not 0 <= vtable <= len(buf) - 4:
        raise InputError(path, "is corrupt: its AEDAT 4 header points outside itself")
    vsize = struct.unpack_from("<H", buf, vtable)[0]
    end = min(len(buf), vtable + vsize)  # a field past the vtable's end is absent (its default)
    fields = [struct.unpack_from("<H", buf, vtable + 4 + 2 * k)[0] if vtable + 6 + 2 * k <= end else 0
              for k in range(3)]  # compression, dataTablePosition, infoNode
    table_pos = -1
    if fields[1]:
        i = root + fields[1]
        table_pos = struct.unpack("<q", struct.pack("<II", u32(i), u32(i + 4)))[0]
    if fields[2]:
        i = root + fields[2]
        at = i + u32(i)
        n = u32(at)
        if at + 4 + n > len(buf):
            raise InputError(path, "is corrupt: its AEDAT 4 header's description runs past the header")
        try:
            ET.fromstring(buf[at + 4:at + 4 + n].decode("utf-8"))
        except (UnicodeDecodeError, ET.ParseError) as exc:
            raise InputError(path, f"is corrupt: its AEDAT 4 header's description is not UTF-8 XML ({exc})") from None
    return table_pos


def _decoder(path: Path):
    import aedat

    check_aedat4_layout(path)
    with _decoding(path):
        return aedat.Decoder(path)


def _iterate(path: Path, decoder) -> Iterator[dict]:
    """The decoder's packets; its errors become ``InputError`` naming the file."""
    while True:
        try:
            with _decoding(path):
                packet = next(decoder)
        except StopIteration:
            return
        yield packet


@dataclass(frozen=True)
class Aedat4Stream:
    """One stream of an AEDAT 4 file: id, type (events, frame, imus, triggers), size [px] or None."""

    id: int
    type: str
    width: int | None
    height: int | None


def aedat4_streams(path: str | os.PathLike) -> list[Aedat4Stream]:
    """The streams declared in the file's header, by id."""
    path = check_aedat4(path)
    decoder = _decoder(path)
    with _decoding(path):
        table = decoder.id_to_stream()
    return [Aedat4Stream(int(i), str(d.get("type")), d.get("width"), d.get("height")) for i, d in sorted(table.items())]


def _pick_stream(path: Path, streams: list[Aedat4Stream], kind: str, stream_id: int | None) -> Aedat4Stream | None:
    of_kind = [s for s in streams if s.type == kind]
    if stream_id is None:
        return of_kind[0] if of_kind else None
    for s in of_kind:
        if s.id == stream_id:
            return s
    raise InputError(path, f"has no {kind} stream with id {stream_id}; its {kind} streams: {[s.id for s in of_kind]}")


def events_from_aedat(raw: np.ndarray) -> np.ndarray:
    """The decoder's event packet (t u8, x u2, y u2, p bool) -> ``EVENT_DTYPE`` (p: True -> +1)."""
    out = np.empty(raw.shape[0], dtype=EVENT_DTYPE)
    out["x"] = raw["x"]
    out["y"] = raw["y"]
    t = raw["t"]
    if t.size and t.max() > np.iinfo(np.int64).max:
        raise ValueError("event timestamp beyond int64 microseconds")
    out["t"] = t
    out["p"] = np.where(raw["p"], 1, -1)
    return out


class Aedat4Events(StreamedEventSource):
    """The events of one stream of an AEDAT 4 file as an ``EventSource``.

    Example:
        >>> src = Aedat4Events("recording.aedat4")  # a DV camera's recording  # doctest: +SKIP
        >>> src.sensor_size, len(src), src.t_range  # (tests/test_recordings_events.py  # doctest: +SKIP
        >>> window = src.window(t0_us, t0_us + 33_000)  # writes one with dv-processing)  # doctest: +SKIP

    ``stream_id`` picks an event stream (default: the first). The sensor size
    is the stream's; every packet is checked against it (and for sorted
    timestamps) as it is decoded.
    """

    def __init__(self, path: str | os.PathLike, *, stream_id: int | None = None):
        path = check_aedat4(path)
        streams = aedat4_streams(path)
        stream = _pick_stream(path, streams, "events", stream_id)
        if stream is None:
            raise InputError(path, f"has no event stream (streams: {[s.type for s in streams]})")
        if stream.width is None or stream.height is None:
            raise InputError(path, f"event stream {stream.id} does not declare its sensor size")
        super().__init__(path, int(stream.width), int(stream.height))
        self.stream = stream

    @property
    def sensor_size(self) -> tuple[int, int]:
        """(width, height) [px]."""
        return (self.width, self.height)

    def _packets(self, resume) -> Iterator[tuple[None, np.ndarray]]:
        checker = PacketChecker(self.path, self.width, self.height)
        for packet in _iterate(self.path, _decoder(self.path)):
            if packet.get("stream_id") != self.stream.id or "events" not in packet:
                continue
            try:
                events = events_from_aedat(packet["events"])
            except ValueError as exc:
                raise InputError(self.path, f"{exc} near event {checker.n}") from None
            yield None, checker.check(events)


def read_aedat4_events(path: str | os.PathLike, t0_us: int | None = None, t1_us: int | None = None, *,
                       stream_id: int | None = None) -> np.ndarray:
    """All events of the file (or those with ``t0 <= t < t1``) as one ``EVENT_DTYPE`` array."""
    parts = list(Aedat4Events(path, stream_id=stream_id).packets(t0_us, t1_us))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)


def read_aedat4_triggers(path: str | os.PathLike, *, sources: tuple[int, ...] | None = None) -> np.ndarray:
    """Trigger timestamps (``TRIGGER_DTYPE``: t [us], source) of all trigger streams, sorted by t.

    ``sources`` keeps only those DV source codes (e.g. ``SYNC_TRIGGER_SOURCES``).
    """
    path = check_aedat4(path)
    parts = []
    for packet in _iterate(path, _decoder(path)):
        if "triggers" in packet:
            raw = packet["triggers"]
            out = np.empty(raw.shape[0], dtype=TRIGGER_DTYPE)
            out["t"] = raw["t"]
            out["source"] = raw["source"]
            parts.append(out)
    trig = np.concatenate(parts) if parts else np.zeros(0, dtype=TRIGGER_DTYPE)
    if sources is not None:
        trig = trig[np.isin(trig["source"], np.asarray(sources))]
    return trig[np.argsort(trig["t"], kind="stable")]


def grey_uint8(pixels: np.ndarray, fmt: str) -> np.ndarray:
    """An APS frame of the decoder (``"L"``, ``"I;16"``, ``"RGB"``, ``"RGBA"``) as (H, W) uint8 grey."""
    a = np.asarray(pixels)
    if a.dtype == np.uint16:
        a = (a >> 8).astype(np.uint8)
    if a.ndim == 3:
        rgb = a[..., :3].astype(np.float32)
        a = np.clip(np.rint(rgb @ np.array([0.299, 0.587, 0.114], dtype=np.float32)), 0, 255).astype(np.uint8)
    return np.ascontiguousarray(a, dtype=np.uint8)


def iter_aedat4_frames(path: str | os.PathLike, *, stream_id: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """APS frames of one frame stream as ``(t_us, (H, W) uint8)``, in file order."""
    path = check_aedat4(path)
    stream = _pick_stream(path, aedat4_streams(path), "frame", stream_id)
    if stream is None:
        return
    for packet in _iterate(path, _decoder(path)):
        if packet.get("stream_id") == stream.id and "frame" in packet:
            fr = packet["frame"]
            yield int(fr["t"]), grey_uint8(fr["pixels"], str(fr.get("format", "L")))


def summarise_aedat4(path: str | os.PathLike) -> dict:
    """One pass over the file: per stream (keyed by its id), packet and item counts and time span (JSON-able)."""
    path = check_aedat4(path)
    streams = aedat4_streams(path)
    info = {s.id: {"id": s.id, "type": s.type, "size": None if s.width is None else [s.width, s.height],
                   "packets": 0, "count": 0, "t_first_us": None, "t_last_us": None} for s in streams}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for packet in _iterate(path, _decoder(path)):
            d = info.setdefault(packet.get("stream_id"), {"id": packet.get("stream_id"), "type": "unknown",
                                                          "size": None, "packets": 0, "count": 0,
                                                          "t_first_us": None, "t_last_us": None})
            d["packets"] += 1
            for key in ("events", "imus", "triggers"):
                if key in packet:
                    t = packet[key]["t"]
                    d["count"] += int(t.size)
                    if t.size:
                        _span(d, int(t.min()), int(t.max()))
            if "frame" in packet:
                d["count"] += 1
                t = int(packet["frame"]["t"])
                _span(d, t, t)
    for d in info.values():
        if d["type"] == "events" and d["t_first_us"] is not None and d["t_last_us"] > d["t_first_us"]:
            d["rate_per_s"] = d["count"] / float(s_from_us(d["t_last_us"] - d["t_first_us"]))
    return {"format": "aedat4", "path": str(path), "size_bytes": path.stat().st_size,
            "streams": {str(k): d for k, d in sorted(info.items(), key=lambda kv: str(kv[0]))}}


def _span(d: dict, lo: int, hi: int) -> None:
    d["t_first_us"] = lo if d["t_first_us"] is None else min(d["t_first_us"], lo)
    d["t_last_us"] = hi if d["t_last_us"] is None else max(d["t_last_us"], hi)


__all__ = [
    "Aedat4Events",
    "Aedat4Stream",
    "SYNC_TRIGGER_SOURCES",
    "TRIGGER_DTYPE",
    "aedat4_streams",
    "check_aedat4",
    "events_from_aedat",
    "grey_uint8",
    "iter_aedat4_frames",
    "read_aedat4_events",
    "read_aedat4_triggers",
    "summarise_aedat4",
]
