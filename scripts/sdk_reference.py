"""Reference outputs of the Azure Kinect SDK (libk4a 1.4.2 through pyk4a) for rgbde's cross-checks.

Writes ``tests/data/kinect/sdk_reference.npz``, which ``tests/test_kinect_sdk.py``
compares with rgbde's MKV reader and depth registration (docs/live.md,
"Cross-checks against the Azure Kinect SDK"). Everything is stored in the
SDK's own units (depth in mm as uint16, times in us, extrinsic translation in
mm); the tests convert.

This script is not part of rgbde and does not run in rgbde's environment:
``pyk4a-bundle`` 1.5.0 is built against numpy 1, and the SDK's depth-to-colour
transformation needs an OpenGL context (the depth engine creates one through
GLX). On a machine without a GPU or display, Mesa's software renderer under a
virtual X server does::

    python3.11 -m venv /tmp/sdkvenv && /tmp/sdkvenv/bin/pip install "numpy<2" "pyk4a-bundle==1.5.0"
    apt-get install xvfb                       # Debian: Xvfb and xvfb-run; Mesa's llvmpipe is already there
    xvfb-run -a env LIBGL_ALWAYS_SOFTWARE=1 /tmp/sdkvenv/bin/python scripts/sdk_reference.py

What it stores, for the shipped recording ``tests/data/kinect/pyk4a_recording.mkv``:

* ``playback``: the SDK playback's view of the file (JSON): configuration,
  length, and per capture the device timestamps [us] and SHA-256 of the colour
  (the MJPG bytes), depth and IR (uint16 images) buffers; the IMU samples;
* ``color_K``/``color_dist``/``depth_K``/``depth_dist``: the SDK's intrinsics in
  the recording's modes (OpenCV layout k1 k2 p1 p2 k3 k4 k5 k6, as pyk4a's
  ``get_distortion_coefficients`` gives them), and ``R_color_depth`` (3, 3),
  ``t_color_depth_mm`` (3,): depth-camera points -> colour-camera points;
* ``map_depth_px`` (n, 2), ``map_color_px`` (n, 2): depth pixels at
  ``MAP_DEPTH_MM`` through ``k4a_calibration_2d_to_3d`` (depth -> colour
  camera) and ``k4a_calibration_3d_to_2d`` (colour), NaN where the SDK calls
  the pixel invalid;
* ``transformed_<scene>`` (720, 1280) uint16 [mm]: ``k4a_transformation_depth_image_to_color_camera``
  of the recording's depth frame (``capture``, = pyk4a's ``capture.transformed_depth``) and of two
  synthetic depth maps, ``plane`` (1000 mm everywhere) and ``step`` (a wall at 2000 mm, a square at
  500 mm in front of it); the synthetic inputs are not stored but rebuilt by ``synthetic_depth_mm``,
  here and in the test.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MKV = ROOT / "tests" / "data" / "kinect" / "pyk4a_recording.mkv"
OUT = ROOT / "tests" / "data" / "kinect" / "sdk_reference.npz"
#: Depth of the pixel-mapping grid [mm].
MAP_DEPTH_MM = 1000.0
#: The pixel-mapping grid: every MAP_STEP_PX-th depth pixel in both directions.
MAP_STEP_PX = 32


def synthetic_depth_mm(scene: str, height: int = 576, width: int = 640) -> np.ndarray:
    """The synthetic depth maps (height, width) uint16 [mm] given to the SDK (the test builds the same)."""
    depth = np.full((height, width), 2000 if scene == "step" else 1000, np.uint16)
    if scene == "step":
        depth[height // 2 - 80:height // 2 + 80, width // 2 - 100:width // 2 + 100] = 500
    elif scene != "plane":
        raise ValueError(f"unknown scene {scene!r}")
    return depth


def _sha256(buffer) -> str | None:
    return None if buffer is None else hashlib.sha256(np.ascontiguousarray(buffer).tobytes()).hexdigest()


def main() -> int:
    import pyk4a
    from pyk4a import CalibrationType, PyK4APlayback
    from pyk4a.module import k4a_module
    from pyk4a.transformation import depth_image_to_color_camera

    playback = PyK4APlayback(MKV)
    playback.open()
    calibration = playback.calibration
    config = {k: (v.name if hasattr(v, "name") else v) for k, v in playback.configuration.items()}
    captures, transformed = [], {}
    while True:
        try:
            cap = playback.get_next_capture()
        except EOFError:
            break
        captures.append({"color_t_us": cap.color_timestamp_usec, "depth_t_us": cap.depth_timestamp_usec,
                         "ir_t_us": cap.ir_timestamp_usec, "color_sha256": _sha256(cap.color),
                         "depth_sha256": _sha256(cap.depth), "ir_sha256": _sha256(cap.ir),
                         "depth_shape": list(cap.depth.shape), "ir_shape": list(cap.ir.shape),
                         "color_bytes": int(cap.color.size)})
        if not transformed:
            transformed["capture"] = np.array(cap.transformed_depth, np.uint16)  # a copy: pyk4a's
            # arrays wrap the SDK's buffers
    playback.seek(0)
    imu = []
    while True:
        try:
            s = playback.get_next_imu_sample()
        except EOFError:
            break
        if s is None:
            break
        imu.append({"acc_t_us": s["acc_timestamp"], "gyro_t_us": s["gyro_timestamp"],
                    "acc_m_s2": list(s["acc_sample"]), "gyro_rad_s": list(s["gyro_sample"]),
                    "temperature_c": None if np.isnan(s["temperature"]) else s["temperature"]})
    for scene in ("plane", "step"):
        transformed[scene] = np.array(depth_image_to_color_camera(synthetic_depth_mm(scene), calibration, True),
                                      np.uint16)
    rotation, translation_mm = k4a_module.calibration_get_extrinsics(
        calibration._calibration_handle, calibration.thread_safe, CalibrationType.DEPTH, CalibrationType.COLOR)
    depth_px, color_px = [], []
    for v in range(0, 576, MAP_STEP_PX):
        for u in range(0, 640, MAP_STEP_PX):
            depth_px.append((u, v))
            try:
                p = calibration.convert_2d_to_3d((float(u), float(v)), MAP_DEPTH_MM, CalibrationType.DEPTH,
                                                 CalibrationType.COLOR)
                color_px.append(calibration.convert_3d_to_2d(p, CalibrationType.COLOR))
            except ValueError:  # outside the SDK's valid region of the lens model
                color_px.append((np.nan, np.nan))
    playback_info = {"pyk4a": getattr(pyk4a, "__version__", "1.5.0"), "configuration": config,
                     "length_us": playback.length, "captures": captures, "imu": imu,
                     "map_depth_mm": MAP_DEPTH_MM}
    playback.close()
    np.savez_compressed(
        OUT, playback=np.array(json.dumps(playback_info, sort_keys=True)),
        color_K=calibration.get_camera_matrix(CalibrationType.COLOR),
        color_dist=calibration.get_distortion_coefficients(CalibrationType.COLOR),
        depth_K=calibration.get_camera_matrix(CalibrationType.DEPTH),
        depth_dist=calibration.get_distortion_coefficients(CalibrationType.DEPTH),
        R_color_depth=np.asarray(rotation, np.float64).reshape(3, 3),
        t_color_depth_mm=np.asarray(translation_mm, np.float64).reshape(3),
        map_depth_px=np.asarray(depth_px, np.float64), map_color_px=np.asarray(color_px, np.float64),
        **{f"transformed_{k}": v for k, v in transformed.items()})
    print(f"wrote {OUT} ({OUT.stat().st_size} bytes): {len(captures)} capture(s), {len(imu)} IMU sample(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
