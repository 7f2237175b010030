"""A Kinect recording plus an event recording -> one rgbde ``Sequence`` on disk.

``convert_recording(kinect.mkv, events.aedat4, rig.json, out)``:

1. opens and checks everything before writing anything: the MKV (COLOR and
   DEPTH tracks), the rig file (cameras missing from it come from the MKV's
   factory calibration, ``rig_file``), the event file (its sensor must be the
   rig's event camera), the optional poses (one per capture);
2. pairs the clocks (``pair_clocks``): frame i gets the event-clock time
   ``device_t_us[i] + offset_us``, plus ``drift_ppm * 1e-6 * (device_t_us[i] -
   ref_device_us)`` when the rig file's sync gives the drift (``rgbde calibrate
   sync --imu``): the frames are put on the event clock (the sequence's time
   base), the events keep their own timestamps;
3. streams the captures: colour (RGB uint8) as is, depth corrected (if the rig
   has a depth correction) and registered into the colour camera with a
   z-buffer (``DepthRegistration``), then the events and the APS frames;
4. writes ``out`` atomically: an rgbde ``.h5`` file (streamed, bounded memory)
   or a paper-layout folder (any other name; built in memory, as that layout's
   ``frames.npz`` is one array).

Only captures holding both a colour and a depth frame become frames.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import US_PER_S
from rgbde.io.sequence import H5_SUFFIXES, EVENT_CHUNK, Sequence, check_poses
from rgbde.recordings.rig_file import RigFile, SyncSpec, load_rig_file


# --------------------------------------------------------------------------- clocks


def pair_clocks(first_device_t_us: int, spec: SyncSpec, *, recording_fps: float | None, events_t0_us: int | None,
                pulses_us: np.ndarray | None = None, where: str = "sync") -> dict:
    """The offset from Kinect device time to event time, and how it was found.

    ``spec.offset_us`` is used as given. Otherwise the paper's rule:
    ``delta = spec.delta_frames`` or ``floor(t0 * fps)`` (``paper_offset``) with
    ``t0 = first_device_t_us``; the first frame pairs with sync pulse ``delta``,
    whose event time is ``pulses_us[delta]`` when the event file recorded the
    pulses, else ``event_t0 + delta / fps`` with ``event_t0 = spec.event_t0_us``
    or the first event's time (the DAVIS starts on pulse 0).

    Returns a JSON-able dict with at least ``offset_us``.
    """
    from rgbde.calib.sync import paper_offset

    t0 = int(first_device_t_us)
    if spec.offset_us is not None:
        out = {"rule": "offset", "offset_us": int(spec.offset_us)}
        if spec.drift_ppm is not None:
            out.update(rule="offset and drift", drift_ppm=float(spec.drift_ppm),
                       ref_device_us=int(spec.ref_device_us or 0))
        return out
    fps = spec.fps or recording_fps
    if not fps:
        raise InputError(where, "no frame rate: give sync.fps in the rig file (the recording does not say)")
    delta = spec.delta_frames if spec.delta_frames is not None else paper_offset(t0, fps)
    out = {"rule": "paper", "fps": float(fps), "delta_frames": int(delta), "first_device_t_us": t0}
    if spec.event_t0_us is None and pulses_us is not None and len(pulses_us) > 0:
        if delta >= len(pulses_us):
            raise InputError(where, f"delta = {delta} frames but the event file holds only {len(pulses_us)} sync "
                                    "pulses (external triggers); give sync.offset_us or sync.delta_frames")
        anchor = int(pulses_us[delta])
        out.update(pulse_source="event-file triggers", num_pulses=int(len(pulses_us)))
    else:
        if spec.event_t0_us is not None:
            event_t0, source = int(spec.event_t0_us), "sync.event_t0_us"
        elif events_t0_us is not None:
            event_t0, source = int(events_t0_us), "first event"
        else:
            raise InputError(where, "no events and no sync.event_t0_us: cannot place the sync pulses")
        anchor = event_t0 + round(delta * US_PER_S / float(fps))
        out.update(pulse_source=source, event_t0_us=event_t0)
    out["anchor_us"] = anchor
    out["offset_us"] = anchor - t0
    return out


def frame_event_times(device_t_us, sync: dict) -> np.ndarray:
    """Kinect device times (N,) [us] -> their event-clock times (int64), by ``pair_clocks``' result ``sync``."""
    spec = SyncSpec(offset_us=int(sync["offset_us"]), drift_ppm=sync.get("drift_ppm"),
                    ref_device_us=sync.get("ref_device_us"))
    return spec.event_time_us(device_t_us)


# --------------------------------------------------------------------------- poses


