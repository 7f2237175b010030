"""``inspect_recording``: a JSON-able summary of a recording file, for ``rgbde inspect``."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import s_from_us


def inspect_recording(path: str | os.PathLike) -> dict | None:
    """Summary of an Azure Kinect ``.mkv``, an AEDAT 4 file, a DSEC-style event ``.h5``,
    an RPG text event file or a ``fevents.npz``; None for anything else (folders,
    rgbde sequence ``.h5`` files), which ``rgbde inspect`` reads as a sequence.

    Reads the whole file once without decoding images (counting frames and
    events); bad files raise ``InputError`` naming them.
    """
    path = Path(path)
    if path.is_dir():
        return None
    suffix = path.suffix.lower()
    if suffix == ".mkv":
        return inspect_mkv(path)
    if suffix == ".aedat4":
        from rgbde.recordings.aedat4 import summarise_aedat4

        return summarise_aedat4(path)
    if suffix in (".h5", ".hdf5"):
        from rgbde.recordings.dsec_h5 import is_event_h5, summarise_event_h5

        return summarise_event_h5(path) if is_event_h5(path) else None
    if suffix == ".txt":
        return _summarise_stream(path, "rpg-text")
    if suffix == ".npz" and path.name != "frames.npz":
        from rgbde.errors import NUMPY_READ_ERRORS

        try:
            with np.load(path, allow_pickle=False) as data:
                shapes = [data[k].shape for k in data.files]
        except NUMPY_READ_ERRORS:
            return None
        if len(shapes) == 1 and len(shapes[0]) == 2 and 4 in shapes[0]:
            return _summarise_stream(path, "paper-npz")
    return None


def inspect_mkv(path: str | os.PathLike) -> dict:
    """Tracks, frame counts, device and file timestamps, tags and the parsed factory calibration."""
    from rgbde.geometry import mm_from_m
    from rgbde.recordings.mkv import KinectRecording

    rec = KinectRecording(path)
    counts = rec.count()
    tracks = {}
    for name, track in rec.tracks.items():
        d = track.to_dict()
        d.update(counts[name])
        if name == "imu":
            d["count_is"] = "samples"
        tracks[name] = d
    video = [counts[n] for n in ("color", "depth", "ir") if n in counts and counts[n]["count"]]
    first = min((c["t_first_us"] for c in video), default=None)
    last = max((c["t_last_us"] for c in video), default=None)
    n_captures = sum(1 for _ in rec.captures(decode=False)) if video else 0
    summary = {
        "format": "azure-kinect-mkv",
        "path": str(rec.path),
        "size_bytes": rec.path.stat().st_size,
        "device_serial": rec.tags.get("K4A_DEVICE_SERIAL_NUMBER"),
        "color_mode": rec.color_mode,
        "depth_mode": rec.depth_mode,
        "fps": rec.fps,
        "start_offset_us": rec.start_offset_us,
        "depth_delay_us": rec.depth_delay_us,
        "timestamps": "t_*_us: device time (SDK); file_t_*_us: Matroska time = device time - start_offset_us",
        "num_captures": n_captures,
        "t_first_us": first,
        "t_last_us": last,
        "duration_s": None if first is None else float(s_from_us(last - first)),
        "tracks": tracks,
        "tags": {k: v for k, v in rec.tags.items() if k.startswith("K4A_")},
        "calibration": None,
    }
    if not rec.has_calibration:
        summary["calibration_error"] = "no calibration.json attachment"
        return summary
    try:
        cal = rec.calibration
        d = cal.to_dict(rec.color_mode or "720p", rec.depth_mode or "nfov_unbinned")
    except InputError as exc:
        summary["calibration_error"] = exc.problem
        return summary
    T = np.asarray(d["T_rgb_depth"])
    d["T_rgb_depth_translation_mm"] = mm_from_m(T[:3, 3]).tolist()
    d["convention"] = "T_rgb_depth maps depth-camera points to colour-camera points [m], OpenCV axes"
    summary["calibration"] = d
    return summary


def _summarise_stream(path: Path, fmt: str) -> dict:
    """Count, time span and pixel range of a streamed or npz event file (one pass)."""
    from rgbde.recordings.event_files import open_events

    src = open_events(path)
    n, t_first, t_last, x_max, y_max, n_pos = 0, None, None, -1, -1, 0
    packets = src.packets() if hasattr(src, "packets") else [src.slice(0, len(src))]
    for ev in packets:
        if ev.size == 0:
            continue
        n += ev.size
        t_first = int(ev["t"][0]) if t_first is None else t_first
        t_last = int(ev["t"][-1])
        x_max, y_max = max(x_max, int(ev["x"].max())), max(y_max, int(ev["y"].max()))
        n_pos += int((ev["p"] > 0).sum())
    span = float(s_from_us(t_last - t_first)) if n else 0.0
    size = getattr(src, "sensor_size", None)
    return {"format": fmt, "path": str(path), "num_events": n, "t_first_us": t_first, "t_last_us": t_last,
            "duration_s": span, "event_rate_per_s": n / span if span > 0 else None,
            "sensor_size": None if size is None else list(size),
            "pixel_max": None if not n else [x_max, y_max], "positive_fraction": n_pos / n if n else None}


__all__ = ["inspect_mkv", "inspect_recording"]
