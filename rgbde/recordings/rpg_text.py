"""Event text files in the RPG format: one event per line, ``t x y p``, t in seconds.

The format of the RPG Event Camera Dataset (Mueggler et al., 2017) and of
rpg_e2vid::

    [width height]            optional first line: the sensor size (rpg_e2vid)
    0.003811000 96 133 0      t [s] (decimal), x [px], y [px], p (1 = ON, 0 = OFF)
    0.003820001 127 171 0
    ...

Blank lines and lines starting with ``#`` are skipped. Polarity 1 (or +1) is
positive, 0 or -1 negative. Seconds become integer microseconds with
``rgbde.geometry.us_from_s`` (rounded to the nearest microsecond: exact for
times written with at most 6 decimals below 2^31 s).

Read in chunks of lines (``TextEvents``, an ``EventSource`` whose windows seek
to the chunk they need) or all at once (``read_text_events``); every problem
raises ``InputError`` naming the file and the line. ``write_text_events``
writes the same format (t with 6 decimals, exact; p as 1/0), atomically.
"""

from __future__ import annotations

import io
import itertools
import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.geometry.conventions import US_PER_S, us_from_s
from rgbde.io.atomic import atomic_write_path
from rgbde.recordings.event_stream import PacketChecker, StreamedEventSource

#: Lines parsed per chunk (about 10 MB of text).
CHUNK_LINES = 1 << 18
_UINT16_MAX = np.iinfo(np.uint16).max
#: Largest |t| [s] whose microseconds fit int64 (about 292,000 years); beyond it a cast would wrap.
MAX_ABS_T_S = 2.0**63 / US_PER_S


def _is_data(line: bytes) -> bool:
    s = line.strip()
    return bool(s) and not s.startswith(b"#")


def _describe_line(line: bytes) -> str:
    text = line.decode("utf-8", "replace").rstrip("\r\n")
    return repr(text if len(text) <= 80 else text[:77] + "...")


def read_header(path: Path) -> tuple[tuple[int, int] | None, int, int]:
    """(sensor size from a ``width height`` first line or None, byte offset and line number of the data)."""
    offset = 0
    with open(path, "rb") as f:
        for number, line in enumerate(f, start=1):
            if not _is_data(line):
                offset += len(line)
                continue
            parts = line.split()
            if len(parts) == 2:
                try:
                    w, h = int(parts[0]), int(parts[1])
                except ValueError:
                    raise InputError(path, f"line {number}: expected a 'width height' header or 't x y p', "
                                           f"got {_describe_line(line)}") from None
                if w <= 0 or h <= 0:
                    raise InputError(path, f"line {number}: sensor size must be positive, got {w} x {h}")
                return (w, h), offset + len(line), number + 1
            return None, offset, number
    return None, offset, 1


def _parse_line(line: bytes) -> tuple[float, float, float, float]:
    parts = line.split()
    if len(parts) != 4:
        raise ValueError(f"{len(parts)} fields")
    values = tuple(float(v) for v in parts)
    return values  # type: ignore[return-value]


class _Chunk:
    """Lines of one chunk and their numbers in the file."""

    def __init__(self, lines: list[bytes], first_line: int):
        self.lines = lines
        self.first_line = first_line
        self._data_lines: np.ndarray | None = None

    def data_line_numbers(self) -> np.ndarray:
        if self._data_lines is None:
            self._data_lines = np.array([self.first_line + i for i, ln in enumerate(self.lines) if _is_data(ln)],
                                        dtype=np.int64)
        return self._data_lines

    def first_bad_line(self, path: Path) -> InputError:
        for i, line in enumerate(self.lines):
            if not _is_data(line):
                continue
            try:
                t, x, y, p = _parse_line(line)
                problem = _value_problem(t, x, y, p)
            except ValueError:
                problem = "expected 't x y p' (t in seconds, x y in pixels, p 0/1)"
            if problem:
                return InputError(path, f"line {self.first_line + i}: {problem}, got {_describe_line(line)}")
        return InputError(path, f"lines {self.first_line}..{self.first_line + len(self.lines) - 1} cannot be parsed")


def _value_problem(t, x, y, p) -> str | None:
    if not np.isfinite(t):
        return "timestamp is not a finite number"
    if not abs(t) < MAX_ABS_T_S:
        return f"timestamp {t:g} s is beyond the range of int64 microseconds (|t| < {MAX_ABS_T_S:.3g} s)"
    for name, v in (("x", x), ("y", y)):
        if v != np.floor(v) or v < 0 or v > _UINT16_MAX:
            return f"{name} must be a whole number of pixels in [0, {_UINT16_MAX}]"
    if p not in (0.0, 1.0, -1.0):
        return "polarity must be 1 (ON) or 0 / -1 (OFF)"
    return None


