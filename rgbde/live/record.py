"""``rgbde record``: the Kinect and the event camera to one recording folder, clocks mapped online.

A recording folder ``REC/`` holds

* ``kinect.mkv``: the Kinect captures (a file source: the captures it
  delivered, copied as libk4arecord lays out its files, ``remux_kinect``; a
  device: libk4arecord through ``rgbde.live.k4a_ctypes``), read by the SDK,
  FFmpeg and rgbde;
* ``events.aedat4``: the events, as dv-processing's writer writes them;
* ``clock.json``: the online fits of both device clocks against the host
  clock (``rgbde.live.clock``), the frame -> event-clock rule and offset, the
  frame and event counts and why the recording stopped;
* ``rig.json``: the rig file given, with ``sync.offset_us`` = the offset the
  clocks gave when the rig had none calibrated; so
  ``rgbde convert --kinect REC/ --out seq.h5`` pairs the frames as they were
  recorded (``recording_inputs``).

The recording stops at ``seconds``, on Ctrl-C (SIGINT), or when a source ends
or disappears; the files written up to then are finished (the MKV remuxed,
the AEDAT 4 index written) and the reason is in ``clock.json``.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.live.clock import OnlineClockFit, RigClock
from rgbde.live.sources import EventPacket, FramePacket, SourceEnd, SourceThread, sigint_sets

RECORDING_FILES = {"kinect": "kinect.mkv", "events": "events.aedat4", "clock": "clock.json", "rig": "rig.json"}


def is_recording(path) -> bool:
    """True for a folder ``rgbde record`` wrote (it has ``clock.json`` and ``kinect.mkv``)."""
    p = Path(path)
    return p.is_dir() and (p / RECORDING_FILES["clock"]).is_file() and (p / RECORDING_FILES["kinect"]).is_file()


def recording_inputs(path) -> dict:
    """The files of a recording folder: ``{"kinect", "events", "rig", "clock"}`` paths; InputError if one is missing."""
    p = Path(path)
    out = {k: p / name for k, name in RECORDING_FILES.items()}
    missing = [str(v.name) for v in out.values() if not v.is_file()]
    if missing:
        raise InputError(p, f"is not a complete rgbde recording (missing {', '.join(missing)})")
    return out


def check_serials(rig_data: dict, *, kinect_serial: str, event_camera: str, where: str) -> None:
    """Refuse a rig whose ``serials`` (optional: ``{"kinect": ..., "event": ...}``) are not the cameras'."""
    serials = rig_data.get("serials") or {}
    for key, got in (("kinect", kinect_serial), ("event", event_camera)):
        want = serials.get(key)
        if want and got and str(want) not in str(got):
            raise InputError(where, f"was calibrated for {key} camera {want}, but the one attached is {got}")


class LiveRecorder:
    """Writes a recording folder from the packets of a live run: ``frame``/``events`` as they arrive,
    ``finish`` at the end (remux, clock.json, rig.json); ``rgbde record`` and ``rgbde track --live --record``."""

    def __init__(self, out: Path, kinect, events, clock: RigClock, rig_data: dict, rig_sync):
        from rgbde.live.writers import Aedat4Writer

        if kinect.kind not in ("kinect", "device"):
            raise InputError("--kinect", "a recording needs the Kinect device or a Kinect .mkv as the source")
        out.mkdir(parents=True, exist_ok=True)
        self.out, self.kinect, self.source, self.clock = out, kinect, events, clock
        self.rig_data, self.rig_sync = rig_data, rig_sync
        self.aedat = Aedat4Writer(out / RECORDING_FILES["events"], events.sensor_size, events.camera_name)
        self.device_writer = kinect.record_to(out / RECORDING_FILES["kinect"]) if kinect.kind == "device" else None
        self.frames_t: list[int] = []
        self.last_file_t_us: int | None = None  # a file source's last capture taken
        self.num_events = 0

    def frame(self, packet: FramePacket) -> None:
        self.frames_t.append(packet.device_t_us)
        if packet.file_t_us is not None:
            self.last_file_t_us = packet.file_t_us
        if self.device_writer is not None:
            self.device_writer.write(packet)

    def events(self, packet: EventPacket) -> None:
        self.aedat.write(packet)
        self.num_events += len(packet.events)

    def finish(self, stop_reason: str, stop_error: bool) -> dict:
        from rgbde.live.writers import remux_kinect

        self.aedat.close()
        if self.device_writer is not None:
            self.device_writer.close()
        n_packets = None
        if self.kinect.kind == "kinect":
            n_packets = remux_kinect(self.kinect.path, self.out / RECORDING_FILES["kinect"],
                                     self.last_file_t_us)
        offset_us = None
        if self.frames_t and self.clock.ready():
            offset_us = int(np.median([self.clock.event_us(t) - t for t in self.frames_t]))
        doc = {"source": "rgbde record", "stopped": stop_reason, "stopped_on_error": stop_error,
               "num_frames": len(self.frames_t), "num_events": int(self.num_events), "kinect": str(self.kinect.path),
               "kinect_serial": self.kinect.serial, "events": self.source.description,
               "event_camera": self.source.camera_name, "frame_device_t_us": [int(t) for t in self.frames_t],
               "frame_to_event_offset_us": offset_us, "rig_sync": self.rig_sync.to_dict(), **self.clock.to_dict()}
        (self.out / RECORDING_FILES["clock"]).write_text(json.dumps(doc, indent=2) + "\n")
        rig_out = dict(self.rig_data)
        if self.rig_sync.offset_us is None and offset_us is not None:
            rig_out["sync"] = {"offset_us": offset_us}
        (self.out / RECORDING_FILES["rig"]).write_text(json.dumps(rig_out, indent=2) + "\n")
        return {"out": str(self.out), "num_frames": len(self.frames_t), "num_events": int(self.num_events),
                "kinect_packets": n_packets, "stopped": stop_reason, "stopped_on_error": stop_error,
                "frame_to_event_offset_us": offset_us, "clock_rule": self.clock.rule}


