"""Live sources: the Kinect and the event camera, yielding packets stamped on the host clock.

A source is an iterator of packets (``FramePacket`` / ``EventPacket``) that
blocks until the next one is there; ``SourceThread`` runs it beside the
consumer and hands each packet over with its arrival time
(``rgbde.live.clock.host_now_us``). A source that ends, fails or disappears
puts one ``SourceEnd`` with the reason, so a recording or a live run can
finish cleanly up to that moment.

Kinect (``open_kinect``):

* ``device``: the Azure Kinect through the SDK's C API (``rgbde.live.k4a_ctypes``:
  libk4a, libk4arecord and the depth engine as the ``pyk4a-bundle`` wheel ships
  them; its numpy-1 pyk4a extension is not imported). Refused with one line
  naming the flag when those libraries are missing or no camera is connected.
* ``FILE.mkv``: ``KinectPlayback``, a Kinect recording replayed at its recorded
  rate through rgbde's own MKV reader (``rgbde.recordings.mkv``): the frames
  the device path would give (colour RGB, depth in the depth camera [m]) with
  their device timestamps.
* ``SEQ.h5``: ``SequencePlayback``, the frames of an rgbde sequence at their
  rate (depth already registered to colour, times on the event clock): the
  playback source of the localhost tests and demos.

Event camera (``open_event_source``): ``usb`` (``dv.io.camera.open()``, the
first iniVation camera), ``usb:SERIAL``, or ``tcp://HOST:PORT`` (a DV
software ``NetworkReader``, e.g. DV's "Network TCP server" output, or
``python -m rgbde.live.serve``). Both read through the same ``DvEventSource``.
"""

from __future__ import annotations

import contextlib
import queue
import re
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rgbde.errors import InputError, exception_text
from rgbde.events import EVENT_DTYPE
from rgbde.geometry.conventions import s_from_us
from rgbde.live.clock import host_now_us

#: How long an idle event reader sleeps between polls [s] (shorter polls take the GIL from the tracker).
POLL_S = 0.002


@dataclass
class FramePacket:
    """One RGB-D capture. ``depth`` [m], 0 = none: in the depth camera (``registered`` False) or the colour one."""

    index: int  # capture number from the start of the source
    device_t_us: int  # the Kinect's device timestamp (SequencePlayback: the sequence's frame time)
    rgb: np.ndarray = field(repr=False)  # (H, W, 3) uint8 RGB
    depth: np.ndarray = field(repr=False)  # (h, w) float32 [m]
    registered: bool = False
    host_t_us: int = 0  # arrival on the host clock, set by SourceThread
    ground_truth: np.ndarray | None = field(default=None, repr=False)  # (4, 4) T_rgb_obj where the source has it
    raw: object | None = field(default=None, repr=False)  # the device's capture (k4a_ctypes.Capture), for the
    # recorder, which releases it once written
    file_t_us: int | None = None  # a file source's Matroska time of the capture's last frame [us]


@dataclass
class EventPacket:
    """Events in time order (``EVENT_DTYPE``, t on the event camera's clock [us]); ``store``: the dv.EventStore
    they came in (written to aedat4 as is), when they came from dv-processing."""

    events: np.ndarray = field(repr=False)
    store: object | None = field(default=None, repr=False)
    host_t_us: int = 0


@dataclass(frozen=True)
class SourceEnd:
    """The last item of a source: why it stopped (``reason``), and whether that was an error."""

    name: str
    reason: str
    error: bool = False


# --------------------------------------------------------------------------- threads


class SourceThread:
    """Runs ``source`` (an iterator of packets) in a daemon thread; items go to ``out`` as ``(name, packet)``."""

    def __init__(self, name: str, source, out: queue.Queue):
        self.name = name
        self.source = source
        self.out = out
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name=f"rgbde-live-{name}", daemon=True)

    def start(self) -> SourceThread:
        self.thread.start()
        return self

    def _run(self) -> None:
        reason, error = "ended", False
        try:
            for packet in self.source.packets(self.stop):
                packet.host_t_us = host_now_us()
                self.out.put((self.name, packet))
                if self.stop.is_set():
                    reason = "stopped"
                    break
            else:
                reason = getattr(self.source, "end_reason", None) or ("stopped" if self.stop.is_set() else "ended")
                error = bool(getattr(self.source, "end_is_error", False))
        except Exception as exc:  # a camera unplugged, a decoder that failed: the run ends with a message
            reason, error = exception_text(exc), True
        finally:
            self.out.put((self.name, SourceEnd(self.name, reason, error)))

    def join(self, timeout: float = 5.0) -> None:
        self.stop.set()
        self.thread.join(timeout)
        close = getattr(self.source, "close", None)
        if close is not None:
            close()


