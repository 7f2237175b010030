"""rgbde's MKV reader and depth registration against the Azure Kinect SDK's own outputs.

The references were written by the SDK (libk4a 1.4.2, pyk4a-bundle 1.5.0) with
``scripts/sdk_reference.py`` into ``tests/data/kinect/sdk_reference.npz``
(provenance in that folder's README); the SDK itself does not load in rgbde's
environment (docs/live.md, "Cross-checks against the Azure Kinect SDK").
"""

from __future__ import annotations

import hashlib
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")

from rgbde.geometry.conventions import m_from_mm, mm_from_m  # noqa: E402
from rgbde.recordings import KinectRecording, registration_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "kinect"
REF = np.load(DATA / "sdk_reference.npz")
PLAYBACK = json.loads(str(REF["playback"]))


def _script():
    spec = importlib.util.spec_from_file_location("sdk_reference", ROOT / "scripts" / "sdk_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def rec():
    return KinectRecording(DATA / "pyk4a_recording.mkv")


def _sha256(array: np.ndarray | bytes) -> str:
    return hashlib.sha256(np.ascontiguousarray(array).tobytes()).hexdigest()


# --------------------------------------------------------------------------- the reader against SDK playback


def test_same_captures_timestamps_and_frame_data_as_sdk_playback(rec):
    caps = list(rec.captures())
    assert len(caps) == len(PLAYBACK["captures"])
    colour_packets = [bytes(p) for t, p in rec._packets(("color",))]  # the MJPG bytes, as the SDK hands them out
    for cap, ref, jpeg in zip(caps, PLAYBACK["captures"], colour_packets, strict=True):
        assert (cap.color.t_us, cap.depth.t_us, cap.ir.t_us) == (ref["color_t_us"], ref["depth_t_us"], ref["ir_t_us"])
        depth_mm = np.rint(mm_from_m(cap.depth.image.astype(np.float64))).astype(np.uint16)  # back to the raw frame
        assert list(depth_mm.shape) == ref["depth_shape"] and _sha256(depth_mm) == ref["depth_sha256"]
        assert cap.ir.image.dtype == np.uint16 and _sha256(cap.ir.image) == ref["ir_sha256"]
        assert len(jpeg) == ref["color_bytes"] and hashlib.sha256(jpeg).hexdigest() == ref["color_sha256"]
    cfg = PLAYBACK["configuration"]
    assert rec.start_offset_us == cfg["start_timestamp_offset_usec"]
    assert rec.depth_delay_us == cfg["depth_delay_off_color_usec"]
    assert (rec.color_mode, rec.depth_mode, rec.fps) == ("720p", "nfov_unbinned", 5.0)
    assert (cfg["color_resolution"], cfg["depth_mode"], cfg["camera_fps"]) == ("RES_720P", "NFOV_UNBINNED", "FPS_5")
    assert max(c.file_t_us for cap in caps for c in (cap.color, cap.depth, cap.ir)) == PLAYBACK["length_us"]


def test_same_imu_samples_as_sdk_playback(rec):
    imu = rec.imu()
    assert len(imu) == len(PLAYBACK["imu"])
    for got, ref in zip(imu, PLAYBACK["imu"], strict=True):
        assert (int(got["acc_t_us"]), int(got["gyro_t_us"])) == (ref["acc_t_us"], ref["gyro_t_us"])
        np.testing.assert_array_equal(got["acc"], np.float32(ref["acc_m_s2"]))  # the same float32 samples
        np.testing.assert_array_equal(got["gyro"], np.float32(ref["gyro_rad_s"]))


def test_same_calibration_as_the_sdk(rec):
    """Intrinsics in the recording's modes and the extrinsics, to the SDK's float32 precision."""
    for cam, K, dist in ((rec.rgb_camera, REF["color_K"], REF["color_dist"]),
                         (rec.depth_camera, REF["depth_K"], REF["depth_dist"])):
        np.testing.assert_allclose(cam.K, K, rtol=1e-7, atol=1e-5)  # same pixel-centre convention: no 0.5 px shift
        np.testing.assert_allclose(cam.opencv_distortion(), dist, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(rec.T_rgb_depth[:3, :3], REF["R_color_depth"], atol=1e-7)
    np.testing.assert_allclose(rec.T_rgb_depth[:3, 3], m_from_mm(REF["t_color_depth_mm"]), atol=1e-9)  # 1 nm


def test_depth_pixels_land_where_the_sdk_maps_them(rec):
    """k4a_calibration_2d_to_3d (depth) then 3d_to_2d (colour) on a grid of depth pixels at 1 m, against
    rgbde's unproject, T_rgb_depth and project: to 0.002 px (the SDK computes in float32)."""
    depth_px, colour_px = REF["map_depth_px"], REF["map_color_px"]
    assert np.isfinite(colour_px).all() and len(depth_px) == 360  # the SDK calls every grid pixel valid
    z = np.full(len(depth_px), m_from_mm(PLAYBACK["map_depth_mm"]))
    p_depth = rec.depth_camera.unproject(depth_px, z)
    T = rec.T_rgb_depth
    uv = rec.rgb_camera.project(p_depth @ T[:3, :3].T + T[:3, 3])
    assert np.abs(uv - colour_px).max() < 2e-3


# --------------------------------------------------------------------------- registration against transformed_depth


def registration_stats(ours_m: np.ndarray, sdk_mm: np.ndarray) -> dict:
    """Per-pixel comparison of rgbde's registered depth [m] with the SDK's transformed depth [mm].

    Returns the median / p99 absolute difference [mm] over the pixels both
    measure, the fraction of such pixels differing by more than 5 cm (the other
    surface won at a depth edge), and the fractions of all pixels valid in one
    only.
    """
    sdk = m_from_mm(sdk_mm.astype(np.float64))
    ours = ours_m.astype(np.float64)
    both = (ours > 0) & (sdk > 0)
    diff_mm = mm_from_m(np.abs(ours[both] - sdk[both]))
    return {"median_mm": float(np.median(diff_mm)), "p99_mm": float(np.percentile(diff_mm, 99)),
            "other_surface": float(np.mean(diff_mm > 50.0)), "both": float(both.mean()),
            "ours_only": float(np.mean((ours > 0) & (sdk == 0))), "sdk_only": float(np.mean((sdk > 0) & (ours == 0)))}


@pytest.fixture(scope="module")
def registered(rec):
    script = _script()
    reg = registration_for(rec.depth_camera, rec.rgb_camera, rec.T_rgb_depth)
    inputs = {"capture": next(rec.captures(("depth",))).depth.image}
    for scene in ("plane", "step"):
        inputs[scene] = m_from_mm(script.synthetic_depth_mm(scene).astype(np.float64)).astype(np.float32)
    return {scene: (reg(depth), REF[f"transformed_{scene}"]) for scene, depth in inputs.items()}


#: Bounds on ``registration_stats`` per scene; measured values in docs/live.md. The SDK rounds to whole mm
#: (median 0.25 mm on the planes), and its footprints stop at the depth pixels' centres where rgbde's reach
#: their corners (a one-pixel rim of "ours only" around every valid region).
BOUNDS = {
    "plane": {"median_mm": 0.3, "p99_mm": 0.7, "other_surface": 0.0, "ours_only": 0.003, "sdk_only": 0.0},
    "step": {"median_mm": 0.3, "p99_mm": 0.8, "other_surface": 0.0005, "ours_only": 0.004, "sdk_only": 0.0},
    "capture": {"median_mm": 0.7, "p99_mm": 8.0, "other_surface": 0.002, "ours_only": 0.012, "sdk_only": 1e-4},
}


@pytest.mark.parametrize("scene", sorted(BOUNDS))
def test_registration_agrees_with_sdk_transformed_depth(registered, scene):
    ours, sdk = registered[scene]
    assert ours.shape == sdk.shape == (720, 1280)
    stats = registration_stats(ours, sdk)
    for key, bound in BOUNDS[scene].items():
        assert stats[key] <= bound, (scene, key, stats)
    assert stats["both"] > 0.5


@pytest.mark.parametrize("scene", ["plane", "step"])
def test_pixels_only_rgbde_fills_are_a_rim_around_the_sdks(registered, scene):
    """Where rgbde has depth and the SDK has none, an SDK pixel with depth is at most 2 px away."""
    import cv2

    ours, sdk = registered[scene]
    distance_px = cv2.distanceTransform((sdk == 0).astype(np.uint8), cv2.DIST_L2, 5)
    assert distance_px[(ours > 0) & (sdk == 0)].max() <= 2.0
