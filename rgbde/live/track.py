"""``rgbde track --live``: a ``StreamingTracker`` fed by live sources, poses out as they are made.

The consumer (the caller's thread) takes the source threads' packets:
event packets go to the tracker's buffer at once; of the frames that arrive
while it is busy only the newest is kept (the others are **dropped**, so
latency stays bounded). Before stepping on a frame at event-clock time ``t``
it waits until an event at or after ``t`` has arrived, or ``max_event_wait_s``
has passed, so the frame's events are all in the buffer: this is what makes
the poses equal offline tracking of the same frames and events (tested).
The first frame puts the tracker at the initial pose; ``reinit`` (the
viewer's key) puts it back there on the next frame.

Each pose goes to ``sinks``: ``PoseSocket`` writes one JSON line per pose
(``{"frame", "t_us", "host_t_us", "latency_ms", "T_rgb_obj"}``) to a local
UDP or TCP address; ``rgbde.viz.live_view.Viewer`` draws the overlay with the frame rate and the
latency (OpenCV; off in tests).
"""

from __future__ import annotations

import json
import queue
import re
import socket
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from rgbde.errors import InputError
from rgbde.live.clock import OnlineClockFit, RigClock, host_now_us
from rgbde.live.sources import POLL_S, EventPacket, FramePacket, SourceEnd, SourceThread, sigint_sets
from rgbde.track.stream import StreamingTracker


@dataclass
class LiveReport:
    frame_index: list = field(default_factory=list)  # source frame numbers tracked (the first: the initial pose)
    t_us: list = field(default_factory=list)  # their event-clock times
    poses: list = field(default_factory=list)  # (4, 4) T_rgb_obj
    latency_ms: list = field(default_factory=list)  # arrival of the frame -> its pose
    step_ms: list = field(default_factory=list)
    dropped: list = field(default_factory=list)
    frames_seen: int = 0
    events_seen: int = 0
    stopped: str = ""
    stopped_on_error: bool = False

    def summary(self) -> dict:
        lat = np.asarray(self.latency_ms[1:], dtype=np.float64)
        pct = {f"latency_p{q}_ms": float(np.percentile(lat, q)) if lat.size else None for q in (50, 90, 99)}
        return {"frames": self.frames_seen, "tracked": len(self.frame_index), "dropped": len(self.dropped),
                "events": self.events_seen, **pct,
                "median_step_ms": float(np.median(self.step_ms[1:])) if len(self.step_ms) > 1 else None,
                "stopped": self.stopped, "stopped_on_error": self.stopped_on_error,
                "frame_index": [int(i) for i in self.frame_index]}


SOCKET_SPEC = re.compile(r"^(?P<kind>udp|tcp)://(?P<host>[^:/\s]+):(?P<port>\d{1,5})$")


class PoseSocket:
    """One JSON line per pose to ``udp://HOST:PORT`` or ``tcp://HOST:PORT`` (a listening program)."""

    def __init__(self, spec: str):
        m = SOCKET_SPEC.match(spec)
        if not m:
            raise InputError("--poses-to", f"expected udp://HOST:PORT or tcp://HOST:PORT, got {spec!r}")
        self.kind, self.address = m["kind"], (m["host"], int(m["port"]))
        try:
            if self.kind == "udp":
                self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            else:
                self.sock = socket.create_connection(self.address, timeout=2.0)
        except OSError as exc:
            raise InputError("--poses-to", f"{spec} is unreachable ({exc.strerror or exc})") from None

    def __call__(self, pose: dict) -> None:
        line = (json.dumps(pose) + "\n").encode()
        try:
            if self.kind == "udp":
                self.sock.sendto(line, self.address)
            else:
                self.sock.sendall(line)
        except OSError:
            pass  # a listener that went away does not stop tracking

    def close(self) -> None:
        self.sock.close()


def pose_message(frame: int, t_us: int, host_t_us: int, latency_ms: float, T: np.ndarray) -> dict:
    return {"frame": int(frame), "t_us": int(t_us), "host_t_us": int(host_t_us), "latency_ms": round(latency_ms, 3),
            "T_rgb_obj": np.asarray(T, dtype=np.float64).round(9).tolist()}


