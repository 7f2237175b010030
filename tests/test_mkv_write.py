"""rgbde's Matroska writer (``rgbde.recordings.mkv_write``) against the shipped k4arecorder file: the same
elements, block for block, and files that rgbde's reader and PyAV read, finished or not."""

import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.live.writers import remux_kinect
from rgbde.recordings.mkv import KinectRecording, _vint
from rgbde.recordings.mkv_write import (FRAME_PERIOD_NS, K4aMkvWriter, K4aTrack, bitmap_info_header, k4a_blocks,
                                        k4a_layout_of)

av = pytest.importorskip("av")

MKV = Path(__file__).parent / "data" / "kinect" / "pyk4a_recording.mkv"

#: Master elements (Matroska IDs) the parser below descends into.
MASTERS = {0x1A45DFA3, 0x18538067, 0x114D9B74, 0x4DBB, 0x1549A966, 0x1654AE6B, 0xAE, 0xE0, 0x1941A469, 0x61A7,
           0x1254C367, 0x7373, 0x63C0, 0x67C8, 0x1F43B675, 0xA0, 0x1C53BB6B, 0xBB, 0xB7}


def parse(buf: bytes, start: int = 0, end: int | None = None, crcs: list | None = None) -> list[tuple[int, int, object]]:
    """EBML elements in ``buf[start:end]``: (ID, position of the element, children or payload bytes). ``crcs``
    collects (ID, stored CRC-32, CRC-32 of the element's other children) of every element with one."""
    out, i, end = [], start, len(buf) if end is None else end
    while i < end:
        eid, j, _ = _vint(buf, i, keep_marker=True)
        size, j, unknown = _vint(buf, j, keep_marker=False)
        stop = end if unknown else j + size
        if eid in MASTERS:
            children = parse(buf, j, stop, crcs)
            if children and children[0][0] == 0xBF and crcs is not None:
                after = children[1][1] if len(children) > 1 else stop
                crcs.append((eid, struct.unpack("<I", children[0][2])[0], zlib.crc32(buf[after:stop])))
            out.append((eid, i, children))
        else:
            out.append((eid, i, buf[j:stop]))
        i = stop
    return out


def one(elements, eid):
    (found,) = [v for k, _, v in elements if k == eid]
    return found


def uint(b: bytes) -> int:
    return int.from_bytes(b, "big")


