"""``rgbde record``: the Kinect and the event camera to one recording folder, clocks mapped online.

A recording folder ``REC/`` holds

* ``kinect.mkv``: the Kinect captures (a file source: the captures it
  delivered, remuxed; a device: libk4arecord through pyk4a);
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
import time
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.live.clock import OnlineClockFit, RigClock
from rgbde.live.sources import EventPacket, FramePacket, SourceEnd, SourceThread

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


def record(kinect, events, rig_path: Path, rig_data: dict, out: Path, *, seconds: float | None = None,
           log=print) -> dict:
    """Record ``kinect`` (a Kinect source) and ``events`` (a ``DvEventSource``) into the folder ``out``."""
    from rgbde.live.writers import Aedat4Writer, remux_kinect
    from rgbde.recordings.rig_file import parse_rig

    rig = parse_rig(rig_data, source=str(rig_path))
    check_serials(rig_data, kinect_serial=kinect.serial, event_camera=events.camera_name, where=str(rig_path))
    ev_cam = rig.cameras["event"]
    if tuple(events.sensor_size) != tuple(ev_cam.size):
        raise InputError(rig_path, f"event camera is {ev_cam.width}x{ev_cam.height} but {events.description} "
                                   f"sends {events.sensor_size[0]}x{events.sensor_size[1]}")
    if kinect.kind not in ("kinect", "device"):
        raise InputError("--kinect", "record needs the Kinect device or a Kinect .mkv")
    out.mkdir(parents=True, exist_ok=True)
    fits = {"kinect": OnlineClockFit("kinect"), "events": OnlineClockFit("events")}
    clock = RigClock(fits["kinect"], fits["events"], offset_us=rig.sync.offset_us)
    aedat = Aedat4Writer(out / RECORDING_FILES["events"], events.sensor_size, events.camera_name)
    device_writer = None
    if kinect.kind == "device":
        device_writer = kinect.record_to(out / RECORDING_FILES["kinect"])
    q: queue.Queue = queue.Queue()
    threads = [SourceThread("kinect", kinect, q).start(), SourceThread("events", events, q).start()]
    log(f"recording {kinect.path} and {events.description}; Ctrl-C stops")
    frames_t: list[int] = []
    n_events, stop_reason, stop_error = 0, "", False
    wall0 = time.perf_counter()
    try:
        while True:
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
            if isinstance(item, FramePacket):
                fits["kinect"].add(item.device_t_us, item.host_t_us)
                frames_t.append(item.device_t_us)
                if device_writer is not None:
                    device_writer.write(item)
            elif isinstance(item, EventPacket):
                fits["events"].add(int(item.events["t"][-1]), item.host_t_us)
                aedat.write(item)
                n_events += len(item.events)
    except KeyboardInterrupt:
        stop_reason = "interrupted (Ctrl-C)"
    finally:
        for th in threads:
            th.join()
        # what arrived before the sources stopped
        while True:
            try:
                name, item = q.get_nowait()
            except queue.Empty:
                break
            if isinstance(item, EventPacket):
                fits["events"].add(int(item.events["t"][-1]), item.host_t_us)
                aedat.write(item)
                n_events += len(item.events)
        aedat.close()
        if device_writer is not None:
            device_writer.close()
    n_packets = None
    if kinect.kind == "kinect":
        n_packets = remux_kinect(kinect.path, out / RECORDING_FILES["kinect"],
                                 kinect.delivered_file_t_us if frames_t else None)
    offset_us = None
    if frames_t and clock.ready():
        offset_us = int(np.median([clock.event_us(t) - t for t in frames_t]))
    clock_doc = {"source": "rgbde record", "stopped": stop_reason, "stopped_on_error": stop_error,
                 "num_frames": len(frames_t), "num_events": int(n_events), "kinect": str(kinect.path),
                 "kinect_serial": kinect.serial, "events": events.description, "event_camera": events.camera_name,
                 "frame_device_t_us": [int(t) for t in frames_t], "frame_to_event_offset_us": offset_us,
                 "rig_sync": rig.sync.to_dict(), **clock.to_dict()}
    (out / RECORDING_FILES["clock"]).write_text(json.dumps(clock_doc, indent=2) + "\n")
    rig_out = dict(rig_data)
    if rig.sync.offset_us is None and offset_us is not None:
        rig_out["sync"] = {"offset_us": offset_us}
    (out / RECORDING_FILES["rig"]).write_text(json.dumps(rig_out, indent=2) + "\n")
    summary = {"out": str(out), "num_frames": len(frames_t), "num_events": int(n_events),
               "kinect_packets": n_packets, "stopped": stop_reason, "stopped_on_error": stop_error,
               "frame_to_event_offset_us": offset_us, "clock_rule": clock.rule}
    return summary


__all__ = ["RECORDING_FILES", "check_serials", "is_recording", "record", "recording_inputs"]
