"""Summary numbers of a sequence (what ``rgbde inspect`` prints).

Object speed is measured between consecutive ground-truth poses ``T_rgb_obj``
(RGB camera frame): translational speed is the motion of the object origin,
angular speed the angle of ``R_{i+1} R_i^T``; both are given per second and per
frame, which is how the paper bins its errors (mm/frame).
"""

from __future__ import annotations

import numpy as np

from rgbde.geometry import deg_from_rad, mm_from_m, rotation_angle, s_from_us
from rgbde.io.sequence import Sequence


def summary(values: np.ndarray) -> dict | None:
    """{"median", "p90", "max"} of a 1-D array as floats; None when empty."""
    values = np.asarray(values, dtype=np.float64)
    if values.size == 0:
        return None
    return {
        "median": float(np.median(values)),
        "p90": float(np.percentile(values, 90)),
        "max": float(values.max()),
    }


def pose_speeds(T_rgb_obj: np.ndarray, frame_t_us: np.ndarray) -> dict[str, np.ndarray]:
    """Per-interval object motion between consecutive poses.

    Args:
        T_rgb_obj: (N, 4, 4) poses [m].
        frame_t_us: (N,) timestamps [us], strictly increasing.

    Returns:
        (N - 1,) arrays: ``translation_m_per_s``, ``rotation_deg_per_s``,
        ``translation_mm_per_frame``, ``rotation_deg_per_frame``.
    """
    T = np.asarray(T_rgb_obj, dtype=np.float64)
    dt_s = s_from_us(np.diff(np.asarray(frame_t_us, dtype=np.int64)))
    step_m = np.linalg.norm(T[1:, :3, 3] - T[:-1, :3, 3], axis=-1)
    R_rel = T[1:, :3, :3] @ np.swapaxes(T[:-1, :3, :3], -1, -2)
    step_deg = deg_from_rad(rotation_angle(R_rel))
    return {
        "translation_m_per_s": step_m / dt_s,
        "rotation_deg_per_s": step_deg / dt_s,
        "translation_mm_per_frame": mm_from_m(step_m),
        "rotation_deg_per_frame": step_deg,
    }


def sequence_stats(seq: Sequence) -> dict:
    """Plain-JSON summary of a sequence.

    Keys: ``num_frames``, ``duration_s`` (first to last frame), ``frame_rate_hz``
    (mean; None for one frame), ``rgb_size`` and ``event_size`` ([width,
    height] px), ``num_events``, ``event_duration_s``, ``event_rate_per_s`` (None
    when the events span no time), ``num_aps_frames``, and ``speed``: None
    without poses, else one ``{"median", "p90", "max"}`` per key of
    ``pose_speeds``.
    """
    t = np.asarray(seq.frame_t_us, dtype=np.int64)
    n = int(t.shape[0])
    duration = float(s_from_us(t[-1] - t[0])) if n else 0.0
    source = seq.event_source
    t0, t1 = source.t_range
    n_events = len(source)
    event_span = float(s_from_us(t1 - 1 - t0)) if n_events else 0.0
    stats = {
        "num_frames": n,
        "duration_s": duration,
        "frame_rate_hz": (n - 1) / duration if n > 1 and duration > 0 else None,
        "rgb_size": [seq.rgb_camera.width, seq.rgb_camera.height],
        "event_size": [seq.event_camera.width, seq.event_camera.height],
        "num_events": n_events,
        "event_duration_s": event_span,
        "event_rate_per_s": n_events / event_span if event_span > 0 else None,
        "num_aps_frames": 0 if seq.aps_t_us is None else int(len(seq.aps_t_us)),
        "speed": None,
    }
    if seq.T_rgb_obj is not None and n > 1:
        stats["speed"] = {k: summary(v) for k, v in pose_speeds(seq.T_rgb_obj, t).items()}
    return stats