def layout(path: Path) -> dict:
    """What a Kinect recording holds, independent of UIDs, Void padding and the writing application: tracks,
    tags (their targets by track name), attachments, clusters with their blocks, cues; CRC-32s checked."""
    buf, crcs = path.read_bytes(), []
    (_, _, header), (seg_id, seg_at, segment) = parse(buf, crcs=crcs)
    assert seg_id == 0x18538067
    seg_data = seg_at + 12  # 4-byte ID, 8-byte size, in both writers
    assert crcs and all(stored == computed for _, stored, computed in crcs), crcs
    by_pos = {p - seg_data: k for k, p, _ in segment}
    seeks = {uint(one(s, 0x53AB)): uint(one(s, 0x53AC)) for k, _, s in segment if k == 0x114D9B74 for _, _, s in s}
    assert all(by_pos[pos] == eid for eid, pos in seeks.items()), seeks  # the SeekHead points at its elements
    info = one(segment, 0x1549A966)
    tracks, names = [], {}
    for _, _, t in one(segment, 0x1654AE6B):
        fields = {k: v for k, _, v in t}
        names[uint(fields[0x73C5])] = fields[0x536E].decode()
        video = {k: uint(v) for k, _, v in fields.get(0xE0, [])}
        tracks.append((uint(fields[0xD7]), uint(fields[0x83]), fields[0x86], fields[0x536E], fields.get(0x63A2),
                       uint(fields.get(0x23E383, b"")), video))
    attachments, attachment_uids = [], set()
    for _, _, a in next((v for k, _, v in segment if k == 0x1941A469), []):  # Attachments, if any
        fields = {k: v for k, _, v in a}
        attachment_uids.add(uint(fields[0x46AE]))
        attachments.append((fields[0x466E], fields[0x4660], fields[0x465C]))
    tags = []
    for _, _, tag in (e for e in one(segment, 0x1254C367) if e[0] == 0x7373):
        targets, simple = one(tag, 0x63C0), [v for k, _, v in tag if k == 0x67C8]
        assert len(simple) == 1  # one SimpleTag per Tag, as the SDK's get_tag reads them
        name, value = one(simple[0], 0x45A3).decode(), one(simple[0], 0x4487).decode()
        target = {k: v for k, _, v in targets}
        if 0x63C5 in target:
            target_name = names[uint(target[0x63C5])]
            if name.endswith("_TRACK"):
                assert names[int(value)] == target_name
                value = "<its uid>"
        else:
            target_name = "attachment" if uint(target.get(0x63C6, b"\0")) in attachment_uids else None
        tags.append((name, value, target.get(0x63CA, b"").decode(), target_name))
    clusters, cluster_index = [], {}
    for k, p, c in segment:
        if k != 0x1F43B675:
            continue
        cluster_index[p - seg_data] = len(clusters)
        t0, blocks = uint(one(c, 0xE7)), []
        for kind, _, b in c:
            if kind == 0xA0:
                duration = uint(one(b, 0x9B))
                b = one(b, 0xA1)
            elif kind == 0xA3:
                duration = None
            else:
                continue
            number, j, _ = _vint(b, 0, keep_marker=False)
            blocks.append((kind, number, t0 + struct.unpack(">h", b[j:j + 2])[0], b[j + 2], b[j + 3:], duration))
        clusters.append((t0, blocks))
    cues = [(uint(one(c, 0xB3)), uint(one(one(c, 0xB7), 0xF7)), cluster_index[uint(one(one(c, 0xB7), 0xF1))])
            for _, _, c in one(segment, 0x1C53BB6B)]
    return {"header": [(k, v) for k, _, v in header], "crc_elements": sorted({eid for eid, _, _ in crcs}), "timestamp_scale": uint(one(info, 0x2AD7B1)),
            "title": one(info, 0x7BA9), "duration": one(info, 0x4489), "tracks": tracks,
            "attachments": attachments, "tags": sorted(tags, key=str), "clusters": clusters, "cues": cues}


@pytest.fixture(scope="module")
def rewritten(tmp_path_factory):
    out = tmp_path_factory.mktemp("mkv_write") / "copy.mkv"
    assert remux_kinect(MKV, out, 10**9) == 4
    return out


def test_the_rewrite_holds_the_k4arecorder_files_elements(rewritten):
    """EBML header, TimestampScale, title, tracks (codec IDs, BITMAPINFOHEADERs, frame periods, sizes), the
    calibration attachment, every tag with its target, the clusters block for block (times, flags, bytes,
    durations) and the cues: equal. The duration is the same time as a 64-bit float."""
    ref, got = layout(MKV), layout(rewritten)
    assert struct.unpack(">f", ref.pop("duration")) == struct.unpack(">d", got.pop("duration")) == (463945.0,)
    for key in ref:
        assert got[key] == ref[key], key
    assert len(ref["tags"]) == 15 and [len(b) for _, b in ref["clusters"]] == [1, 3]  # not vacuous


def test_bitmap_info_headers_are_libk4arecords():
    """The CodecPrivate of the shipped file's COLOR (MJPG 1280x720) and DEPTH / IR (b16g 640x576) tracks."""
    private = [t[4] for t in layout(MKV)["tracks"]]
    assert private[0] == bitmap_info_header("MJPG", 1280, 720)
    assert private[1] == private[2] == bitmap_info_header("b16g", 640, 576)
    assert len(bitmap_info_header("NV12", 1280, 720)) == 40
    assert struct.unpack_from("<I", bitmap_info_header("NV12", 1280, 720), 20)[0] == 1280 * 720 * 3 // 2