def check_rig_against(rig_path: Path, rig_data: dict, kinect, events):
    """The parsed rig (``RigFile``), checked against the sources: serials, event sensor size."""
    from rgbde.recordings.rig_file import parse_rig

    rig = parse_rig(rig_data, source=str(rig_path))
    check_serials(rig_data, kinect_serial=kinect.serial, event_camera=events.camera_name, where=str(rig_path))
    ev_cam = rig.cameras["event"]
    if tuple(events.sensor_size) != tuple(ev_cam.size):
        raise InputError(rig_path, f"event camera is {ev_cam.width}x{ev_cam.height} but {events.description} "
                                   f"sends {events.sensor_size[0]}x{events.sensor_size[1]}")
    return rig


def record(kinect, events, rig_path: Path, rig_data: dict, out: Path, *, seconds: float | None = None,
           log=print) -> dict:
    """Record ``kinect`` (a Kinect source) and ``events`` (a ``DvEventSource``) into the folder ``out``."""
    rig = check_rig_against(rig_path, rig_data, kinect, events)
    clock = RigClock(OnlineClockFit("kinect"), OnlineClockFit("events"), sync=rig.sync)
    recorder = LiveRecorder(out, kinect, events, clock, rig_data, rig.sync)
    q: queue.Queue = queue.Queue()
    threads = [SourceThread("kinect", kinect, q).start(), SourceThread("events", events, q).start()]
    log(f"recording {kinect.path} and {events.description}; Ctrl-C stops")
    stop_reason, stop_error = "", False
    wall0 = time.perf_counter()

    def take(item) -> None:
        if isinstance(item, FramePacket):
            clock.kinect.add(item.device_t_us, item.host_t_us)
            recorder.frame(item)
        elif isinstance(item, EventPacket):
            clock.events.add(int(item.events["t"][-1]), item.host_t_us)
            recorder.events(item)

    interrupted = threading.Event()
    with sigint_sets(interrupted):
        try:
            while True:
                if interrupted.is_set():
                    stop_reason = "interrupted (Ctrl-C)"
                    break
                if seconds is not None and time.perf_counter() - wall0 >= seconds:
                    stop_reason = f"{seconds:g} s recorded"
                    break
                try:
                    name, item = q.get(timeout=0.05)
                except queue.Empty:
                    continue
                if isinstance(item, SourceEnd):
                    stop_reason, stop_error = f"{name}: {item.reason}", item.error
                    break
                take(item)
        finally:
            for th in threads:
                th.join()
            while True:  # what arrived before the sources stopped
                try:
                    _, item = q.get_nowait()
                except queue.Empty:
                    break
                take(item)
        return recorder.finish(stop_reason, stop_error)


__all__ = ["RECORDING_FILES", "LiveRecorder", "check_rig_against", "check_serials", "is_recording", "record",
           "recording_inputs"]
