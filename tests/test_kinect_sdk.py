"""rgbde's MKV reader and depth registration against the Azure Kinect SDK's own outputs.

The references were written by the SDK (libk4a 1.4.2, pyk4a-bundle 1.5.0) with
``scripts/sdk_reference.py write`` into ``tests/data/kinect/sdk_reference.npz``
(provenance in that folder's README); the SDK itself does not load in rgbde's
environment (docs/live.md, "Cross-checks against the Azure Kinect SDK"). The
comparison is the script's ``compare``, which a user with the hardware runs on
their own recordings; these tests bound its report on the shipped one.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")

from rgbde.geometry.conventions import m_from_mm  # noqa: E402
from rgbde.recordings import KinectRecording, registration_for  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests" / "data" / "kinect"
MKV = DATA / "pyk4a_recording.mkv"
REF = DATA / "sdk_reference.npz"


def _load_script():
    spec = importlib.util.spec_from_file_location("sdk_reference", ROOT / "scripts" / "sdk_reference.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


sdk_reference = _load_script()


@pytest.fixture(scope="module")
def report():
    return sdk_reference.compare(MKV, REF)


# --------------------------------------------------------------------------- the reader against SDK playback


def test_same_captures_timestamps_frames_imu_and_modes_as_sdk_playback(report):
    """Frames (SHA-256 of the MJPG packet and of the 16-bit depth and IR images), device timestamps,
    the IMU sample, start offset, depth delay, modes and frame rate: identical."""
    assert report["mismatches"] == []
    assert report["captures"] == 1
    info = json.loads(str(np.load(REF)["playback"]))
    cap = info["captures"][0]  # the reference is not vacuous: what the SDK said
    assert (cap["color_t_us"], cap["depth_t_us"], cap["ir_t_us"]) == (800_222, 800_222, 800_222)
    assert all(len(cap[f"{n}_sha256"]) == 64 for n in ("color", "depth", "ir"))
    assert len(info["imu"]) == 1 and info["length_us"] == 463_945


def test_compare_reports_what_differs(tmp_path):
    """A reference with one timestamp, one frame and one IMU value changed: three mismatches, exit 1."""
    data = dict(np.load(REF))
    info = json.loads(str(data["playback"]))
    info["captures"][0]["depth_t_us"] += 1
    info["captures"][0]["ir_sha256"] = "0" * 64
    info["imu"][0]["acc_m_s2"][0] += 0.01
    data["playback"] = np.array(json.dumps(info))
    bad = tmp_path / "bad.npz"
    np.savez_compressed(bad, **data)
    got = sdk_reference.compare(MKV, bad)["mismatches"]
    assert got == ["capture 0: depth at 800222 us, the SDK's at 800223 us", "capture 0: ir frame differs from the SDK's",
                   "IMU sample 0 differs from the SDK's"]
    assert sdk_reference.main(["compare", "--mkv", str(MKV), "--ref", str(bad)]) == 1


def test_same_calibration_as_the_sdk(report):
    """Intrinsics in the recording's modes and the extrinsics, to the SDK's float32 precision: the same
    pixel-centre convention (no 0.5 px shift)."""
    cal = report["calibration"]
    assert cal["K_px"] < 1e-4 and cal["dist"] < 1e-7 and cal["R"] < 1e-7
    assert cal["t_m"] < 1e-8  # 10 nm; float32 holds 32 mm to 2 nm


def test_depth_pixels_land_where_the_sdk_maps_them(report):
    """k4a_calibration_2d_to_3d (depth) then 3d_to_2d (colour) on a grid of depth pixels at 1 m, against
    rgbde's unproject, T_rgb_depth and project: to 0.002 px (the SDK computes in float32)."""
    assert report["mapping_points"] == 360 and report["mapping_invalid"] == 0
    assert report["mapping_px"] < 2e-3


# --------------------------------------------------------------------------- registration against transformed_depth


#: Bounds on ``registration_stats`` per input; measured values in docs/live.md. The SDK rounds to whole mm
#: (median 0.25 mm on the planes), and its coverage ends about half a depth pixel inside rgbde's footprints
#: (a rim of "ours only" around every valid region).
BOUNDS = {
    "plane": {"median_mm": 0.3, "p99_mm": 0.7, "other_surface": 0.0, "ours_only": 0.003, "sdk_only": 0.0},
    "step": {"median_mm": 0.3, "p99_mm": 0.8, "other_surface": 0.0005, "ours_only": 0.004, "sdk_only": 0.0},
    "capture0": {"median_mm": 0.7, "p99_mm": 8.0, "other_surface": 0.002, "ours_only": 0.012, "sdk_only": 1e-4},
}


@pytest.mark.parametrize("scene", sorted(BOUNDS))
def test_registration_agrees_with_sdk_transformed_depth(report, scene):
    stats = report["registration"][scene]
    for key, bound in BOUNDS[scene].items():
        assert stats[key] <= bound, (scene, key, stats)
    assert stats["both"] > 0.5 and abs(stats["signed_median_mm"]) < 0.1  # no bias


