"""Azure Kinect MKV without the SDK: pyk4a's real recording, synthetic raw-colour files, bad files."""

from __future__ import annotations

import json
import struct
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

av = pytest.importorskip("av")

from rgbde.errors import InputError  # noqa: E402
from rgbde.geometry import deg_from_rad, rotation_angle  # noqa: E402
from rgbde.recordings import KinectRecording, inspect_recording  # noqa: E402

DATA = Path(__file__).parent / "data" / "kinect"
MKV = DATA / "pyk4a_recording.mkv"
CAL_JSON = DATA / "pyk4a_calibration.json"


# --------------------------------------------------------------------------- a tiny Matroska writer (PyAV)

#: FOURCCs of the Kinect's raw formats (what k4arecorder writes). ffmpeg's Matroska
#: muxer stores raw RGB / grey in a BITMAPINFOHEADER without one; we patch it in.
_FOURCC = {"gray16be": b"b16g", "bgra": b"BGRA"}


def write_mkv(path: Path, tracks, *, attachment: bytes | None = None, tags: dict | None = None) -> Path:
    """Write a Matroska file like the Kinect recorder's: ``tracks`` = [(title, pix_fmt, [(pts_ms, array)], meta)]."""
    out = av.open(str(path), "w", format="matroska", options={"allow_raw_vfw": "1"})
    for k, v in (tags or {}).items():
        out.metadata[k] = v
    streams = []
    for title, pix_fmt, frames, meta in tracks:
        h, w = frames[0][1].shape[:2]
        if pix_fmt == "nv12":
            h = h * 2 // 3
        s = out.add_stream("rawvideo", rate=30)
        s.width, s.height, s.pix_fmt = w, h, pix_fmt
        s.time_base = Fraction(1, 1000)
        s.metadata["title"] = title
        for k, v in meta.items():
            s.metadata[k] = v
        streams.append((s, pix_fmt, frames))
    if attachment is not None:
        out.add_attachment("calibration.json", "application/octet-stream", attachment)
    for s, pix_fmt, frames in streams:
        for pts, arr in frames:
            frame = av.VideoFrame.from_ndarray(arr, format=pix_fmt)
            frame.pts, frame.time_base = pts, Fraction(1, 1000)
            for packet in s.encode(frame):
                out.mux(packet)
        for packet in s.encode(None):
            out.mux(packet)
    out.close()
    data = bytearray(path.read_bytes())
    start = 0
    for s, pix_fmt, _ in streams:
        if pix_fmt not in _FOURCC:
            continue  # NV12 / YUY2 are stored natively (V_UNCOMPRESSED)
        hits = [data.find(struct.pack("<IiiH", 40, s.width, h, 1), start) for h in (s.height, -s.height)]
        i = min(x for x in hits if x >= 0)
        data[i + 16:i + 20] = _FOURCC[pix_fmt]
        start = i + 40
    path.write_bytes(bytes(data))
    return path


def remux_real(path: Path, *, keep=("COLOR", "DEPTH", "IR"), attach: bool = True, repeat: int = 1) -> Path:
    """pyk4a's recording re-muxed with only some tracks (and with or without its calibration);
    ``repeat`` writes its JPEG that many times, 200 ms apart."""
    src = av.open(str(MKV))
    out = av.open(str(path), "w", format="matroska")
    for k, v in src.metadata.items():
        if k.startswith("K4A_"):
            out.metadata[k] = v
    mapping = {}
    for s in src.streams.video:
        if s.metadata.get("title") in keep:
            if s.codec_context.name != "mjpeg":
                raise ValueError("only the MJPG track re-muxes as is")
            o = out.add_stream_from_template(s)
            for k, v in s.metadata.items():
                o.metadata[k] = v
            mapping[s.index] = o
    if attach:
        att = src.streams.attachments[0]
        out.add_attachment(att.name, att.mimetype, att.data)
    packets = [p for p in src.demux([src.streams[i] for i in mapping]) if p.size and p.dts is not None]
    for k in range(repeat):
        for packet in packets:
            packet.stream = mapping[packet.stream.index] if k == 0 else packet.stream
            if k:
                packet.pts = packet.dts = packet.pts + round(Fraction(1, 5) / packet.time_base)  # + 200 ms
            out.mux(packet)
    out.close()
    src.close()
    return path


def gradient_rgb(w: int = 64, h: int = 48) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    return np.stack([xx * 4, yy * 5, 255 - xx * 3], axis=-1).astype(np.uint8)


def as_format(rgb: np.ndarray, fmt: str) -> np.ndarray:
    return av.VideoFrame.from_ndarray(rgb, format="rgb24").reformat(format=fmt).to_ndarray()


# --------------------------------------------------------------------------- the real recording


@pytest.fixture(scope="module")
def rec():
    return KinectRecording(MKV)


@pytest.fixture(scope="module")
def capture(rec):
    caps = list(rec.captures())
    assert len(caps) == 1
    return caps[0]


