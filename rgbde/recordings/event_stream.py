"""An ``EventSource`` over an event file that is read packet by packet.

File formats that cannot be memory-mapped (AEDAT 4, text) are decoded in
packets. ``StreamedEventSource`` makes any of them an ``EventSource``
(``rgbde.io.EventSource``: ``window``, ``slice``, ``t_range``, ``len``) in
bounded memory: the first use scans the file once, checking every packet and
keeping a small table per packet (first and last timestamp, event count, and a
resume point where the format has one); a window or index range then decodes
only the packets it needs and keeps only its own events.

Every packet is checked as it is decoded: fields converted to
``rgbde.events.EVENT_DTYPE``, timestamps sorted within and across packets,
pixels inside the sensor. A problem raises ``InputError`` naming the file and
the event (or line) where it is.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE


class PacketChecker:
    """Checks consecutive packets of one file: sorted across packets, inside the sensor.

    ``describe(i)`` turns a global event index into the location a user can
    find (e.g. ``"line 17"``); the default is ``"event i"``.
    """

    def __init__(self, where: str | os.PathLike, width: int | None, height: int | None, describe=None):
        self.where = str(where)
        self.width = width
        self.height = height
        self.describe = describe or (lambda i: f"event {i}")
        self.n = 0
        self.last_t: int | None = None

    def check(self, events: np.ndarray, *, first_index: int | None = None) -> np.ndarray:
        """Check one packet (``EVENT_DTYPE``) that follows the previous one; returns it."""
        base = self.n if first_index is None else first_index
        t = events["t"]
        if events.size:
            if self.last_t is not None and t[0] < self.last_t:
                raise InputError(self.where, f"event timestamps are not sorted: {self.describe(base)} has "
                                             f"t = {int(t[0])} us < {self.last_t} us before it")
            bad = np.flatnonzero(np.diff(t) < 0)
            if bad.size:
                i = int(bad[0]) + 1
                raise InputError(self.where, f"event timestamps are not sorted: {self.describe(base + i)} has "
                                             f"t = {int(t[i])} us < {int(t[i - 1])} us before it")
            for name, size, what in (("x", self.width, "width"), ("y", self.height, "height")):
                if size is not None:
                    out = np.flatnonzero(events[name] >= size)
                    if out.size:
                        i = int(out[0])
                        raise InputError(self.where, f"{self.describe(base + i)} has {name} = {int(events[name][i])}, "
                                                     f"outside the sensor ({what} {size} px)")
            self.last_t = int(t[-1])
        self.n = base + events.size
        return events


class StreamedEventSource:
    """``EventSource`` over a file decoded in packets, in bounded memory.

    Subclasses implement ``_packets(resume)``: yield ``(token, events)`` for
    the packets of the file, each a checked ``EVENT_DTYPE`` array, starting at
    the beginning when ``resume`` is None, else at the packet whose ``token``
    it is (``token`` is None when the format can only be read from its
    beginning, e.g. AEDAT 4 through the ``aedat`` decoder). The first call of
    ``len``, ``t_range``, ``window`` or ``slice`` scans the whole file once.
    """

    def __init__(self, path: str | os.PathLike, width: int | None, height: int | None):
        self.path = Path(path)
        self.width = width
        self.height = height
        self._table: dict[str, np.ndarray] | None = None
        self._resume: list = []

    # ------------------------------------------------------------------ to implement

    def _packets(self, resume) -> Iterator[tuple[object, np.ndarray]]:  # pragma: no cover - abstract
        raise NotImplementedError

    # ------------------------------------------------------------------ the table

    def scan(self) -> None:
        """Read the whole file once: check it and build the packet table."""
        t_first, t_last, counts, resume = [], [], [], []
        for point, events in self._packets(None):
            if events.size == 0:
                continue
            t_first.append(int(events["t"][0]))
            t_last.append(int(events["t"][-1]))
            counts.append(int(events.size))
            resume.append(point)
        start = np.zeros(len(counts) + 1, dtype=np.int64)
        np.cumsum(np.asarray(counts, dtype=np.int64), out=start[1:])
        self._table = {"t_first": np.asarray(t_first, dtype=np.int64), "t_last": np.asarray(t_last, dtype=np.int64),
                       "start": start}
        self._resume = resume

    @property
    def table(self) -> dict[str, np.ndarray]:
        if self._table is None:
            self.scan()
        return self._table

    @property
    def num_packets(self) -> int:
        return int(self.table["t_first"].shape[0])

    # ------------------------------------------------------------------ EventSource

    def __len__(self) -> int:
        return int(self.table["start"][-1])

    @property
    def t_range(self) -> tuple[int, int]:
        tab = self.table
        if tab["t_first"].size == 0:
            return (0, 0)
        return (int(tab["t_first"][0]), int(tab["t_last"][-1]) + 1)

    def _read_from(self, p: int) -> Iterator[tuple[int, np.ndarray]]:
        """(packet number, events) for the non-empty packets from number ``p`` on."""
        resume = self._resume[p] if p < len(self._resume) else None
        n = p if resume is not None else 0
        for _, events in self._packets(resume):
            if events.size == 0:
                continue
            if n >= p:
                yield n, events
            n += 1

    def window(self, t0_us: int, t1_us: int) -> np.ndarray:
        """Events with ``t0_us <= t < t1_us`` (decodes only the packets up to the window's end)."""
        t0_us, t1_us = int(t0_us), int(t1_us)
        tab = self.table
        if t1_us <= t0_us or tab["t_first"].size == 0:
            return np.zeros(0, dtype=EVENT_DTYPE)
        p0 = int(np.searchsorted(tab["t_last"], t0_us, side="left"))  # first packet reaching t0
        p1 = int(np.searchsorted(tab["t_first"], t1_us, side="left"))  # packets from p1 on start at or after t1
        if p0 >= p1:
            return np.zeros(0, dtype=EVENT_DTYPE)
        parts = []
        for n, events in self._read_from(p0):
            if n >= p1:
                break
            i0, i1 = np.searchsorted(events["t"], [t0_us, t1_us], side="left")
            if i1 > i0:
                parts.append(events[i0:i1])
        return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)

    def slice(self, i0: int, i1: int) -> np.ndarray:
        """Events ``i0 .. i1 - 1``."""
        n = len(self)
        i0, i1 = max(0, int(i0)), min(n, int(i1))
        if i1 <= i0:
            return np.zeros(0, dtype=EVENT_DTYPE)
        start = self.table["start"]
        p0 = int(np.searchsorted(start, i0, side="right")) - 1
        p1 = int(np.searchsorted(start, i1, side="left"))  # packets before p1 hold events < i1
        parts = []
        for p, events in self._read_from(p0):
            if p >= p1:
                break
            a = max(i0 - int(start[p]), 0)
            b = min(i1 - int(start[p]), events.size)
            parts.append(events[a:b])
        return np.concatenate(parts) if parts else np.zeros(0, dtype=EVENT_DTYPE)

    def packets(self, t0_us: int | None = None, t1_us: int | None = None) -> Iterator[np.ndarray]:
        """Iterate the events packet by packet (optionally only ``t0 <= t < t1``), without a scan first."""
        for _, events in self._packets(None):
            t = events["t"]
            if t1_us is not None and t.size and t[0] >= t1_us:
                return
            if t0_us is not None or t1_us is not None:
                lo = 0 if t0_us is None else int(np.searchsorted(t, t0_us, side="left"))
                hi = t.size if t1_us is None else int(np.searchsorted(t, t1_us, side="left"))
                events = events[lo:hi]
            if events.size:
                yield events

    def close(self) -> None:
        """Nothing is held open between reads."""


def empty_events() -> np.ndarray:
    return np.zeros(0, dtype=EVENT_DTYPE)