def load_poses(path: str | os.PathLike, n: int) -> np.ndarray:
    """Ground-truth poses ``T_rgb_obj`` (n, 4, 4) [m], OpenCV axes, from ``.npy``.

    Accepts (n, 4, 4) float poses in rgbde's convention, or the paper's
    ``poses.npy`` (n, 6) ``[t (m), rotation vector (deg)]`` in OpenGL axes
    (converted by ``rgbde.io.paper_layout.poses_from_paper``).
    """
    from rgbde.io.paper_layout import load_npy, poses_from_paper

    path = Path(path)
    raw = load_npy(path)
    if raw.ndim == 2 and raw.shape[1] == 6:
        T = poses_from_paper(raw, path)
    elif raw.ndim == 3 and raw.shape[1:] == (4, 4):
        T = raw.astype(np.float64)
    else:
        raise InputError(path, f"poses must be (N, 4, 4) T_rgb_obj or the paper's (N, 6), got shape {raw.shape}")
    if T.shape[0] != n:
        raise InputError(path, f"holds {T.shape[0]} poses, but the recording has {n} captures with colour and depth")
    return check_poses(T, n, str(path))


# --------------------------------------------------------------------------- convert


def _refuse_existing(out: Path, overwrite: bool) -> None:
    if overwrite or not out.exists():
        return
    if out.is_dir() and not any(out.iterdir()):
        return
    raise InputError(out, "already exists; pass overwrite=True (--overwrite) to replace it")