def test_one_frame_per_video_track_at_0_463945_s(rec):
    counts = rec.count()
    for track in ("color", "depth", "ir"):
        assert counts[track]["count"] == 1
        assert counts[track]["file_t_first_us"] == counts[track]["file_t_last_us"] == 463_945
        # the SDK's device timestamp (pyk4a's own test: 800222) = file time + K4A_START_OFFSET_NS
        assert counts[track]["t_first_us"] == 800_222
    assert counts["imu"]["count"] == 1
    assert rec.start_offset_us == 336_277


def test_tracks_and_modes(rec):
    assert set(rec.tracks) == {"color", "depth", "ir", "imu"}
    assert (rec.tracks["color"].codec, rec.tracks["color"].width, rec.tracks["color"].height) == ("mjpeg", 1280, 720)
    depth = rec.tracks["depth"]
    assert (depth.pix_fmt, depth.width, depth.height) == ("gray16be", 640, 576)
    assert rec.color_mode == "720p" and rec.depth_mode == "nfov_unbinned"
    assert rec.fps == 5.0


def test_frames_decoded_in_our_units(capture):
    color, depth, ir = capture.color, capture.depth, capture.ir
    assert color.image.shape == (720, 1280, 3) and color.image.dtype == np.uint8
    assert color.t_us == depth.t_us == ir.t_us == capture.t_us == 800_222
    assert color.file_t_us == 463_945
    # RGB order: the table top (bottom rows) is light, the mug is white, the wall grey-green
    assert color.image.mean() > 100 and color.image.std() > 20
    assert depth.image.shape == (576, 640) and depth.image.dtype == np.float32
    mm = np.rint(depth.image.astype(np.float64) * 1000)
    assert mm.min() == 0 and mm.max() == 3690
    assert np.median(mm[mm > 0]) == pytest.approx(1491, abs=2)
    assert ir.image.shape == (576, 640) and ir.image.dtype == np.uint16 and ir.image.max() > 0


def test_frames_equal_a_raw_decode_of_the_packets(rec, capture):
    """Depth is exactly the big-endian 16-bit mm of the file, in metres."""
    c = av.open(str(MKV))
    s = next(s for s in c.streams.video if s.metadata.get("title") == "DEPTH")
    raw = next(bytes(p) for p in c.demux(s) if p.size)
    c.close()
    mm = np.frombuffer(raw, dtype=">u2").reshape(576, 640)
    np.testing.assert_array_equal(capture.depth.image, (mm / 1000.0).astype(np.float32))
    colour = next(rec.frames("color")).image
    np.testing.assert_array_equal(colour, capture.color.image)


def test_factory_calibration_from_the_attachment(rec):
    cal = rec.calibration
    T = rec.T_rgb_depth
    np.testing.assert_allclose(T[:3, 3] * 1000, [-32.08, -2.21, 3.88], atol=0.005)
    assert float(deg_from_rad(rotation_angle(T[:3, :3]))) == pytest.approx(4.94, abs=0.005)
    assert rec.rgb_camera.size == (1280, 720) and rec.depth_camera.size == (640, 576)
    assert json.loads(rec.calibration_json) == json.loads(CAL_JSON.read_text())
    assert cal.serial == "001514394512"


def test_imu_sample(rec):
    imu = rec.imu()
    assert imu.shape == (1,)
    assert imu["acc_t_us"][0] == imu["gyro_t_us"][0] == 336_277
    assert np.linalg.norm(imu["acc"][0]) == pytest.approx(9.81, abs=0.2)  # at rest: gravity [m/s^2]


def test_inspect_recording_json(rec):
    info = inspect_recording(MKV)
    json.dumps(info)  # JSON-able
    assert info["format"] == "azure-kinect-mkv" and info["num_captures"] == 1
    tracks = info["tracks"]
    assert list(tracks) == ["color", "depth", "ir", "imu"]
    assert tracks["color"]["size"] == [1280, 720] and tracks["depth"]["count"] == 1
    assert tracks["ir"]["file_t_first_us"] == 463_945
    cal = info["calibration"]
    assert cal["rgb"]["width"] == 1280 and cal["depth"]["height"] == 576
    np.testing.assert_allclose(cal["T_rgb_depth_translation_mm"], [-32.08, -2.21, 3.88], atol=0.005)
    assert cal["rotation_deg"] == pytest.approx(4.94, abs=0.005)
    assert inspect_recording(DATA) is None  # a folder: not a recording


# --------------------------------------------------------------------------- synthetic files


