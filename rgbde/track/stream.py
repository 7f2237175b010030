"""Streaming tracking: event packets and frames as they arrive, poses out with bounded latency.

A live rig delivers events in small packets (the DAVIS driver: about 1 ms)
and RGB-D frames at 30 Hz, both on the common clock (sync offset applied,
``docs/conventions.md``). ``StreamingTracker`` keeps the recent events in an
``EventBuffer`` and, when a frame arrives, steps the wrapped tracker on the
frame and the events of ``[t_frame - 33_333 us, t_frame)`` (the pairing of
``rgbde.track.protocol``), so its poses equal offline tracking of the same
sequence (tested). With ``continuous=True`` it gives the tracker every event
since the previous frame it stepped on (``--protocol continuous``), so the
motion during a frame dropped while the tracker was busy is not skipped; the
event-based trackers then take up to three event-net passes per step
(``rgbde.track.learned.MAX_PIECES``), which costs time on a machine that is
already behind (measured in docs/tracking.md).

``replay`` plays a recorded sequence through a ``StreamingTracker``:

* ``realtime=False``: as fast as possible, every frame processed (the
  reference: same poses as ``rgbde.track.evaluate.track_sequence`` without
  resets);
* ``realtime=True``: a producer thread emits the event packets and frames at
  their recorded times (scaled by ``speed``); the tracker always takes the
  newest frame, and a frame that is overtaken by a newer one before the
  tracker is free is **dropped** (latency stays bounded instead of growing).
  Latency is the wall time from a frame's arrival to its pose.

Only the frames and the event windows in flight are in memory: the sequence
is read from disk as the replay goes (peak RSS is reported).
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from rgbde.errors import InputError
from rgbde.events import EVENT_DTYPE
from rgbde.geometry.conventions import US_PER_S, ms_from_s, s_from_us
from rgbde.track.base import Observation
from rgbde.track.protocol import WINDOW_US


class EventBuffer:
    """The events of the last ``horizon_us`` microseconds, from time-ordered packets.

    ``push(packet)`` appends a packet (sorted by ``t``, none older than the
    previous packet's last event: checked); ``window(t0, t1)`` returns the
    events with ``t0 <= t < t1`` (a copy). Packets entirely older than
    ``newest - horizon_us`` are let go.
    """

    def __init__(self, horizon_us: int = 4 * WINDOW_US):
        if int(horizon_us) <= 0:
            raise InputError("horizon_us", f"must be positive, got {horizon_us}")
        self.horizon_us = int(horizon_us)
        self._packets: list[np.ndarray] = []
        self._last_t = None

    def push(self, packet: np.ndarray) -> None:
        packet = np.asarray(packet)
        if packet.dtype != EVENT_DTYPE:
            raise InputError("event packet", f"expected the rgbde event dtype {EVENT_DTYPE}, got {packet.dtype}")
        if len(packet) == 0:
            return
        t = packet["t"]
        if np.any(np.diff(t) < 0) or (self._last_t is not None and t[0] < self._last_t):
            raise InputError("event packet", "events must arrive in time order (t non-decreasing across packets)")
        self._packets.append(packet)
        self._last_t = int(t[-1])
        cutoff = self._last_t - self.horizon_us
        while self._packets and int(self._packets[0]["t"][-1]) < cutoff:
            self._packets.pop(0)

    def window(self, t0_us: int, t1_us: int) -> np.ndarray:
        parts = [p for p in self._packets if int(p["t"][-1]) >= t0_us and int(p["t"][0]) < t1_us]
        if not parts:
            return np.zeros(0, dtype=EVENT_DTYPE)
        ev = np.concatenate(parts) if len(parts) > 1 else parts[0]
        lo, hi = np.searchsorted(ev["t"], [t0_us, t1_us], side="left")
        return ev[lo:hi].copy()

    def __len__(self) -> int:
        return int(sum(len(p) for p in self._packets))


#: How far back a continuous stream keeps events: a step never spans more than this [us].
CONTINUOUS_HORIZON_US = 1_000_000


class StreamingTracker:
    """Wraps any tracker (``rgbde.track.base.Tracker``) for packet/frame input.

    ``continuous``: step on the events since the previous step (or reset, at
    ``t_us``), at most ``horizon_us`` of them; otherwise on the ``window_us``
    before each frame.
    """

    def __init__(self, tracker, *, window_us: int = WINDOW_US, horizon_us: int | None = None,
                 continuous: bool = False):
        self.tracker = tracker
        self.window_us = int(window_us)
        self.continuous = bool(continuous)
        default_horizon = CONTINUOUS_HORIZON_US if self.continuous else 4 * self.window_us
        self.events = EventBuffer(horizon_us or default_horizon)
        self._t_last: int | None = None

    @property
    def lost(self) -> bool:
        return bool(self.tracker.lost)

    def reset(self, T_rgb_obj: np.ndarray, t_us: int | None = None) -> None:
        """Put the tracker at ``T_rgb_obj``, the pose at time ``t_us`` (where a continuous stream starts)."""
        self.tracker.reset(T_rgb_obj)
        self._t_last = None if t_us is None else int(t_us)

    def push_events(self, packet: np.ndarray) -> None:
        self.events.push(packet)

    def frame_window(self, t_us: int) -> tuple[int, int]:
        """The event window ``[t0, t1)`` [us] a frame at ``t_us`` is stepped on."""
        t1 = int(t_us)
        if self.continuous and self._t_last is not None and self._t_last < t1:
            return max(self._t_last, t1 - self.events.horizon_us), t1
        return t1 - self.window_us, t1

    def push_frame(self, rgb: np.ndarray | None, depth: np.ndarray | None, t_us: int, index: int = -1) -> np.ndarray:
        """Step on a frame at ``t_us`` with the buffered events of ``frame_window(t_us)``; the pose (4, 4)."""
        t0, t1 = self.frame_window(t_us)
        obs = Observation(rgb, depth, self.events.window(t0, t1), t0, t1, index)
        T = self.tracker.step(obs)
        self._t_last = t1
        return T


@dataclass
class ReplayReport:
    """What a replay produced. Times: milliseconds of wall clock."""

    frame_index: np.ndarray  # (K,) frames that were tracked
    poses: np.ndarray  # (K, 4, 4) T_rgb_obj after each tracked frame
    latency_ms: np.ndarray  # (K,) arrival -> pose (realtime) or step time (offline)
    dropped: list[int] = field(default_factory=list)  # frames overtaken before the tracker was free
    num_frames: int = 0
    realtime: bool = False
    peak_rss_mb: float = 0.0

    def summary(self) -> dict:
        lat = self.latency_ms[1:] if len(self.latency_ms) > 1 else self.latency_ms
        pct = {f"latency_p{q}_ms": float(np.percentile(lat, q)) if lat.size else None for q in (50, 90, 99)}
        return {"frames": self.num_frames, "tracked": int(len(self.frame_index)), "dropped": len(self.dropped),
                "realtime": self.realtime, **pct, "peak_rss_mb": self.peak_rss_mb}


def peak_rss_mb() -> float:
    """This process's peak resident set size [MiB] (Linux/macOS ``getrusage``)."""
    import resource
    import sys

    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return float(rss / 2**20 if sys.platform == "darwin" else rss / 2**10)


def _packet_edges(t_start: int, t_end: int, packet_us: int) -> np.ndarray:
    return np.arange(int(t_start), int(t_end) + packet_us, packet_us, dtype=np.int64)


def replay(tracker, seq, *, realtime: bool = False, speed: float = 1.0, packet_us: int = 1000,
           T_start: np.ndarray | None = None, frames: np.ndarray | None = None,
           continuous: bool = False) -> ReplayReport:
    """Play ``seq`` through ``tracker`` (wrapped in a ``StreamingTracker``) from its first frame.

    Args:
        realtime: emit data at its recorded rate (times ``1 / speed``) from a
            producer thread and drop overtaken frames; otherwise process every
            frame as fast as possible.
        packet_us: event packet length [us].
        T_start: the pose to start from (default: the first frame's ground truth).
        frames: indices of the frames to deliver (default: all), increasing.
        continuous: step on every event since the previous tracked frame
            (``StreamingTracker``), from the first frame's time on.
    """
    if speed <= 0:
        raise InputError("speed", f"must be positive, got {speed}")
    frames = np.arange(seq.num_frames) if frames is None else np.asarray(frames, dtype=np.int64)
    if len(frames) == 0:
        raise InputError("sequence", "has no frames to replay")
    t_frames = np.asarray(seq.frame_t_us, dtype=np.int64)[frames]
    if T_start is None:
        if seq.T_rgb_obj is None:
            raise InputError("sequence", "has no ground truth to start from; give T_start")
        T_start = seq.T_rgb_obj[int(frames[0])]
    stream = StreamingTracker(tracker, continuous=continuous)
    stream.reset(T_start, int(t_frames[0]))
    # Events from one window before the first frame (the first step's window).
    t_first = int(t_frames[0]) - stream.window_us
    edges = _packet_edges(t_first, int(t_frames[-1]), int(packet_us))
    run = _replay_realtime if realtime else _replay_offline
    idx, poses, lat, dropped = run(stream, seq, frames, t_frames, edges, speed,
                                   np.array(T_start, dtype=np.float64))
    return ReplayReport(np.asarray(idx, dtype=np.int64), np.asarray(poses).reshape(-1, 4, 4),
                        np.asarray(lat, dtype=np.float64), dropped, len(frames), realtime, peak_rss_mb())


def _schedule(frames, t_frames, edges):
    """Items in arrival order: ``("events", t0, t1)`` packets and ``("frame", k)``; a frame at t follows
    every event with time < t."""
    k = 0
    prev = int(edges[0])
    for e in edges[1:]:
        e = int(e)
        while k < len(frames) and t_frames[k] <= e:
            tf = int(t_frames[k])
            if tf > prev:
                yield ("events", prev, tf)
                prev = tf
            yield ("frame", k)
            k += 1
        if e > prev:
            yield ("events", prev, e)
            prev = e
    while k < len(frames):
        yield ("frame", k)
        k += 1


def _replay_offline(stream, seq, frames, t_frames, edges, speed, T_start):
    idx, poses, lat = [int(frames[0])], [T_start], [0.0]
    for item in _schedule(frames, t_frames, edges):
        if item[0] == "events":
            stream.push_events(seq.events_between(item[1], item[2]))
            continue
        k = item[1]
        if k == 0:
            continue  # the start pose
        rgb, depth = seq.frame(int(frames[k]))
        t0 = time.perf_counter()
        T = stream.push_frame(np.asarray(rgb), np.asarray(depth), int(t_frames[k]), int(frames[k]))
        lat.append(float(ms_from_s(time.perf_counter() - t0)))
        idx.append(int(frames[k]))
        poses.append(np.asarray(T, dtype=np.float64))
    return idx, poses, lat, []


def _replay_realtime(stream, seq, frames, t_frames, edges, speed, T_start):
    q: queue.Queue = queue.Queue()
    t_origin_us = int(edges[0])
    stop = threading.Event()
    error: list[BaseException] = []

    def producer():
        try:
            wall0 = time.perf_counter()
            for item in _schedule(frames, t_frames, edges):
                if stop.is_set():
                    return
                t_item = item[2] if item[0] == "events" else int(t_frames[item[1]])
                due = wall0 + s_from_us(t_item - t_origin_us) / speed
                delay = due - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                if item[0] == "events":
                    q.put(("events", seq.events_between(item[1], item[2])))
                else:
                    rgb, depth = seq.frame(int(frames[item[1]]))
                    q.put(("frame", item[1], np.asarray(rgb), np.asarray(depth), time.perf_counter()))
        except BaseException as exc:  # surfaced in the consumer
            error.append(exc)
        finally:
            q.put(("end",))

    thread = threading.Thread(target=producer, name="rgbde-replay", daemon=True)
    idx = [int(frames[0])]
    poses = [T_start]
    lat = [0.0]
    dropped: list[int] = []
    pending = None
    ended = False
    thread.start()
    try:
        while not ended or pending is not None:
            # Drain everything that has arrived; block only when nothing is pending.
            while True:
                try:
                    item = q.get(block=pending is None and not ended, timeout=None)
                except queue.Empty:
                    break
                if item[0] == "end":
                    ended = True
                    break
                if item[0] == "events":
                    stream.push_events(item[1])
                elif item[1] == 0:
                    continue  # the first frame only fixes the start pose
                else:
                    if pending is not None:
                        dropped.append(int(frames[pending[1]]))
                    pending = item
                if pending is not None and q.empty():
                    break
            if pending is not None:
                _, k, rgb, depth, arrived = pending
                pending = None
                T = stream.push_frame(rgb, depth, int(t_frames[k]), int(frames[k]))
                lat.append(float(ms_from_s(time.perf_counter() - arrived)))
                idx.append(int(frames[k]))
                poses.append(np.asarray(T, dtype=np.float64))
    finally:
        stop.set()
        thread.join(timeout=5.0)
    if error:
        raise error[0]
    return idx, poses, lat, dropped
