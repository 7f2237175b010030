"""Reference outputs of the Azure Kinect SDK (libk4a through pyk4a), and rgbde's outputs compared with them.

Two commands, in two environments (docs/live.md, "Cross-checks against the
Azure Kinect SDK"):

* ``write`` runs the SDK on a Kinect recording and stores what it computes in a
  small ``.npz``; by default on the shipped ``tests/data/kinect/pyk4a_recording.mkv``
  into ``tests/data/kinect/sdk_reference.npz``, which ``tests/test_kinect_sdk.py``
  checks rgbde against. It needs pyk4a, which does not run in rgbde's
  environment (``pyk4a-bundle`` 1.5.0 is built against numpy 1), and the SDK's
  depth-to-colour transformation needs an OpenGL context (the depth engine
  opens one through GLX). Without a GPU or display, Mesa's software renderer
  under a virtual X server does::

      python3.11 -m venv sdk-venv && sdk-venv/bin/pip install "numpy<2" "pyk4a-bundle==1.5.0"
      apt-get install xvfb              # Debian: Xvfb and xvfb-run; Mesa's llvmpipe is already there
      xvfb-run -a env LIBGL_ALWAYS_SOFTWARE=1 sdk-venv/bin/python scripts/sdk_reference.py write \\
          [--mkv REC.mkv --out REF.npz]

* ``compare`` (in rgbde's environment) reads the same recording with rgbde and
  prints, as JSON, what differs from the reference: frames, timestamps, IMU,
  modes, calibration, the pixel mapping, and the per-pixel statistics of the
  registered depth (``registration_stats``). Exit 1 when anything that must be
  identical is not::

      python scripts/sdk_reference.py compare [--mkv REC.mkv --ref REF.npz]

What ``write`` stores, all in the SDK's own units (depth in mm as uint16, times
in us, extrinsic translation in mm; ``compare`` converts):

* ``playback``: the SDK playback's view of the file (JSON): configuration,
  length, and per capture the device timestamps [us] and SHA-256 of the colour
  (the MJPG bytes), depth and IR (uint16 images) buffers; the IMU samples;
* ``color_K``/``color_dist``/``depth_K``/``depth_dist``: the SDK's intrinsics in
  the recording's modes (OpenCV layout k1 k2 p1 p2 k3 k4 k5 k6, as pyk4a's
  ``get_distortion_coefficients`` gives them), and ``R_color_depth`` (3, 3),
  ``t_color_depth_mm`` (3,): depth-camera points -> colour-camera points;
* ``map_depth_px`` (n, 2), ``map_color_px`` (n, 2): a grid of depth pixels at
  ``MAP_DEPTH_MM`` through ``k4a_calibration_2d_to_3d`` (depth -> colour
  camera) and ``k4a_calibration_3d_to_2d`` (colour), NaN where the SDK calls
  the pixel invalid;
* ``transformed_<input>`` (H, W) uint16 [mm]: ``k4a_transformation_depth_image_to_color_camera``
  of the first ``--captures`` depth frames (``capture0``, ... = pyk4a's
  ``capture.transformed_depth``) and of two synthetic depth maps, ``plane``
  (1000 mm everywhere) and ``step`` (a wall at 2000 mm, a square at 500 mm in
  front of it); the synthetic inputs are not stored but rebuilt by
  ``synthetic_depth_mm``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MKV = ROOT / "tests" / "data" / "kinect" / "pyk4a_recording.mkv"
REF = ROOT / "tests" / "data" / "kinect" / "sdk_reference.npz"
#: Depth of the pixel-mapping grid [mm].
MAP_DEPTH_MM = 1000.0
#: The pixel-mapping grid: every MAP_STEP_PX-th depth pixel in both directions.
MAP_STEP_PX = 32


#: The synthetic inputs of the registration check.
SCENES = ("plane", "step")


def synthetic_depth_mm(scene: str, height: int, width: int) -> np.ndarray:
    """A synthetic depth map (height, width) uint16 [mm] of the depth camera: ``plane`` or ``step``."""
    depth = np.full((height, width), 2000 if scene == "step" else 1000, np.uint16)
    if scene == "step":
        depth[height // 2 - 80:height // 2 + 80, width // 2 - 100:width // 2 + 100] = 500
    elif scene != "plane":
        raise ValueError(f"unknown scene {scene!r}")
    return depth



def _sha256(buffer) -> str | None:
    return None if buffer is None else hashlib.sha256(np.ascontiguousarray(buffer).tobytes()).hexdigest()


# --------------------------------------------------------------------------- write (the SDK's environment)


def write(mkv: Path, out: Path, n_transformed: int) -> str:
    """Run the SDK on ``mkv`` and store its outputs in ``out``; returns a one-line summary."""
    import pyk4a
    from pyk4a import CalibrationType, PyK4APlayback
    from pyk4a.module import k4a_module
    from pyk4a.transformation import depth_image_to_color_camera

    playback = PyK4APlayback(mkv)
    playback.open()
    calibration = playback.calibration
    config = {k: (v.name if hasattr(v, "name") else v) for k, v in playback.configuration.items()}
    captures, transformed, depth_shape = [], {}, None
    while True:
        try:
            cap = playback.get_next_capture()
        except EOFError:
            break
        color, depth, ir = cap.color, cap.depth, cap.ir
        captures.append({"color_t_us": None if color is None else cap.color_timestamp_usec,
                         "depth_t_us": None if depth is None else cap.depth_timestamp_usec,
                         "ir_t_us": None if ir is None else cap.ir_timestamp_usec,
                         "color_sha256": _sha256(color), "depth_sha256": _sha256(depth), "ir_sha256": _sha256(ir),
                         "color_bytes": None if color is None else int(color.size)})
        if depth is not None:
            depth_shape = depth.shape
            if len(transformed) < n_transformed:  # a copy: pyk4a's arrays wrap the SDK's buffers
                transformed[f"capture{len(captures) - 1}"] = np.array(cap.transformed_depth, np.uint16)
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
    info = {"pyk4a": getattr(pyk4a, "__version__", "1.5.0"), "configuration": config, "length_us": playback.length,
            "captures": captures, "imu": imu, "map_depth_mm": MAP_DEPTH_MM}
    playback.close()
    if depth_shape is None:
        raise SystemExit(f"{mkv}: no depth frame, nothing to transform")
    for scene in SCENES:
        transformed[scene] = np.array(depth_image_to_color_camera(synthetic_depth_mm(scene, *depth_shape),
                                                                  calibration, True), np.uint16)
    rotation, translation_mm = k4a_module.calibration_get_extrinsics(
        calibration._calibration_handle, calibration.thread_safe, CalibrationType.DEPTH, CalibrationType.COLOR)
    depth_px, color_px = [], []
    for v in range(0, depth_shape[0], MAP_STEP_PX):
        for u in range(0, depth_shape[1], MAP_STEP_PX):
            depth_px.append((u, v))
            try:
                p = calibration.convert_2d_to_3d((float(u), float(v)), MAP_DEPTH_MM, CalibrationType.DEPTH,
                                                 CalibrationType.COLOR)
                color_px.append(calibration.convert_3d_to_2d(p, CalibrationType.COLOR))
            except ValueError:  # outside the SDK's valid region of the lens model
                color_px.append((np.nan, np.nan))
    np.savez_compressed(
        out, playback=np.array(json.dumps(info, sort_keys=True)),
        color_K=calibration.get_camera_matrix(CalibrationType.COLOR),
        color_dist=calibration.get_distortion_coefficients(CalibrationType.COLOR),
        depth_K=calibration.get_camera_matrix(CalibrationType.DEPTH),
        depth_dist=calibration.get_distortion_coefficients(CalibrationType.DEPTH),
        R_color_depth=np.asarray(rotation, np.float64).reshape(3, 3),
        t_color_depth_mm=np.asarray(translation_mm, np.float64).reshape(3),
        map_depth_px=np.asarray(depth_px, np.float64), map_color_px=np.asarray(color_px, np.float64),
        **{f"transformed_{k}": v for k, v in transformed.items()})
    return f"wrote {out} ({out.stat().st_size} bytes): {len(captures)} capture(s), {len(imu)} IMU sample(s)"


# --------------------------------------------------------------------------- compare (rgbde's environment)


def registration_stats(ours_m: np.ndarray, sdk_mm: np.ndarray) -> dict:
    """Per-pixel comparison of rgbde's registered depth (H, W) [m] with the SDK's transformed depth (H, W) [mm].

    Returns ``median_mm``/``p99_mm``: the absolute difference over the pixels
    both measure (``both``, a fraction of all pixels); ``other_surface``: the
    fraction of those differing by more than 5 cm (the other surface won at a
    depth edge); ``ours_only``/``sdk_only``: the fractions of all pixels valid
    in one only; ``signed_median_mm``: rgbde minus the SDK.
    """
    from rgbde.geometry.conventions import m_from_mm, mm_from_m

    sdk = m_from_mm(np.asarray(sdk_mm, np.float64))
    ours = np.asarray(ours_m, np.float64)
    both = (ours > 0) & (sdk > 0)
    signed_mm = mm_from_m(ours[both] - sdk[both])
    diff_mm = np.abs(signed_mm)
    return {"median_mm": float(np.median(diff_mm)), "p99_mm": float(np.percentile(diff_mm, 99)),
            "other_surface": float(np.mean(diff_mm > 50.0)), "both": float(both.mean()),
            "ours_only": float(np.mean((ours > 0) & (sdk == 0))), "sdk_only": float(np.mean((sdk > 0) & (ours == 0))),
            "signed_median_mm": float(np.median(signed_mm))}


def compare(mkv: Path, ref: Path) -> dict:
    """rgbde's reading and registration of ``mkv`` against the SDK's outputs in ``ref`` (``write``).

    Returns a report: ``mismatches`` (what must be identical and is not: frames,
    timestamps, IMU samples, modes; empty when all agree), ``captures``,
    ``calibration`` (the largest differences: ``K_px``, ``dist``, ``R``,
    ``t_m`` [m]), ``mapping_px`` (the largest distance between rgbde's and the
    SDK's colour pixel of a depth pixel at ``MAP_DEPTH_MM``; ``mapping_points``,
    ``mapping_invalid``: those the SDK calls invalid) and ``registration``
    (``registration_stats`` per input: ``capture0``..., ``plane``, ``step``).
    """
    from rgbde.geometry.conventions import m_from_mm, mm_from_m
    from rgbde.recordings import KinectRecording, registration_for

    data = np.load(ref)
    info = json.loads(str(data["playback"]))
    rec = KinectRecording(mkv)
    mismatches = []
    colour = (hashlib.sha256(bytes(p)).hexdigest() for _, p in rec._packets(("color",)))  # the MJPG bytes
    depths = {}
    n = 0
    for n, (cap, sdk) in enumerate(zip(rec.captures(), info["captures"]), start=1):
        i = cap.index
        for name in ("color", "depth", "ir"):
            frame = getattr(cap, name)
            t = None if frame is None else frame.t_us
            if t != sdk[f"{name}_t_us"]:
                mismatches.append(f"capture {i}: {name} at {t} us, the SDK's at {sdk[f'{name}_t_us']} us")
            if frame is None:
                continue
            if name == "color":
                got = next(colour, None)
            elif name == "depth":
                got = _sha256(np.rint(mm_from_m(frame.image.astype(np.float64))).astype(np.uint16))
                if f"transformed_capture{i}" in data.files:
                    depths[f"capture{i}"] = frame.image
            else:
                got = _sha256(frame.image)
            if got != sdk[f"{name}_sha256"]:
                mismatches.append(f"capture {i}: {name} frame differs from the SDK's")
    counted = sum(1 for _ in rec.captures(decode=False))
    if counted != len(info["captures"]) or n != counted:
        mismatches.append(f"{counted} captures, the SDK's playback {len(info['captures'])}")
    imu = rec.imu()
    if len(imu) != len(info["imu"]):
        mismatches.append(f"{len(imu)} IMU samples, the SDK's playback {len(info['imu'])}")
    for k, (got, sdk) in enumerate(zip(imu, info["imu"])):
        if ((int(got["acc_t_us"]), int(got["gyro_t_us"])) != (sdk["acc_t_us"], sdk["gyro_t_us"])
                or not np.array_equal(got["acc"], np.float32(sdk["acc_m_s2"]))
                or not np.array_equal(got["gyro"], np.float32(sdk["gyro_rad_s"]))):
            mismatches.append(f"IMU sample {k} differs from the SDK's")
    cfg = info["configuration"]
    for what, got, sdk in (("start offset [us]", rec.start_offset_us, cfg["start_timestamp_offset_usec"]),
                           ("depth delay [us]", rec.depth_delay_us, cfg["depth_delay_off_color_usec"]),
                           ("colour mode", rec.color_mode, cfg["color_resolution"].removeprefix("RES_").lower()),
                           ("depth mode", rec.depth_mode, cfg["depth_mode"].lower()),
                           ("frame rate [Hz]", rec.fps, float(cfg["camera_fps"].removeprefix("FPS_")))):
        if got != sdk:
            mismatches.append(f"{what} {got}, the SDK's {sdk}")
    rgb, dep, T = rec.rgb_camera, rec.depth_camera, rec.T_rgb_depth
    calibration = {
        "K_px": float(max(np.abs(rgb.K - data["color_K"]).max(), np.abs(dep.K - data["depth_K"]).max())),
        "dist": float(max(np.abs(rgb.opencv_distortion() - data["color_dist"]).max(),
                          np.abs(dep.opencv_distortion() - data["depth_dist"]).max())),
        "R": float(np.abs(T[:3, :3] - data["R_color_depth"]).max()),
        "t_m": float(np.abs(T[:3, 3] - m_from_mm(data["t_color_depth_mm"])).max())}
    depth_px, colour_px = data["map_depth_px"], data["map_color_px"]
    ok = np.isfinite(colour_px[:, 0])
    p_depth = dep.unproject(depth_px[ok], np.full(int(ok.sum()), m_from_mm(info["map_depth_mm"])))
    uv = rgb.project(p_depth @ T[:3, :3].T + T[:3, 3])
    registration = registration_for(dep, rgb, T)
    for scene in SCENES:
        depths[scene] = m_from_mm(synthetic_depth_mm(scene, dep.height, dep.width).astype(np.float64))
    return {"mkv": str(mkv), "reference": str(ref), "captures": counted, "mismatches": mismatches,
            "calibration": calibration, "mapping_px": float(np.linalg.norm(uv - colour_px[ok], axis=1).max()),
            "mapping_points": int(len(ok)), "mapping_invalid": int((~ok).sum()),
            "registration": {k: registration_stats(registration(z), data[f"transformed_{k}"])
                             for k, z in depths.items()}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    w = sub.add_parser("write", help="run the SDK (pyk4a) and store its outputs")
    w.add_argument("--mkv", type=Path, default=MKV, help="Kinect recording (default: the shipped one)")
    w.add_argument("--out", type=Path, default=REF, help="reference .npz to write")
    w.add_argument("--captures", type=int, default=3, help="depth frames transformed by the SDK (default 3)")
    c = sub.add_parser("compare", help="rgbde's reader and registration against a reference (JSON report)")
    c.add_argument("--mkv", type=Path, default=MKV, help="Kinect recording (default: the shipped one)")
    c.add_argument("--ref", type=Path, default=REF, help="reference .npz that write made")
    args = parser.parse_args(argv)
    if args.command == "write":
        print(write(args.mkv, args.out, args.captures))
        return 0
    report = compare(args.mkv, args.ref)
    print(json.dumps(report, indent=1))
    return 1 if report["mismatches"] else 0


if __name__ == "__main__":
    sys.exit(main())