def parse_chunk(chunk: _Chunk, path: Path) -> np.ndarray:
    """Lines -> ``EVENT_DTYPE`` events; the first bad line raises ``InputError`` naming it."""
    data = [ln for ln in chunk.lines if _is_data(ln)]
    if not data:
        return np.zeros(0, dtype=EVENT_DTYPE)
    try:
        cols = np.loadtxt(io.BytesIO(b"".join(data if data[-1].endswith(b"\n") else data + [b"\n"])),
                          dtype=np.float64, ndmin=2, comments=None)
    except ValueError:
        raise chunk.first_bad_line(path) from None
    if cols.shape[1] != 4 or cols.shape[0] != len(data):
        raise chunk.first_bad_line(path)
    t, x, y, p = cols.T
    ok = (np.isfinite(t) & (np.abs(t) < MAX_ABS_T_S) & (x == np.floor(x)) & (x >= 0) & (x <= _UINT16_MAX)
          & (y == np.floor(y)) & (y >= 0) & (y <= _UINT16_MAX) & ((p == 0) | (p == 1) | (p == -1)))
    if not ok.all():
        raise chunk.first_bad_line(path)
    out = np.empty(t.shape[0], dtype=EVENT_DTYPE)
    out["t"] = us_from_s(t)
    out["x"] = x
    out["y"] = y
    out["p"] = np.where(p > 0, 1, -1)
    return out


class TextEvents(StreamedEventSource):
    """An RPG text event file as an ``EventSource`` (windows seek to their chunk of lines).

    ``sensor_size`` (width, height) defaults to the file's header line; without
    either, pixels are only checked to be whole numbers >= 0.

    Example:
        >>> from rgbde.events import make_events
        >>> _ = write_text_events(make_events([3, 5, 7], [1, 2, 3], [999_000, 1_000_500, 1_040_000], [1, -1, 1]),
        ...                       "events.txt", sensor_size=(240, 180))
        >>> src = TextEvents("events.txt", sensor_size=(240, 180))
        >>> src.window(1_000_000, 1_033_000)[["x", "t", "p"]].tolist()
        [(5, 1000500, -1)]
    """

    def __init__(self, path: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None):
        path = Path(path)
        if not path.is_file():
            raise InputError(path, "no such file")
        header, self._data_offset, self._data_line = read_header(path)
        if sensor_size is None:
            sensor_size = header
        w, h = (None, None) if sensor_size is None else (int(sensor_size[0]), int(sensor_size[1]))
        super().__init__(path, w, h)
        self.header_size = header

    @property
    def sensor_size(self) -> tuple[int, int] | None:
        return None if self.width is None else (self.width, self.height)

    def _packets(self, resume) -> Iterator[tuple[tuple[int, int, int], np.ndarray]]:
        offset, line_no, event_no = resume if resume is not None else (self._data_offset, self._data_line, 0)
        state = {}

        def describe(i: int) -> str:
            chunk, base = state["chunk"], state["base"]
            return f"line {int(chunk.data_line_numbers()[i - base])}"

        checker = PacketChecker(self.path, self.width, self.height, describe)
        checker.n = event_no
        with open(self.path, "rb") as f:
            f.seek(offset)
            while True:
                lines = list(itertools.islice(f, CHUNK_LINES))
                if not lines:
                    return
                chunk = _Chunk(lines, line_no)
                token = (offset, line_no, checker.n)
                events = parse_chunk(chunk, self.path)
                state["chunk"], state["base"] = chunk, checker.n
                yield token, checker.check(events)
                offset += sum(len(ln) for ln in lines)
                line_no += len(lines)


def read_text_events(path: str | os.PathLike, t0_us: int | None = None, t1_us: int | None = None, *,
                     sensor_size: tuple[int, int] | None = None) -> np.ndarray:
    """All events of the file (or those with ``t0 <= t < t1``) as one ``EVENT_DTYPE`` array."""
    parts = list(TextEvents(path, sensor_size=sensor_size).packets(t0_us, t1_us))
    return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)


def format_seconds(t_us: np.ndarray) -> list[str]:
    """Integer microseconds -> exact decimal seconds with 6 decimals (``-0.000001`` for -1 us)."""
    t = np.asarray(t_us, dtype=np.int64)
    a = np.abs(t)
    whole, frac = a // US_PER_S, a % US_PER_S
    return [f"{'-' if s else ''}{w}.{f:06d}" for s, w, f in zip((t < 0).tolist(), whole.tolist(), frac.tolist())]


def write_text_events(events, path: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None,
                      overwrite: bool = False, chunk: int = CHUNK_LINES) -> Path:
    """Write events (array, ``EventSource`` or iterable of packets) as RPG text, atomically.

    ``sensor_size`` writes the optional ``width height`` header line (rpg_e2vid).
    """
    from rgbde.io.atomic import check_can_write_file
    from rgbde.recordings.dsec_h5 import iter_packets

    path = Path(path)
    check_can_write_file(path, overwrite=overwrite)
    with atomic_write_path(path) as tmp, open(tmp, "w", encoding="ascii", newline="\n") as f:
        if sensor_size is not None:
            f.write(f"{int(sensor_size[0])} {int(sensor_size[1])}\n")
        for packet in iter_packets(events, chunk):
            packet = np.asarray(packet)
            if packet.size == 0:
                continue
            ts = format_seconds(packet["t"])
            pol = (packet["p"] > 0).astype(np.int8).tolist()
            f.write("".join(f"{t} {x} {y} {p}\n" for t, x, y, p in zip(ts, packet["x"].tolist(),
                                                                      packet["y"].tolist(), pol)))
    return path


__all__ = ["CHUNK_LINES", "TextEvents", "format_seconds", "read_text_events", "write_text_events"]