def convert_recording(kinect: str | os.PathLike, events: str | os.PathLike, rig: str | os.PathLike | RigFile,
                      out: str | os.PathLike, *, poses: str | os.PathLike | None = None, overwrite: bool = False,
                      max_frames: int | None = None, with_aps: bool = True, log=None) -> dict:
    """Build a sequence from a Kinect MKV and an event file; returns a JSON-able summary.

    ``out``: ``*.h5`` / ``*.hdf5`` -> rgbde HDF5 (streamed), anything else -> a
    paper-layout folder. ``max_frames`` keeps the first captures only.
    ``with_aps`` copies the APS frames of an AEDAT 4 file when their size is the
    event camera's. ``log(str)`` receives progress lines.
    """
    from rgbde.recordings.aedat4 import Aedat4Events, SYNC_TRIGGER_SOURCES, read_aedat4_triggers
    from rgbde.recordings.event_files import open_events
    from rgbde.recordings.mkv import KinectRecording
    from rgbde.recordings.registration import registration_for

    say = log or (lambda _msg: None)
    out = Path(out)
    layout = "h5" if out.suffix.lower() in H5_SUFFIXES else "paper"
    _refuse_existing(out, overwrite)
    if max_frames is not None and max_frames < 1:
        raise InputError("max_frames", f"must be >= 1, got {max_frames}")

    # ---- 1. open and check everything
    rec = KinectRecording(kinect)
    rec.require("color", "depth")
    rig_file = rig if isinstance(rig, RigFile) else load_rig_file(rig)
    resolved = rig_file.resolve(rec)
    for name, cam, track in (("rgb", resolved.rgb_camera, rec.tracks["color"]),
                             ("depth", resolved.depth_camera, rec.tracks["depth"])):
        if cam.size != (track.width, track.height):
            raise InputError(rig_file.source, f"{name} camera is {cam.width}x{cam.height} but the recording's "
                                              f"{track.name.upper()} track is {track.width}x{track.height}")
    source = open_events(events, sensor_size=resolved.event_camera.size)
    n_events = len(source)  # scans (and checks) the whole event file once
    t_range = source.t_range
    caps = [c for c in rec.captures(("color", "depth"), decode=False) if c.color is not None and c.depth is not None]
    if not caps:
        raise InputError(rec.path, "holds no capture with both a colour and a depth frame")
    n_complete = len(caps)
    T_rgb_obj = None if poses is None else load_poses(poses, n_complete)
    if max_frames is not None:
        caps = caps[:max_frames]
        T_rgb_obj = None if T_rgb_obj is None else T_rgb_obj[:max_frames]
    device_t = np.array([c.color.t_us for c in caps], dtype=np.int64)

    # ---- 2. clocks
    pulses = None
    if isinstance(source, Aedat4Events) and rig_file.sync.offset_us is None and rig_file.sync.event_t0_us is None:
        trig = read_aedat4_triggers(source.path, sources=SYNC_TRIGGER_SOURCES)
        pulses = trig["t"] if trig.size else None
    sync = pair_clocks(int(device_t[0]), rig_file.sync, recording_fps=rec.fps,
                       events_t0_us=t_range[0] if n_events else None, pulses_us=pulses, where=rig_file.source)
    frame_t = frame_event_times(device_t, sync)
    drift = (f" + {sync['drift_ppm']:g} ppm * (device time - {sync['ref_device_us']} us)" if "drift_ppm" in sync
             else "")
    say(f"{len(caps)} frames, {n_events} events; event time = Kinect device time + {sync['offset_us']} us{drift}")

    # ---- 3. what goes with the frames
    registration = registration_for(resolved.depth_camera, resolved.rgb_camera, resolved.T_rgb_depth)
    correction = resolved.depth_correction
    meta = {
        "source": "rgbde convert",
        "kinect": str(rec.path), "events": str(Path(events)), "rig": rig_file.source,
        "kinect_serial": rec.tags.get("K4A_DEVICE_SERIAL_NUMBER", ""),
        "color_mode": rec.color_mode, "depth_mode": rec.depth_mode, "fps": rec.fps,
        "sync": sync, "kinect_device_t_us": device_t.tolist(),
        "captures_skipped": int(sum(1 for _ in rec.captures(("color", "depth"), decode=False)) - n_complete),
        "depth": "registered to the rgb camera (z-buffer), metres",
        "depth_correction": None if correction is None else correction.to_dict(),
    }

    def frames():
        n = 0
        for cap in rec.captures(("color", "depth")):
            if cap.color is None or cap.depth is None:
                continue
            if n >= len(caps):
                return
            depth = cap.depth.image if correction is None else correction.apply(cap.depth.image)
            yield cap.color.image, registration(depth), int(frame_t[n])
            n += 1
            if n % 30 == 0:
                say(f"  frame {n} / {len(caps)}")

    def aps_frames():
        if not (with_aps and isinstance(source, Aedat4Events)):
            return
        from rgbde.recordings.aedat4 import iter_aedat4_frames

        last = None
        for t, img in iter_aedat4_frames(source.path):
            if img.shape != (resolved.event_camera.height, resolved.event_camera.width):
                return
            if last is not None and t <= last:
                continue  # the sequence needs strictly increasing APS times
            last = t
            yield t, img

    # ---- 4. write
    if layout == "h5":
        from rgbde.io.h5_layout import H5SequenceWriter

        with H5SequenceWriter(out, rgb_camera=resolved.rgb_camera, event_camera=resolved.event_camera,
                              T_event_rgb=resolved.T_event_rgb, meta=meta, overwrite=overwrite) as writer:
            for i, (rgb, depth, t) in enumerate(frames()):
                writer.add_frame(rgb, depth, np.int64(t), None if T_rgb_obj is None else T_rgb_obj[i])
            if hasattr(source, "packets"):  # streamed formats: one pass, packet by packet
                for packet in source.packets():
                    writer.add_events(packet)
            else:
                for i0 in range(0, n_events, EVENT_CHUNK):
                    writer.add_events(source.slice(i0, i0 + EVENT_CHUNK))
            n_aps = 0
            for t, img in aps_frames():
                writer.add_aps(img, np.int64(t))
                n_aps += 1
    else:
        from rgbde.io.paper_layout import save_paper_sequence
        from rgbde.io.sequence import read_all_events

        rgb_list, depth_list = [], []
        for rgb, depth, _t in frames():
            rgb_list.append(rgb)
            depth_list.append(depth)
        aps = list(aps_frames())
        n_aps = len(aps)
        seq = Sequence(
            rgb=np.stack(rgb_list), depth=np.stack(depth_list), frame_t_us=frame_t,
            events=read_all_events(source), rgb_camera=resolved.rgb_camera, event_camera=resolved.event_camera,
            T_event_rgb=resolved.T_event_rgb, T_rgb_obj=T_rgb_obj,
            aps=np.stack([a for _, a in aps]) if aps else None,
            aps_t_us=np.array([t for t, _ in aps], dtype=np.int64) if aps else None, meta=meta)
        save_paper_sequence(seq, out, overwrite=overwrite)
    summary = {"out": str(out), "layout": layout, "num_frames": int(len(caps)), "num_events": int(n_events),
               "num_aps_frames": int(n_aps), "frame_t_us": [int(frame_t[0]), int(frame_t[-1])], "sync": sync,
               "rgb_size": list(resolved.rgb_camera.size), "event_size": list(resolved.event_camera.size)}
    say(f"wrote {out} ({layout}: {len(caps)} frames, {n_events} events, {n_aps} APS frames)")
    return summary


def convert_events(src: str | os.PathLike, out: str | os.PathLike, *, sensor_size: tuple[int, int] | None = None,
                   overwrite: bool = False) -> dict:
    """Convert an event file to another format (by ``out``'s suffix), streaming where the formats allow."""
    from rgbde.recordings.event_files import open_events, write_events

    source = open_events(src, sensor_size=sensor_size)
    size = getattr(source, "sensor_size", None) or sensor_size
    n = len(source)
    write_events(source, out, sensor_size=size, overwrite=overwrite)
    return {"out": str(out), "num_events": int(n), "t_range_us": list(source.t_range),
            "sensor_size": None if size is None else list(size)}


__all__ = ["convert_events", "convert_recording", "frame_event_times", "load_poses", "pair_clocks"]