def _synthetic(scene: str) -> tuple[np.ndarray, np.ndarray]:
    """rgbde's registration [m] and the SDK's [mm] of a synthetic input."""
    rec = KinectRecording(MKV)
    dc = rec.depth_camera
    depth = m_from_mm(sdk_reference.synthetic_depth_mm(scene, dc.height, dc.width).astype(np.float64))
    ours = registration_for(dc, rec.rgb_camera, rec.T_rgb_depth)(depth)
    sdk = np.load(REF)[f"transformed_{scene}"]
    assert ours.shape == sdk.shape == (720, 1280)
    return ours, sdk


@pytest.mark.parametrize("scene", sdk_reference.SCENES)
def test_pixels_only_rgbde_fills_are_a_rim_around_the_sdks(scene):
    """Where rgbde has depth and the SDK has none, an SDK pixel with depth is at most 2 px away."""
    import cv2

    ours, sdk = _synthetic(scene)
    distance_px = cv2.distanceTransform((sdk == 0).astype(np.uint8), cv2.DIST_L2, 5)
    assert distance_px[(ours > 0) & (sdk == 0)].max() <= 2.0


def test_at_the_depth_edge_rgbde_has_the_foreground_where_the_sdk_has_the_background():
    """The wall at 2 m and the square at 0.5 m: where the two differ by more than 5 cm rgbde has the square
    (its footprints reach half a depth pixel further), in a band at most 2 px wide around the SDK's square;
    the SDK writes no depth between the two surfaces."""
    import cv2

    ours, sdk_mm = _synthetic("step")
    sdk = m_from_mm(sdk_mm.astype(np.float64))
    other = (ours > 0) & (sdk > 0) & (np.abs(ours - sdk) > 0.05)
    assert other.sum() > 100 and np.all(ours[other] < sdk[other])
    square = ((sdk > 0) & (sdk < 0.6)).astype(np.uint8)
    distance_px = cv2.distanceTransform(1 - square, cv2.DIST_L2, 5)
    assert distance_px[other].max() <= 2.0
    assert not np.any((sdk > 0.6) & (sdk < 1.85))


# --------------------------------------------------------------------------- what the SDK's playback needs of a file


def sdk_view(path: Path) -> tuple[dict[str, str], list[str]]:
    """What ``k4a_playback_open`` sees of a Matroska file: each track's (name -> CodecID), and the name of
    the first SimpleTag of each Tag element (the SDK's ``get_tag`` looks at no other; matroska_read.cpp)."""
    from rgbde.recordings.mkv import _vint

    buf = path.read_bytes()

    def children(start: int, end: int):
        i = start
        while i < end:
            eid, j, _ = _vint(buf, i, keep_marker=True)
            size, j, unknown = _vint(buf, j, keep_marker=False)
            stop = end if unknown else j + size
            yield eid, j, stop
            i = stop

    _, i, _ = _vint(buf, 0, keep_marker=True)  # the EBML header
    size, i, _ = _vint(buf, i, keep_marker=False)
    (seg_id, seg_start, seg_end), = children(i + size, len(buf))
    assert seg_id == 0x18538067
    codecs, first_tags = {}, []
    for eid, s, e in children(seg_start, seg_end):
        if eid == 0x1654AE6B:  # Tracks
            for _, ts, te in (c for c in children(s, e) if c[0] == 0xAE):  # TrackEntry
                fields = {k: buf[a:b] for k, a, b in children(ts, te)}
                codecs[fields.get(0x536E, b"").decode()] = fields.get(0x86, b"").decode()  # Name, CodecID
        elif eid == 0x1254C367:  # Tags
            for _, gs, ge in (c for c in children(s, e) if c[0] == 0x7373):  # Tag (not the CRC-32 beside them)
                simple = [(a, b) for k, a, b in children(gs, ge) if k == 0x67C8]
                if simple:
                    name = [buf[a:b] for k, a, b in children(*simple[0]) if k == 0x45A3]
                    first_tags.append(name[0].decode() if name else "")
    return codecs, first_tags


def test_the_sdk_view_of_a_k4arecorder_file():
    """The shipped recording (k4arecorder): every video track VFW, every K4A tag first in its own Tag."""
    codecs, first_tags = sdk_view(MKV)
    assert codecs == {"COLOR": "V_MS/VFW/FOURCC", "DEPTH": "V_MS/VFW/FOURCC", "IR": "V_MS/VFW/FOURCC",
                      "IMU": "S_K4A/IMU"}
    assert {"K4A_COLOR_MODE", "K4A_DEPTH_MODE", "K4A_IR_MODE", "K4A_START_OFFSET_NS"} <= set(first_tags)


def test_files_rgbde_writes_are_what_the_sdk_playback_needs(tmp_path):
    """remux_kinect's copy of the shipped recording (what ``rgbde record`` writes for a file source): every track
    as k4arecorder writes it, and every tag the SDK looks for first in a Tag of its own."""
    from rgbde.live.writers import remux_kinect

    copy = tmp_path / "copy.mkv"
    assert remux_kinect(MKV, copy, 10**9) == 4  # three frames and the IMU block
    codecs, first_tags = sdk_view(copy)
    assert codecs == sdk_view(MKV)[0]
    assert set(first_tags) == set(sdk_view(MKV)[1])
    assert {"K4A_COLOR_MODE", "K4A_DEPTH_MODE", "K4A_IR_MODE", "K4A_START_OFFSET_NS"} <= set(first_tags)