def _sleep_until(due_s: float, stop: threading.Event) -> bool:
    """Wait until ``time.perf_counter() >= due_s``; False when ``stop`` was set meanwhile."""
    delay = due_s - time.perf_counter()
    if delay > 0:
        return not stop.wait(delay)
    return not stop.is_set()


@contextlib.contextmanager
def sigint_sets(flag: threading.Event):
    """While inside, Ctrl-C (SIGINT) sets ``flag`` instead of raising in the middle of a write."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, lambda signum, frame: flag.set())
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)



# --------------------------------------------------------------------------- Kinect


class KinectPlayback:
    """A Kinect MKV replayed at its recorded rate (``speed`` times faster); colour and depth captures only.

    ``realtime=False`` delivers them as fast as they decode. ``max_frames`` stops
    after that many captures; ``fail_after`` raises after that many (to test a
    camera that disappears).
    """

    kind = "kinect"

    def __init__(self, path: str | Path, *, realtime: bool = True, speed: float = 1.0,
                 max_frames: int | None = None, fail_after: int | None = None):
        from rgbde.recordings.mkv import KinectRecording

        if speed <= 0:
            raise InputError("--speed", f"must be positive, got {speed}")
        self.recording = KinectRecording(path)
        self.recording.require("color", "depth")
        self.path = self.recording.path
        self.realtime, self.speed = realtime, float(speed)
        self.max_frames, self.fail_after = max_frames, fail_after
        self.serial = self.recording.tags.get("K4A_DEVICE_SERIAL_NUMBER", "")

    def packets(self, stop: threading.Event) -> Iterator[FramePacket]:
        wall0 = t0 = None
        n = 0
        for cap in self.recording.captures(("color", "depth")):
            if cap.color is None or cap.depth is None:
                continue
            if self.max_frames is not None and n >= self.max_frames:
                return
            if self.fail_after is not None and n >= self.fail_after:
                raise InputError(self.path, f"stopped delivering after {n} captures (the camera disappeared)")
            if wall0 is None:
                wall0, t0 = time.perf_counter(), cap.t_us
            if self.realtime and not _sleep_until(wall0 + s_from_us(cap.t_us - t0) / self.speed, stop):
                return
            yield FramePacket(n, int(cap.t_us), cap.color.image, cap.depth.image, registered=False,
                              file_t_us=max(cap.color.file_t_us, cap.depth.file_t_us))
            n += 1


class SequencePlayback:
    """The frames of an rgbde sequence (``rgbde.io.load_sequence``) at their recorded rate; depth registered,
    times on the sequence's (event) clock, the ground truth along (``FramePacket.ground_truth``)."""

    kind = "sequence"

    def __init__(self, path: str | Path, *, realtime: bool = True, speed: float = 1.0,
                 max_frames: int | None = None, fail_after: int | None = None):
        from rgbde.io import load_sequence

        if speed <= 0:
            raise InputError("--speed", f"must be positive, got {speed}")
        self.path = Path(path)
        self.seq = load_sequence(self.path)
        self.realtime, self.speed = realtime, float(speed)
        self.max_frames, self.fail_after = max_frames, fail_after
        self.serial = ""

    def packets(self, stop: threading.Event) -> Iterator[FramePacket]:
        t = np.asarray(self.seq.frame_t_us, dtype=np.int64)
        n = len(t) if self.max_frames is None else min(len(t), self.max_frames)
        wall0 = time.perf_counter()
        for k in range(n):
            if self.fail_after is not None and k >= self.fail_after:
                raise InputError(self.path, f"stopped delivering after {k} frames (the camera disappeared)")
            if self.realtime and not _sleep_until(wall0 + s_from_us(t[k] - t[0]) / self.speed, stop):
                return
            rgb, depth = self.seq.frame(k)
            gt = None if self.seq.T_rgb_obj is None else np.asarray(self.seq.T_rgb_obj[k], dtype=np.float64)
            yield FramePacket(k, int(t[k]), np.asarray(rgb), np.asarray(depth), registered=True, ground_truth=gt)

    def close(self) -> None:
        self.seq.close()


#: How long the device loop waits for a capture before it looks at its stop flag again [ms].
CAPTURE_WAIT_MS = 500