def track_live(tracker, kinect, events, *, clock: RigClock, T_init: np.ndarray | None, registration=None,
               depth_correction=None, continuous: bool = True, max_event_wait_s: float = 0.05,
               sinks=(), viewer=None, recorder=None, seconds: float | None = None) -> LiveReport:
    """Track from ``kinect`` (a Kinect source) and ``events`` (a ``DvEventSource``) until one ends.

    ``T_init``: the pose of the first frame (None: the first frame's ground truth,
    for a sequence source). ``registration``: depth -> colour camera for sources
    whose depth is not registered. ``recorder``: an object with ``frame(packet)``
    and ``events(packet)`` (``--record``).
    """
    stream = StreamingTracker(tracker, continuous=continuous)
    q: queue.Queue = queue.Queue()
    threads = [SourceThread("kinect", kinect, q).start(), SourceThread("events", events, q).start()]
    report = LiveReport()
    pending: list[FramePacket] = []  # frames that arrived and are not tracked yet, oldest first
    watermark = None  # newest event time [us]
    T_start = None if T_init is None else np.asarray(T_init, dtype=np.float64)
    reinit = False
    wall0 = time.perf_counter()
    interrupted = threading.Event()
    with sigint_sets(interrupted):
        try:
            while True:
                if interrupted.is_set():
                    report.stopped = "interrupted (Ctrl-C)"
                    break
                if seconds is not None and time.perf_counter() - wall0 >= seconds:
                    report.stopped = f"{seconds:g} s tracked"
                    break
                ended = None
                # take everything that has arrived; block briefly only when there is nothing to do
                while True:
                    try:
                        name, item = q.get(timeout=0.02) if not pending else q.get_nowait()
                    except queue.Empty:
                        break
                    if isinstance(item, SourceEnd):
                        ended = item
                        break
                    if isinstance(item, EventPacket):
                        stream.push_events(item.events)
                        clock.events.add(int(item.events["t"][-1]), item.host_t_us)
                        watermark = int(item.events["t"][-1])
                        report.events_seen += len(item.events)
                        if recorder is not None:
                            recorder.events(item)
                    else:
                        clock.kinect.add(item.device_t_us, item.host_t_us)
                        report.frames_seen += 1
                        if recorder is not None:
                            recorder.frame(item)
                        pending.append(item)
                if ended is not None:
                    report.stopped, report.stopped_on_error = f"{ended.name}: {ended.reason}", ended.error
                    break
                if not pending or not clock.ready():
                    continue
                # The newest frame whose events are all here (or that waited long enough); older ones are dropped.
                now = host_now_us()
                ready = [k for k, f in enumerate(pending)
                         if (watermark is not None and watermark >= clock.event_us(f.device_t_us))
                         or (now - f.host_t_us) / 1e6 >= max_event_wait_s]
                if not ready:
                    time.sleep(POLL_S)
                    continue
                report.dropped.extend(f.index for f in pending[:ready[-1]])
                frame, pending = pending[ready[-1]], pending[ready[-1] + 1:]
                t_ev = clock.event_us(frame.device_t_us)
                t0 = time.perf_counter()
                if T_start is None:
                    if frame.ground_truth is None:
                        raise InputError("--init-pose", "is needed: the Kinect source has no ground truth")
                    T_start = frame.ground_truth
                if not report.frame_index or reinit:
                    stream.reset(T_start, t_ev)
                    T = T_start
                    reinit = False
                else:
                    depth = frame.depth
                    if not frame.registered:
                        depth = depth if depth_correction is None else depth_correction.apply(depth)
                        depth = registration(depth)
                    T = stream.push_frame(frame.rgb, depth, t_ev, frame.index)
                done = host_now_us()
                step_ms = (time.perf_counter() - t0) * 1e3
                latency_ms = (done - frame.host_t_us) / 1e3
                report.frame_index.append(frame.index)
                report.t_us.append(t_ev)
                report.poses.append(np.asarray(T, dtype=np.float64))
                report.latency_ms.append(latency_ms)
                report.step_ms.append(step_ms)
                message = pose_message(frame.index, t_ev, done, latency_ms, T)
                for sink in sinks:
                    sink(message)
                if viewer is not None:
                    reinit = viewer.show(frame.rgb, T, latency_ms) or reinit
                    if viewer.quit:
                        report.stopped = "viewer closed"
                        break
        finally:
            for th in threads:
                th.join()
    return report


def live_clock(rig, kinect) -> RigClock:
    """The clock pairing of a live run: a sequence source is already on the event clock (offset 0)."""
    if kinect.kind == "sequence":
        return RigClock(OnlineClockFit("kinect"), OnlineClockFit("events"), offset_us=0)
    return RigClock(OnlineClockFit("kinect"), OnlineClockFit("events"), sync=None if rig is None else rig.sync)


__all__ = ["LiveReport", "PoseSocket", "live_clock", "pose_message", "track_live"]