@pytest.mark.parametrize("fmt", ["bgra", "nv12", "yuyv422"])
def test_raw_colour_formats_to_rgb(tmp_path, fmt):
    rgb = gradient_rgb()
    depth_mm = (1000 + np.arange(64 * 48).reshape(48, 64) % 500).astype(np.uint16)
    path = write_mkv(tmp_path / f"{fmt}.mkv", [
        ("COLOR", fmt, [(0, as_format(rgb, fmt)), (200, as_format(rgb[::-1].copy(), fmt))],
         {"K4A_COLOR_MODE": f"{fmt.upper()}_720P"}),
        ("DEPTH", "gray16be", [(0, depth_mm), (200, depth_mm + 1)], {"K4A_DEPTH_MODE": "NFOV_UNBINNED"})],
        tags={"K4A_START_OFFSET_NS": "2000000"})
    rec = KinectRecording(path)
    caps = list(rec.captures())
    assert [c.t_us for c in caps] == [2_000, 202_000]  # device time = file time + 2 ms
    tol = 0 if fmt == "bgra" else 8  # chroma subsampling of NV12 / YUY2
    for cap, expected in zip(caps, (rgb, rgb[::-1])):
        assert cap.color.image.dtype == np.uint8 and cap.color.image.shape == (48, 64, 3)
        assert np.abs(cap.color.image.astype(int) - expected).max() <= tol
    np.testing.assert_array_equal(np.rint(caps[1].depth.image.astype(np.float64) * 1000), depth_mm + 1)


def test_mjpg_track_of_several_frames(tmp_path):
    path = remux_real(tmp_path / "three.mkv", keep=("COLOR",), repeat=3)
    frames = list(KinectRecording(path).frames("color"))
    first = next(KinectRecording(MKV).frames("color")).image
    assert [f.index for f in frames] == [0, 1, 2]
    steps = np.diff([f.t_us for f in frames])
    assert np.all(np.abs(steps - 200_000) <= 1_000)  # the Matroska muxer keeps whole milliseconds
    for f in frames:
        np.testing.assert_array_equal(f.image, first)


def test_captures_pair_frames_by_time_and_tolerate_a_missing_frame(tmp_path):
    rgb = gradient_rgb()
    d = np.full((48, 64), 1500, np.uint16)
    path = write_mkv(tmp_path / "drop.mkv", [
        ("COLOR", "bgra", [(0, as_format(rgb, "bgra")), (33, as_format(rgb, "bgra")), (100, as_format(rgb, "bgra"))],
         {}),
        ("DEPTH", "gray16be", [(0, d), (67, d), (100, d)], {})])
    caps = list(KinectRecording(path).captures(("color", "depth")))
    assert [(c.color is not None, c.depth is not None) for c in caps] == [(True, True), (True, False), (False, True),
                                                                           (True, True)]
    assert [c.t_us for c in caps] == [0, 33_000, 67_000, 100_000]


# --------------------------------------------------------------------------- bad files


@pytest.mark.parametrize("fraction", [0.001, 0.3, 0.6, 0.999])
def test_truncated_mkv_is_refused(tmp_path, fraction):
    data = MKV.read_bytes()
    bad = tmp_path / "cut.mkv"
    bad.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(InputError) as exc:
        KinectRecording(bad)
    assert exc.value.where == str(bad) and "truncated" in exc.value.problem


def test_truncated_unfinished_recording_is_refused(tmp_path):
    """A recorder that never wrote the segment size: the cut is found from the clusters' sizes."""
    data = bytearray(MKV.read_bytes()[:1_000_000])
    assert data[40:44] == bytes.fromhex("18538067")
    data[44:52] = bytes.fromhex("01ffffffffffffff")  # segment size "unknown"
    bad = tmp_path / "unfinished.mkv"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputError, match="truncated") as exc:
        KinectRecording(bad)
    assert exc.value.where == str(bad)


def test_missing_depth_track(tmp_path):
    path = remux_real(tmp_path / "colour_only.mkv", keep=("COLOR",))
    rec = KinectRecording(path)
    assert set(rec.tracks) == {"color"} and rec.has_calibration
    with pytest.raises(InputError, match="no DEPTH track") as exc:
        rec.require("color", "depth")
    assert exc.value.where == str(path)
    with pytest.raises(InputError, match="no DEPTH track"):
        next(rec.frames("depth"))


def test_missing_calibration_attachment(tmp_path):
    path = remux_real(tmp_path / "no_cal.mkv", keep=("COLOR",), attach=False)
    rec = KinectRecording(path)
    assert not rec.has_calibration
    assert next(rec.frames("color")).image.shape == (720, 1280, 3)  # frames are still readable
    with pytest.raises(InputError, match="no calibration.json attachment") as exc:
        rec.rgb_camera
    assert exc.value.where == str(path)
    info = inspect_recording(path)
    assert info["calibration"] is None and "calibration.json" in info["calibration_error"]


def test_not_a_matroska_file(tmp_path):
    bad = tmp_path / "x.mkv"
    bad.write_bytes(b"RIFF....AVI LIST" * 8)
    with pytest.raises(InputError, match="not a Matroska"):
        KinectRecording(bad)
    with pytest.raises(InputError, match="no such file"):
        KinectRecording(tmp_path / "missing.mkv")
