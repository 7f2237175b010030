"""The DAVIS IMU (the ``imus`` stream of an AEDAT 4 file) as ``ImuSamples``.

DV stores each sample with its timestamp [us, the DAVIS clock], the
accelerometer in **g** and the gyroscope in **deg/s** (``dv::IMU``); here they
become m/s^2 and rad/s (``rgbde.geometry.conventions``). The file is decoded in
one pass through ``aedat.Decoder`` (``rgbde.recordings.aedat4``), one packet at a
time.
"""

from __future__ import annotations

import os

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import rad_from_deg

#: Standard gravity [m/s^2]: DV's accelerometer unit g.
STANDARD_GRAVITY_M_S2 = 9.80665


def read_aedat4_imu(path: str | os.PathLike):
    """``ImuSamples`` of every IMU stream of ``path`` sorted by time; ``InputError`` naming it when it has none."""
    from rgbde.calib.imu_sync import ImuSamples
    from rgbde.recordings.aedat4 import _decoder, _iterate, aedat4_streams, check_aedat4

    path = check_aedat4(path)
    if not any(s.type == "imus" for s in aedat4_streams(path)):
        raise InputError(path, "has no IMU stream (record with the DAVIS IMU enabled)")
    parts = []
    for packet in _iterate(path, _decoder(path)):
        if "imus" in packet:
            parts.append(packet["imus"])
    raw = np.concatenate(parts) if parts else None
    if raw is None or raw.size == 0:
        raise InputError(path, "its IMU stream holds no samples")
    raw = raw[np.argsort(raw["t"], kind="stable")]
    gyro = np.stack([raw[f"gyroscope_{a}"] for a in "xyz"], axis=1).astype(np.float64)
    acc = np.stack([raw[f"accelerometer_{a}"] for a in "xyz"], axis=1).astype(np.float64)
    return ImuSamples(t_us=raw["t"].astype(np.int64), gyro_rad_s=rad_from_deg(gyro),
                      acc_m_s2=acc * STANDARD_GRAVITY_M_S2, clock="davis", source=str(path))


__all__ = ["STANDARD_GRAVITY_M_S2", "read_aedat4_imu"]