def test_rgbde_and_pyav_read_the_rewrite_as_the_original(rewritten):
    a, b = KinectRecording(MKV), KinectRecording(rewritten)
    assert {k: v for k, v in b.tags.items() if k != "encoder"} == {k: v for k, v in a.tags.items()
                                                                 if k not in ("encoder", "creation_time")}
    assert [t.to_dict() for t in a.tracks.values()] == [t.to_dict() for t in b.tracks.values()]
    assert b.calibration_json == a.calibration_json and b.start_offset_us == a.start_offset_us == 336_277
    for x, y in zip(a.captures(), b.captures(), strict=True):
        assert x.t_us == y.t_us == 800_222
        for name in ("color", "depth", "ir"):
            assert np.array_equal(getattr(x, name).image, getattr(y, name).image)
    np.testing.assert_array_equal(b.imu(), a.imu())
    with av.open(str(MKV)) as ca, av.open(str(rewritten)) as cb:
        pa = [(p.stream.index, p.pts, p.duration, bytes(p)) for p in ca.demux() if p.size]
        pb = [(p.stream.index, p.pts, p.duration, bytes(p)) for p in cb.demux() if p.size]
    assert pa == pb and len(pa) == 4


def test_a_cut_copy_keeps_the_blocks_up_to_the_time(tmp_path):
    """The IMU block at 0 us and no frame (the frames are at 463 945 us); nothing at all without a time."""
    cut, empty = tmp_path / "cut.mkv", tmp_path / "empty.mkv"
    assert remux_kinect(MKV, cut, 463_944) == 1
    assert list(KinectRecording(cut).captures()) == [] and len(KinectRecording(cut).imu()) == 1
    assert remux_kinect(MKV, empty, None) == 0
    rec = KinectRecording(empty)
    assert set(rec.tracks) == {"color", "depth", "ir", "imu"} and rec.has_calibration and list(rec.captures()) == []


#: Writes six captures of the shipped recording at 30 fps, then dies without closing the file.
KILLED = """
import os, sys
from dataclasses import replace
from rgbde.recordings.mkv import KinectRecording
from rgbde.recordings.mkv_write import FRAME_PERIOD_NS, K4aMkvWriter, k4a_blocks, k4a_layout_of
rec = KinectRecording(sys.argv[1])
tracks, tags, attachments = k4a_layout_of(rec, ("COLOR", "DEPTH"))
tracks = [replace(t, frame_period_ns=FRAME_PERIOD_NS[30]) for t in tracks]
out = K4aMkvWriter(sys.argv[2], tracks, tags=tags, attachments=attachments)
blocks = list(k4a_blocks(rec, ("COLOR", "DEPTH")))
for k in range(6):
    for name, t_us, data, _ in blocks:
        out.write(name, t_us + k * 33_333, data)
os._exit(0)
"""


def test_a_file_never_closed_reads_up_to_its_last_whole_cluster(tmp_path):
    """A writer killed before ``close``: the segment of unknown size holds the five captures whose clusters were
    written (the sixth was still being gathered), and rgbde's reader and PyAV read them."""
    path = tmp_path / "killed.mkv"
    subprocess.run([sys.executable, "-c", KILLED, str(MKV), str(path)], check=True, timeout=120)
    rec = KinectRecording(path)
    caps = list(rec.captures(("color", "depth")))
    assert [c.t_us for c in caps] == [800_222 + k * 33_333 for k in range(5)]
    first = next(KinectRecording(MKV).captures(("color", "depth")))
    assert all(np.array_equal(c.depth.image, first.depth.image) for c in caps)
    with av.open(str(path)) as c:
        assert sum(1 for p in c.demux() if p.size) == 10


def test_bad_tracks_and_blocks_are_one_line_errors_naming_the_file(tmp_path):
    path = tmp_path / "x.mkv"
    with pytest.raises(InputError, match="x.mkv.*not a Kinect video format"):
        K4aMkvWriter(path, [K4aTrack("COLOR", 1, "MJPG", 1280, 720, 40_000_000)])  # 25 fps
    with pytest.raises(InputError, match="expected distinct COLOR"):
        K4aMkvWriter(path, [K4aTrack("RGB", 1, "MJPG", 1280, 720, FRAME_PERIOD_NS[30])])
    assert not path.exists()
    with K4aMkvWriter(path, [K4aTrack("DEPTH", 7, "b16g", 640, 576, FRAME_PERIOD_NS[30])]) as out:
        out.write("DEPTH", 100, b"\0" * 8)
        with pytest.raises(InputError, match="has no COLOR track"):
            out.write("COLOR", 200, b"")
        with pytest.raises(InputError, match="DEPTH block at 50 us after one at 100 us"):
            out.write("DEPTH", 50, b"")
    assert [t for _, t, _, _ in k4a_blocks(KinectRecording(path))] == [100]