class KinectDevice:
    """The Azure Kinect through the SDK's C API (``rgbde.live.k4a_ctypes``): colour (BGRA32 -> RGB) and depth
    [m] captures with device timestamps; ``calibration_json`` the device's factory calibration."""

    kind = "device"

    def __init__(self, *, color_resolution: str = "720p", depth_mode: str = "nfov_unbinned", fps: int = 30):
        from rgbde.live import k4a_ctypes as k4a

        if k4a.installed_count() < 1:
            raise InputError(k4a.FLAG, "no Azure Kinect is connected")
        self.config = k4a.device_configuration(color_format="bgra32", color_resolution=color_resolution,
                                               depth_mode=depth_mode, fps=fps, synchronized_images_only=True)
        self.device = k4a.Device(0)
        try:
            self.serial = self.device.serial_number()
            self.calibration_json = self.device.raw_calibration()
            self.device.start(self.config)
        except InputError:
            self.device.close()
            raise
        self.path = Path("device")

    def packets(self, stop: threading.Event) -> Iterator[FramePacket]:
        from rgbde.live.k4a_ctypes import depth_m_from_image, rgb_from_image

        n = 0
        while not stop.is_set():
            cap = self.device.capture(CAPTURE_WAIT_MS)
            if cap is None:
                continue
            color, depth = cap.color(), cap.depth()
            if color is None or depth is None:
                cap.release()
                continue
            yield FramePacket(n, color.device_t_us, rgb_from_image(color), depth_m_from_image(depth), raw=cap)
            n += 1

    def record_to(self, path: Path):
        """A libk4arecord writer of this device's captures (``write(packet)``, ``close()``)."""
        return _K4aRecordWriter(self, path)

    def close(self) -> None:
        self.device.close()


class _K4aRecordWriter:
    """The SDK's recorder (``k4a_ctypes.Recorder``, with the device's serial number and calibration): the MKV
    k4arecorder would write."""

    def __init__(self, device: KinectDevice, path: Path):
        from rgbde.live.k4a_ctypes import Recorder

        self.record = Recorder(path, device.config, device=device.device)

    def write(self, packet: FramePacket) -> None:
        try:
            self.record.write(packet.raw)
        finally:
            packet.raw.release()

    def close(self) -> None:
        self.record.close()


def open_kinect(spec: str, **playback):
    """``device`` | ``FILE.mkv`` | ``SEQ.h5`` (or a paper-layout folder) -> a Kinect source (``--kinect``)."""
    if spec == "device":
        return KinectDevice()
    path = Path(spec)
    if not path.exists():
        raise InputError("--kinect", f"{spec}: no such file; expected 'device', a Kinect .mkv or a sequence")
    if path.suffix.lower() == ".mkv":
        return KinectPlayback(path, **playback)
    return SequencePlayback(path, **playback)


# --------------------------------------------------------------------------- event camera


def events_from_dv(raw: np.ndarray) -> np.ndarray:
    """A dv-processing event array (timestamp int64 [us], x, y int16, polarity 0/1) -> ``EVENT_DTYPE``."""
    ev = np.empty(len(raw), dtype=EVENT_DTYPE)
    ev["t"] = raw["timestamp"]
    ev["x"] = raw["x"]
    ev["y"] = raw["y"]
    ev["p"] = np.where(raw["polarity"] > 0, 1, -1)
    return ev


def dv_store(events: np.ndarray):
    """``EVENT_DTYPE`` events -> a ``dv.EventStore`` (one ``push_back`` per event: about 2 us each)."""
    import dv_processing as dv

    store = dv.EventStore()
    for t, x, y, p in zip(events["t"].tolist(), events["x"].tolist(), events["y"].tolist(),
                          (events["p"] > 0).tolist()):
        store.push_back(t, x, y, p)
    return store


class DvEventSource:
    """Event batches from a dv-processing reader (a USB camera or a ``NetworkReader``), in time order.

    A reader that stops running (the camera unplugged, the server gone) ends
    the source; ``end_reason`` says so.
    """

    kind = "events"

    def __init__(self, reader, description: str):
        self.reader = reader
        self.description = description
        if not reader.isEventStreamAvailable():
            raise InputError("--events", f"{description} has no event stream")
        self.sensor_size = tuple(int(v) for v in reader.getEventResolution())
        self.camera_name = str(reader.getCameraName())
        self.end_reason: str | None = None
        self.end_is_error = False

    def packets(self, stop: threading.Event) -> Iterator[EventPacket]:
        last_t = None
        while not stop.is_set():
            batch = self.reader.getNextEventBatch()
            if batch is None:
                if not self.reader.isRunning():
                    self.end_reason = f"{self.description} stopped sending (the camera or the server is gone)"
                    self.end_is_error = True
                    return
                time.sleep(POLL_S)
                continue
            if batch.isEmpty():
                continue
            ev = events_from_dv(batch.numpy())
            if last_t is not None and ev["t"][0] < last_t:
                raise InputError(self.description, f"events went back in time ({int(ev['t'][0])} us after "
                                                   f"{last_t} us)")
            last_t = int(ev["t"][-1])
            yield EventPacket(ev, batch)
        self.end_reason = "stopped"

    def close(self) -> None:
        self.reader = None  # dv-processing closes the connection when the reader is let go


