"""Event files of every supported format, picked by their name: open, read, write.

==================  ============================================  ============  =======================
format              file                                          read          written
==================  ============================================  ============  =======================
AEDAT 4 (DV)        ``*.aedat4``                                  streamed      no (DV writes it)
DSEC-style HDF5     ``*.h5`` / ``*.hdf5`` (also rgbde sequences)  by window     yes, streamed
RPG text            ``*.txt`` (``t x y p``, t in seconds)         streamed      yes
the paper's npz     ``*.npz`` (``fevents.npz``: N x 4 [t_us, x,   in memory     yes
                    y, p])
==================  ============================================  ============  =======================

Every reader returns events in ``rgbde.events.EVENT_DTYPE`` (x, y [px],
t int64 [us], p in {-1, +1}, sorted by t); ``open_events`` gives an
``EventSource`` whose ``window(t0, t1)`` reads ``t0 <= t < t1`` in bounded
memory (except for npz, which numpy can only load whole).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.io.atomic import atomic_write_path, check_can_write_file
from rgbde.io.paper_layout import events_from_paper, events_to_paper, load_npz_single
from rgbde.io.sequence import InMemoryEvents, read_all_events
from rgbde.recordings.event_stream import PacketChecker

EVENT_FORMATS = {"aedat4": (".aedat4",), "h5": (".h5", ".hdf5"), "text": (".txt",), "npz": (".npz",)}


def event_format(path: str | os.PathLike, fmt: str | None = None) -> str:
    """The format name (aedat4, h5, text, npz) of ``path`` from its suffix, or ``fmt`` if given."""
    if fmt is not None:
        if fmt not in EVENT_FORMATS:
            raise InputError("format", f"unknown event format {fmt!r}; expected one of {list(EVENT_FORMATS)}")
        return fmt
    suffix = Path(path).suffix.lower()
    for name, suffixes in EVENT_FORMATS.items():
        if suffix in suffixes:
            return name
    known = ", ".join(s for v in EVENT_FORMATS.values() for s in v)
    raise InputError(path, f"unknown event file type {suffix or '(no suffix)'!r}; expected one of {known}")


def read_events_npz(path: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None) -> np.ndarray:
    """The paper's ``fevents.npz`` ((N, 4) or (4, N) ``[t_us, x, y, p]``) -> checked ``EVENT_DTYPE``."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "no such file")
    events = events_from_paper(load_npz_single(path), path)
    w, h = (None, None) if sensor_size is None else sensor_size
    return PacketChecker(path, w, h).check(events)


def write_events_npz(events, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Events -> the paper's ``fevents.npz`` (one (N, 4) int64 array ``[t_us, x, y, p]``), atomically."""
    path = Path(path)
    events = _as_array(events)
    check_can_write_file(path, overwrite=overwrite)
    with atomic_write_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, events_to_paper(events))
    return path


def _as_array(events) -> np.ndarray:
    if isinstance(events, np.ndarray):
        from rgbde.events import validate_events

        return validate_events(events, "events")
    if hasattr(events, "slice") and hasattr(events, "__len__"):
        return read_all_events(events)
    parts = [np.asarray(p) for p in events]
    return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)


def open_events(path: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None, fmt: str | None = None):
    """An ``EventSource`` over an event file (see the table above).

    ``sensor_size`` (width, height) checks every pixel against the sensor; AEDAT 4
    files carry their own (a different one given here is an error), HDF5 and text
    files may.
    """
    path = Path(path)
    kind = event_format(path, fmt)
    if not path.is_file():
        raise InputError(path, "no such file")
    if kind == "aedat4":
        from rgbde.recordings.aedat4 import Aedat4Events

        src = Aedat4Events(path)
        if sensor_size is not None and tuple(sensor_size) != src.sensor_size:
            raise InputError(path, f"sensor is {src.sensor_size[0]}x{src.sensor_size[1]}, "
                                   f"expected {sensor_size[0]}x{sensor_size[1]}")
        return src
    if kind == "h5":
        from rgbde.recordings.dsec_h5 import H5Events

        return H5Events(path, sensor_size=sensor_size)
    if kind == "text":
        from rgbde.recordings.rpg_text import TextEvents

        return TextEvents(path, sensor_size=sensor_size)
    return InMemoryEvents(read_events_npz(path, sensor_size=sensor_size))


def read_events(path: str | os.PathLike, t0_us: int | None = None, t1_us: int | None = None, *,
                sensor_size: tuple[int, int] | None = None, fmt: str | None = None) -> np.ndarray:
    """Events of a file (all, or ``t0 <= t < t1``) as one ``EVENT_DTYPE`` array."""
    src = open_events(path, sensor_size=sensor_size, fmt=fmt)
    if t0_us is None and t1_us is None:
        if hasattr(src, "packets"):
            parts = list(src.packets())
            return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)
        return read_all_events(src)
    lo, hi = src.t_range
    return src.window(lo if t0_us is None else int(t0_us), hi if t1_us is None else int(t1_us))


def write_events(events, path: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None,
                 overwrite: bool = False, fmt: str | None = None) -> Path:
    """Write events (array, ``EventSource`` or iterable of packets) in the format of ``path``'s suffix.

    HDF5 needs ``sensor_size`` (stored in the file); text writes it as its
    header line when given. AEDAT 4 is not written (use DV for that).
    """
    kind = event_format(path, fmt)
    if kind == "h5":
        from rgbde.recordings.dsec_h5 import write_events_h5

        if sensor_size is None:
            raise InputError("sensor_size", "an HDF5 event file stores the sensor size: give (width, height)")
        return write_events_h5(events, path, width=sensor_size[0], height=sensor_size[1], overwrite=overwrite)
    if kind == "text":
        from rgbde.recordings.rpg_text import write_text_events

        return write_text_events(events, path, sensor_size=sensor_size, overwrite=overwrite)
    if kind == "npz":
        return write_events_npz(events, path, overwrite=overwrite)
    raise InputError(path, "AEDAT 4 files are not written by rgbde; write HDF5 (.h5), text (.txt) or npz")


__all__ = ["EVENT_FORMATS", "event_format", "open_events", "read_events", "read_events_npz", "write_events",
           "write_events_npz"]