def test_a_recording_in_a_format_the_sdk_does_not_play_is_refused(tmp_path):
    """An FFmpeg H.264 file titled like a Kinect track: k4a_layout_of names the file and the format."""
    path = tmp_path / "h264.mkv"
    with av.open(str(path), "w", format="matroska") as c:
        s = c.add_stream("mpeg4", rate=30)
        s.width, s.height, s.pix_fmt = 64, 48, "yuv420p"
        s.metadata["title"] = "COLOR"
        for frame_index in range(2):
            frame = av.VideoFrame.from_ndarray(np.zeros((48, 64, 3), np.uint8), format="rgb24")
            frame.pts = frame_index
            for p in s.encode(frame):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    with pytest.raises(InputError, match="h264.mkv.*COLOR track .*not a Kinect format"):
        k4a_layout_of(KinectRecording(path))


def test_ir_without_depth_keeps_the_depth_mode_the_sdk_needs(tmp_path):
    """An IR track copied without its DEPTH track: K4A_DEPTH_MODE becomes a tag of the file, as libk4arecord
    writes it for passive IR (the SDK's playback refuses IR without it)."""
    out = tmp_path / "ir.mkv"
    assert remux_kinect(MKV, out, 10**9, tracks=("IR",)) == 1
    tags = layout(out)["tags"]
    assert ("K4A_DEPTH_MODE", "NFOV_UNBINNED", "", None) in tags and ("K4A_IR_MODE", "ACTIVE", "TRACK", "IR") in tags
    ir = next(KinectRecording(out).frames("ir")).image
    np.testing.assert_array_equal(ir, next(KinectRecording(MKV).frames("ir")).image)


def test_an_imu_block_of_several_samples_is_laced_one_sample_per_frame(tmp_path):
    """Three 40-byte samples in one block: fixed-size lacing (the SDK's playback reads frame k as sample k and
    refuses a frame of 120 bytes); PyAV demuxes three packets timed within the BlockDuration, rgbde's reader the
    three samples. A block of more samples than one lacing holds is refused, and the writer goes on."""
    from rgbde.recordings.mkv import _IMU_RAW
    from rgbde.recordings.mkv_write import MAX_LACED_FRAMES

    raw = np.zeros(3, dtype=_IMU_RAW)
    raw["acc_t_ns"] = raw["gyro_t_ns"] = [1_000_000, 1_001_000, 1_002_000]
    raw["gyro"] = np.arange(9).reshape(3, 3)
    path = tmp_path / "laced.mkv"
    with K4aMkvWriter(path, [K4aTrack("DEPTH", 4, "b16g", 640, 576, FRAME_PERIOD_NS[30]),
                             K4aTrack("IMU", 5, mode="ON")]) as out:
        out.write("DEPTH", 900, b"\0" * 8)
        out.write("IMU", 1000, raw.tobytes(), 3000)
        with pytest.raises(InputError, match=f"laced.mkv.*{MAX_LACED_FRAMES + 1} samples"):
            out.write("IMU", 2000, np.zeros(MAX_LACED_FRAMES + 1, dtype=_IMU_RAW).tobytes(), 1000)
        out.write("IMU", 1500, raw[:1].tobytes(), 1000)
    ((_, blocks),) = layout(path)["clusters"]
    assert [(t, flags, data, d) for kind, _, t, flags, data, d in blocks if kind == 0xA0] == [
        (1000, 0x04, b"\x02" + raw.tobytes(), 3000), (1500, 0x00, raw[:1].tobytes(), 1000)]  # 0x02: 3 frames
    with av.open(str(path)) as c:
        assert [(p.pts, p.size) for p in c.demux(c.streams[1]) if p.size] == [(1000, 40), (2000, 40), (3000, 40),
                                                                             (1500, 40)]
    got = KinectRecording(path).imu()
    assert got["gyro_t_us"].tolist() == [1000, 1001, 1002, 1000]
    np.testing.assert_array_equal(got["gyro"][:3], raw["gyro"])
