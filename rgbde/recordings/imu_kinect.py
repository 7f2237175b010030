"""The Azure Kinect IMU (the ``IMU`` track of a k4arecorder ``.mkv``) as ``ImuSamples``; Kinect recordings from arrays.

Reading goes through ``rgbde.recordings.mkv.KinectRecording.imu`` (PyAV demuxes
the track; each block holds 40-byte samples: accelerometer time [ns], acc
[m/s^2] x3, gyroscope time [ns], gyro [rad/s] x3), so there is one parser of the
format. Here the samples become the container the IMU sync uses
(``rgbde.calib.imu_sync.ImuSamples``): the **gyroscope** timestamps on the
Kinect **device clock** [us], angular velocity [rad/s], acceleration [m/s^2].

``write_kinect_mkv`` writes what ``simulate calibration`` needs: a COLOR track
(MJPG) and an IMU track from arrays, and the factory calibration as the
``calibration.json`` attachment (``rgbde.calib.kinect_factory.kinect_calibration_json``),
through rgbde's one Matroska writer (``rgbde.recordings.mkv_write.K4aMkvWriter``),
so the file is laid out as libk4arecord lays out its recordings and the SDK's
playback opens it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import ns_from_us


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


def _check_imu(path: Path, imu_t_us, gyro_rad_s, acc_m_s2) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(imu_t_us)
    gyro, acc = np.asarray(gyro_rad_s, np.float64), np.asarray(acc_m_s2, np.float64)
    if t.ndim != 1 or gyro.shape != (t.size, 3) or acc.shape != (t.size, 3):
        raise InputError(path, f"IMU samples need imu_t_us (N,), gyro (N, 3) and acc (N, 3); got {t.shape}, "
                               f"{gyro.shape}, {acc.shape}")
    if t.size and (t.dtype.kind not in "iu" or np.any(np.diff(t) < 0)):
        raise InputError(path, "IMU sample times must be integer microseconds in non-decreasing order")
    return t.astype(np.int64), gyro, acc


def _check_calibration(path: Path, calibration_json) -> None:
    """``InputError`` naming ``path`` unless ``calibration_json`` is ``calibration.json`` text rgbde's parser reads."""
    from rgbde.calib.kinect_factory import parse_kinect_calibration

    if not isinstance(calibration_json, (bytes, bytearray)):
        raise InputError(path, f"calibration_json must be the calibration.json text as bytes, got "
                               f"{type(calibration_json).__name__}")
    try:
        data = json.loads(bytes(calibration_json).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(path, f"calibration_json is not JSON text ({exc})") from None
    try:
        parse_kinect_calibration(data, source="calibration_json")
    except InputError as exc:
        raise InputError(path, str(exc)) from None


def write_kinect_mkv(path: str | os.PathLike, *, frames: list, imu_t_us: np.ndarray, gyro_rad_s: np.ndarray,
                     acc_m_s2: np.ndarray, start_offset_us: int = 0, imu_block: int = 8,
                     calibration_json: bytes | None = None) -> Path:
    """A Kinect recording ``.mkv`` with COLOR and IMU tracks, as libk4arecord writes one; returns ``path``.

    Args:
        frames: [(device t_us, (H, W, 3) uint8 RGB)], one size; written as MJPG (JPEG quality 95) at those
            times, in a track whose frame period is 30 fps (the SDK's playback needs one of 5, 15 or 30 fps,
            and takes the frames' times as they are).
        imu_t_us: (N,) integer device times [us] of the IMU samples, non-decreasing (accelerometer and
            gyroscope at the same time).
        gyro_rad_s: (N, 3) angular velocity [rad/s]; acc_m_s2: (N, 3) acceleration [m/s^2] (stored as float32).
        start_offset_us: the device time of the file's start (tag ``K4A_START_OFFSET_NS``); block times are
            device times minus it and must not be negative.
        imu_block: samples per IMU block (laced, at most ``MAX_LACED_FRAMES``), each block at its first
            sample's time, lasting until the next block's.
        calibration_json: the device's ``calibration.json`` text, attached as libk4arecord attaches it (tag
            ``K4A_CALIBRATION_FILE``), where the SDK's ``k4a_playback_get_calibration`` and rgbde's
            ``KinectRecording.calibration`` find it; checked by rgbde's parser first. None: no calibration.

    The file is written atomically (a temporary sibling renamed at the end). Bad input is an ``InputError``
    naming ``path``.
    """
    import cv2

    from rgbde import __version__
    from rgbde.io.atomic import atomic_write_path
    from rgbde.recordings.mkv import _IMU_RAW
    from rgbde.recordings.mkv_write import (FRAME_PERIOD_NS, MAX_LACED_FRAMES, K4aAttachment, K4aMkvWriter,
                                            K4aTrack, new_uid)

    path = Path(path)
    if not frames:
        raise InputError(path, "a Kinect recording needs at least one colour frame")
    shape = np.shape(frames[0][1])
    if len(shape) != 3 or shape[2] != 3 or any(np.shape(img) != shape or np.asarray(img).dtype != np.uint8
                                               for _, img in frames):
        raise InputError(path, f"colour frames must all be (H, W, 3) uint8 RGB of one size; the first is {shape}")
    if not 1 <= int(imu_block) <= MAX_LACED_FRAMES:
        raise InputError(path, f"imu_block is {imu_block}; an IMU block holds 1 to {MAX_LACED_FRAMES} samples")
    imu_t_us, gyro_rad_s, acc_m_s2 = _check_imu(path, imu_t_us, gyro_rad_s, acc_m_s2)
    if calibration_json is not None:
        _check_calibration(path, calibration_json)
    start = int(start_offset_us)
    h, w = shape[:2]

    blocks = []  # (file t_us, 0 colour / 1 IMU, data, duration_us)
    for t, img in frames:
        ok, jpg = cv2.imencode(".jpg", np.ascontiguousarray(np.asarray(img)[..., ::-1]),
                               [cv2.IMWRITE_JPEG_QUALITY, 95])
        if not ok:
            raise InputError(path, "cannot encode a colour frame as JPEG")
        blocks.append((int(t) - start, 0, jpg.tobytes(), None))
    raw = np.zeros(imu_t_us.size, dtype=_IMU_RAW)
    raw["acc_t_ns"] = raw["gyro_t_ns"] = ns_from_us(imu_t_us)
    raw["acc"], raw["gyro"] = acc_m_s2, gyro_rad_s
    period_us = int(np.median(np.diff(imu_t_us))) if raw.size > 1 else 0
    for i in range(0, raw.size, int(imu_block)):
        j = min(i + int(imu_block), raw.size)
        # a block lasts until the next one starts; the last, its samples' span and one more period
        duration = int(imu_t_us[j] - imu_t_us[i]) if j < raw.size else int(imu_t_us[j - 1] - imu_t_us[i]) + period_us
        blocks.append((int(imu_t_us[i]) - start, 1, raw[i:j].tobytes(), duration))
    if min(b[0] for b in blocks) < 0:
        raise InputError(path, f"a frame or IMU sample comes before the file's start ({start} us device time)")
    blocks.sort(key=lambda b: (b[0], b[1]))

    colour_uid = new_uid()
    imu_uid = new_uid({colour_uid})
    tracks = [K4aTrack("COLOR", colour_uid, "MJPG", w, h, FRAME_PERIOD_NS[30], f"MJPG_{h}P"),
              K4aTrack("IMU", imu_uid, mode="ON")]
    attachments = [] if calibration_json is None else [
        K4aAttachment("calibration.json", bytes(calibration_json), new_uid({colour_uid, imu_uid}),
                      tag=("K4A_CALIBRATION_FILE", "calibration.json"))]
    with atomic_write_path(path) as tmp, K4aMkvWriter(
            tmp, tracks, tags=[("K4A_START_OFFSET_NS", str(int(ns_from_us(start))))], attachments=attachments,
            title="rgbde simulate calibration", writing_app=f"rgbde-{__version__}") as out:
        for t, kind, data, duration in blocks:
            out.write("IMU" if kind else "COLOR", t, data, duration)
    return path


__all__ = ["read_kinect_imu", "write_kinect_mkv"]
