"""The Azure Kinect IMU (the ``IMU`` track of a k4arecorder ``.mkv``) as ``ImuSamples``; and a small Kinect-like writer.

Reading goes through ``rgbde.recordings.mkv.KinectRecording.imu`` (PyAV demuxes
the track; each block holds 40-byte samples: accelerometer time [ns], acc
[m/s^2] x3, gyroscope time [ns], gyro [rad/s] x3), so there is one parser of the
format. Here the samples become the container the IMU sync uses
(``rgbde.calib.imu_sync.ImuSamples``): the **gyroscope** timestamps on the
Kinect **device clock** [us], angular velocity [rad/s], acceleration [m/s^2].

``write_kinect_mkv`` writes what ``simulate calibration`` needs and FFmpeg cannot
mux (the IMU track's codec ``S_K4A/IMU``): a Matroska file with a COLOR track
(MJPEG) and an IMU track, microsecond timestamps, as k4arecorder lays them out.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np

from rgbde.errors import InputError


def read_kinect_imu(path: str | os.PathLike):
    """``ImuSamples`` of the Kinect recording ``path``; ``InputError`` naming it when it has no IMU samples."""
    from rgbde.calib.imu_sync import ImuSamples
    from rgbde.recordings.mkv import KinectRecording

    rec = KinectRecording(path)
    if "imu" not in rec.tracks:
        raise InputError(path, "has no IMU track (record with the IMU on: k4arecorder --imu ON)")
    raw = rec.imu()
    if raw.size == 0:
        raise InputError(path, "its IMU track holds no samples")
    order = np.argsort(raw["gyro_t_us"], kind="stable")
    raw = raw[order]
    return ImuSamples(t_us=raw["gyro_t_us"].astype(np.int64), gyro_rad_s=raw["gyro"].astype(np.float64),
                      acc_m_s2=raw["acc"].astype(np.float64), clock="kinect device", source=str(path))


# --------------------------------------------------------------------------- writing


def _ebml_id(i: int) -> bytes:
    return i.to_bytes((i.bit_length() + 7) // 8, "big")


def _size(n: int) -> bytes:
    """The shortest EBML size field for ``n`` (all-ones values are reserved for "unknown")."""
    k = 1
    while n >= (1 << (7 * k)) - 1:
        k += 1
    return (n | (1 << (7 * k))).to_bytes(k, "big")


def _el(i: int, payload: bytes) -> bytes:
    return _ebml_id(i) + _size(len(payload)) + payload


def _uint(i: int, v: int) -> bytes:
    return _el(i, int(v).to_bytes(max(1, (int(v).bit_length() + 7) // 8), "big"))


def _str(i: int, s: str) -> bytes:
    return _el(i, s.encode("utf-8"))


def _simple_tag(name: str, value: str) -> bytes:
    return _el(0x67C8, _str(0x45A3, name) + _str(0x4487, value))


IMU_RAW = np.dtype([("acc_t_ns", "<u8"), ("acc", "<f4", (3,)), ("gyro_t_ns", "<u8"), ("gyro", "<f4", (3,))])


def write_kinect_mkv(path: str | os.PathLike, *, frames: list, imu_t_us: np.ndarray, gyro_rad_s: np.ndarray,
                     acc_m_s2: np.ndarray, start_offset_us: int = 0, imu_block: int = 8) -> Path:
    """A Kinect-like ``.mkv``: COLOR (``frames``: [(device t_us, (H, W, 3) uint8 RGB)], MJPEG) and IMU tracks.

    IMU samples (``imu_t_us`` (N,) device times, gyro (N, 3) rad/s, acc (N, 3) m/s^2)
    go in blocks of ``imu_block``, each at its first sample's time. Block times are
    file times (device time - ``start_offset_us``, tag ``K4A_START_OFFSET_NS``).
    """
    import cv2

    path = Path(path)
    if not frames:
        raise InputError(path, "a Kinect recording needs at least one colour frame")
    h, w = frames[0][1].shape[:2]
    info = _uint(0x2AD7B1, 1000) + _str(0x4D80, "rgbde") + _str(0x5741, "rgbde simulate calibration")
    colour = _el(0xAE, _uint(0xD7, 1) + _uint(0x73C5, 1001) + _uint(0x83, 1) + _str(0x86, "V_MJPEG")
                 + _str(0x536E, "COLOR") + _uint(0x9C, 0) + _el(0xE0, _uint(0xB0, w) + _uint(0xBA, h)))
    imu = _el(0xAE, _uint(0xD7, 2) + _uint(0x73C5, 1002) + _uint(0x83, 0x11) + _str(0x86, "S_K4A/IMU")
              + _str(0x536E, "IMU") + _uint(0x9C, 0))
    tracks = _el(0x1654AE6B, colour + imu)
    tags = _el(0x1254C367,
               _el(0x7373, _el(0x63C0, b"") + _simple_tag("K4A_START_OFFSET_NS", str(int(start_offset_us) * 1000)))
               + _el(0x7373, _el(0x63C0, _uint(0x63C5, 1001)) + _simple_tag("K4A_COLOR_MODE", f"MJPG_{h}P"))
               + _el(0x7373, _el(0x63C0, _uint(0x63C5, 1002)) + _simple_tag("K4A_IMU_MODE", "ON")))
    blocks = []  # (file t_us, track, payload)
    for t, img in frames:
        ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(img[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise InputError(path, "cannot encode a colour frame as JPEG")
        blocks.append((int(t) - start_offset_us, 1, jpg.tobytes()))
    imu_t_us = np.asarray(imu_t_us, np.int64)
    raw = np.zeros(imu_t_us.size, dtype=IMU_RAW)
    raw["acc_t_ns"] = raw["gyro_t_ns"] = imu_t_us * 1000
    raw["acc"], raw["gyro"] = acc_m_s2, gyro_rad_s
    for k in range(0, raw.size, imu_block):
        blocks.append((int(imu_t_us[k]) - start_offset_us, 2, raw[k:k + imu_block].tobytes()))
    blocks.sort(key=lambda b: (b[0], b[1]))
    clusters, i = [], 0
    while i < len(blocks):
        t0 = blocks[i][0]
        body = _uint(0xE7, t0)
        while i < len(blocks) and blocks[i][0] - t0 < 30_000:  # relative block times are int16 [us]
            t, track, payload = blocks[i]
            body += _el(0xA3, bytes([0x80 | track]) + struct.pack(">h", t - t0) + b"\x80" + payload)
            i += 1
        clusters.append(_el(0x1F43B675, body))
    segment = _el(0x1549A966, info) + tracks + tags + b"".join(clusters)
    header = _el(0x1A45DFA3, _uint(0x4286, 1) + _uint(0x42F7, 1) + _uint(0x42F2, 4) + _uint(0x42F3, 8)
                 + _str(0x4282, "matroska") + _uint(0x4287, 4) + _uint(0x4285, 2))
    with open(path, "wb") as f:
        f.write(header + _el(0x18538067, segment))
    return path


__all__ = ["read_kinect_imu", "write_kinect_mkv"]