class EventFilePlayback:
    """An event file (anything ``rgbde.recordings.open_events`` reads) replayed at its recorded rate in packets
    of ``packet_us``, through the same interface as a camera: a recording's events played back live."""

    kind = "events"

    def __init__(self, path: str | Path, *, speed: float = 1.0, packet_us: int = 1000,
                 sensor_size: tuple[int, int] | None = None):
        from rgbde.recordings.event_files import open_events

        self.path = Path(path)
        self.source = open_events(self.path, sensor_size=sensor_size)
        size = getattr(self.source, "sensor_size", None) or sensor_size
        if size is None:
            raise InputError("--events", f"{path}: the file does not store its sensor size")
        self.sensor_size = tuple(int(v) for v in size)
        self.camera_name, self.description = "file", str(self.path)
        self.speed, self.packet_us = float(speed), int(packet_us)
        self.t_align_us: int | None = None  # the event time played at the start (earlier events: at once)

    def _chunks(self) -> Iterator[np.ndarray]:
        """The file's events in time order, in pieces: the file's own packets (streamed formats, which cannot
        seek) or 200 ms windows."""
        if hasattr(self.source, "packets"):
            yield from self.source.packets()
            return
        t0, t1 = self.source.t_range
        for a in range(int(t0), int(t1) + 1, 200_000):
            yield np.asarray(self.source.window(a, a + 200_000))

    def packets(self, stop: threading.Event) -> Iterator[EventPacket]:
        wall0 = t0 = None
        for chunk in self._chunks():
            if not len(chunk):
                continue
            if t0 is None:
                wall0, t0 = time.perf_counter(), int(chunk["t"][0]) if self.t_align_us is None else self.t_align_us
            edges = np.arange(int(chunk["t"][0]) - (int(chunk["t"][0]) - t0) % self.packet_us,  # on t0's grid
                              int(chunk["t"][-1]) + self.packet_us + 1, self.packet_us)
            cuts = np.searchsorted(chunk["t"], edges, side="left")
            for b, lo, hi in zip(edges[1:], cuts[:-1], cuts[1:]):
                if hi == lo:
                    continue
                if not _sleep_until(wall0 + s_from_us(int(b) - t0) / self.speed, stop):
                    return
                yield EventPacket(np.ascontiguousarray(chunk[lo:hi]))


_TCP = re.compile(r"^tcp://(?P<host>[^:/\s]+):(?P<port>\d{1,5})$")


def open_event_source(spec: str, *, connect_timeout_s: float = 2.0, speed: float = 1.0):
    """``usb`` | ``usb:SERIAL`` | ``tcp://HOST:PORT`` -> a ``DvEventSource``; an event file -> an
    ``EventFilePlayback`` at ``speed`` (``--events``)."""
    import dv_processing as dv

    if "://" not in spec and not spec.startswith("usb") and Path(spec).is_file():
        return EventFilePlayback(spec, speed=speed)
    m = _TCP.match(spec)
    if m:
        host, port = m["host"], int(m["port"])
        if not 0 < port < 65536:
            raise InputError("--events", f"{spec}: port must be 1-65535")
        deadline = time.perf_counter() + connect_timeout_s
        while True:
            try:
                reader = dv.io.NetworkReader(host, port)
                break
            except RuntimeError as exc:
                if time.perf_counter() >= deadline:
                    why = exception_text(exc).split(" [", 1)[0]
                    raise InputError("--events", f"{spec} is unreachable ({why})") from None
                time.sleep(0.05)
        return DvEventSource(reader, spec)
    if spec == "usb" or spec.startswith("usb:"):
        serial = spec[4:]
        if not dv.io.camera.discover():
            raise InputError("--events", f"{spec}: no iniVation camera is attached (dv-processing found none)")
        try:
            reader = dv.io.camera.open(serial) if serial else dv.io.camera.open()
        except (RuntimeError, IndexError) as exc:
            which = f"camera {serial}" if serial else "an iniVation camera"
            raise InputError("--events", f"{spec}: cannot open {which} ({exception_text(exc).split(' [', 1)[0]}); "
                                         "is one attached?") from None
        return DvEventSource(reader, spec)
    raise InputError("--events", f"unknown event source {spec!r}; expected usb, usb:SERIAL, tcp://HOST:PORT or "
                                 "an event file")


__all__ = ["DvEventSource", "EventFilePlayback", "EventPacket", "FramePacket", "KinectDevice", "KinectPlayback", "SequencePlayback",
           "SourceEnd", "SourceThread", "dv_store", "sigint_sets", "events_from_dv", "open_event_source", "open_kinect"]
