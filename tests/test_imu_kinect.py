"""``write_kinect_mkv`` (rgbde.recordings.imu_kinect) on rgbde's one Matroska writer: what the Azure Kinect SDK's
playback needs of the file, and the IMU samples and colour frames read back as written (known truth)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

av = pytest.importorskip("av")

from rgbde.errors import InputError  # noqa: E402
from rgbde.geometry.conventions import US_PER_S  # noqa: E402
from rgbde.recordings.imu_kinect import read_kinect_imu, write_kinect_mkv  # noqa: E402
from rgbde.recordings.mkv import KinectRecording  # noqa: E402
from rgbde.recordings.mkv_write import MAX_LACED_FRAMES  # noqa: E402
from test_kinect_sdk import sdk_view  # noqa: E402
from test_mkv_write import layout  # noqa: E402

#: What the SDK's playback (matroska_read.cpp) looks up by the first SimpleTag of a Tag in a colour + IMU file.
SDK_TAGS = {"K4A_COLOR_TRACK", "K4A_COLOR_MODE", "K4A_IMU_TRACK", "K4A_IMU_MODE", "K4A_START_OFFSET_NS"}


def _imu(n: int, seed: int = 0, t0_us: int = 200_000, period_us: int = 625):
    rng = np.random.default_rng(seed)
    return t0_us + np.arange(n, dtype=np.int64) * period_us, rng.normal(size=(n, 3)), rng.normal(0, 9.8, (n, 3))


def _frames(h: int = 36, w: int = 64):
    grey = np.tile(np.linspace(0, 255, w).astype(np.uint8), (h, 1))
    return [(150_000, np.stack([grey] * 3, axis=-1)), (900_000, np.full((h, w, 3), 128, np.uint8))]


def test_the_simulated_calibration_recording_is_what_the_sdk_playback_opens(tmp_path):
    """``simulate calibration``'s kinect.mkv: VFW colour and the IMU track, every tag the SDK needs first in a
    Tag of its own; its IMU samples every 1/rate from device time 0 to the end of the waving."""
    from rgbde.synth.calibration_recording import CalibrationRecordingConfig, simulate_calibration

    config = CalibrationRecordingConfig(views=1, blinks=1, imu_seconds=1.0, supersample=1, rgb_scale=0.25)
    truth = simulate_calibration(tmp_path / "rec", config, say=lambda *_: None)
    mkv = tmp_path / "rec" / "kinect.mkv"
    codecs, first_tags = sdk_view(mkv)
    assert codecs == {"COLOR": "V_MS/VFW/FOURCC", "IMU": "S_K4A/IMU"}
    assert SDK_TAGS <= set(first_tags)
    imu = read_kinect_imu(mkv)
    period_us = US_PER_S / truth["imu"]["kinect_rate_hz"]
    np.testing.assert_array_equal(imu.t_us, np.rint(np.arange(0, truth["imu"]["end_kinect_us"], period_us)))
    assert imu.t_us.size > 2000  # not vacuous: still during the view, then waved for a second
    (cap,) = KinectRecording(mkv).captures()
    assert cap.t_us == truth["views"][0]["t_mid_kinect_us"] and cap.color.image.shape == (180, 320, 3)


def test_imu_samples_and_frames_read_back_as_written(tmp_path):
    """37 samples in blocks of 8 (the last of 5), after a start offset: every time exact, every value the float32
    it was stored as, in rgbde's reader and in PyAV's packets (one per sample); the frames at their times."""
    t, gyro, acc = _imu(37)
    before = (t.copy(), gyro.copy(), acc.copy())
    frames = _frames()
    path = write_kinect_mkv(tmp_path / "k.mkv", frames=frames, imu_t_us=t, gyro_rad_s=gyro, acc_m_s2=acc,
                            start_offset_us=50_000)
    for a, b in zip((t, gyro, acc), before):
        np.testing.assert_array_equal(a, b)  # the inputs are left as they were
    k = read_kinect_imu(path)
    np.testing.assert_array_equal(k.t_us, t)
    np.testing.assert_array_equal(k.gyro_rad_s, gyro.astype(np.float32))
    np.testing.assert_array_equal(k.acc_m_s2, acc.astype(np.float32))
    rec = KinectRecording(path)
    assert rec.start_offset_us == 50_000 and rec.tracks["color"].mode == "MJPG_36P"
    raw = rec.imu()
    np.testing.assert_array_equal(raw["acc_t_us"], t)
    caps = list(rec.captures())
    assert [c.t_us for c in caps] == [150_000, 900_000]
    for c, (_, img) in zip(caps, frames):
        assert np.abs(c.color.image.astype(int) - img).max() <= 8  # JPEG, quality 95
    with av.open(str(path)) as c:
        imu_pts = [p.pts for p in c.demux() if p.size and p.stream.index == 1]
    assert imu_pts == (t - 50_000).tolist()  # FFmpeg times each laced sample within its block's duration


def test_imu_blocks_are_laced_as_libmatroska_laces_them(tmp_path):
    """Each BlockGroup: fixed-size lacing of 40-byte samples, at its first sample's file time, lasting until the
    next block (the last: its span and one period)."""
    t, gyro, acc = _imu(20)
    path = write_kinect_mkv(tmp_path / "k.mkv", frames=_frames(), imu_t_us=t, gyro_rad_s=gyro, acc_m_s2=acc)
    blocks = [b for _, bs in layout(path)["clusters"] for b in bs if b[0] == 0xA0]
    assert [(time, flags, data[0] + 1, len(data) - 1, duration) for _, _, time, flags, data, duration in blocks] == [
        (200_000, 0x04, 8, 320, 5000), (205_000, 0x04, 8, 320, 5000), (210_000, 0x04, 4, 160, 2500)]
    first = np.frombuffer(blocks[0][4][1:], dtype=[("acc_t_ns", "<u8"), ("acc", "<f4", 3), ("gyro_t_ns", "<u8"),
                                                   ("gyro", "<f4", 3)])
    assert first["gyro_t_ns"].tolist() == [(200_000 + 625 * k) * 1000 for k in range(8)]


def test_one_sample_per_block_is_not_laced(tmp_path):
    t, gyro, acc = _imu(3)
    path = write_kinect_mkv(tmp_path / "k.mkv", frames=_frames(), imu_t_us=t, gyro_rad_s=gyro, acc_m_s2=acc,
                            imu_block=1)
    blocks = [b for _, bs in layout(path)["clusters"] for b in bs if b[0] == 0xA0]
    assert [(flags, len(data), duration) for _, _, _, flags, data, duration in blocks] == [(0, 40, 625)] * 3
    np.testing.assert_array_equal(read_kinect_imu(path).t_us, t)


def test_crcs_seek_head_title_and_a_cue_per_frame(tmp_path):
    """The layout libk4arecord writes: every CRC-32 and SeekHead entry right, microsecond ticks, cues at the frames."""
    t, gyro, acc = _imu(10)
    path = write_kinect_mkv(tmp_path / "k.mkv", frames=_frames(), imu_t_us=t, gyro_rad_s=gyro, acc_m_s2=acc)
    got = layout(path)  # checks every CRC-32 and every SeekHead entry
    assert got["timestamp_scale"] == 1000 and got["title"] == b"rgbde simulate calibration"
    assert [c[0] for c in got["cues"]] == [150_000, 900_000]
    assert struct.unpack(">d", got["duration"]) == (900_000.0,)


@pytest.mark.parametrize("kwargs, message", [
    ({"frames": []}, "at least one colour frame"),
    ({"frames": [(0, np.zeros((4, 4), np.uint8))]}, r"\(H, W, 3\) uint8"),
    ({"frames": [(0, np.zeros((4, 4, 3), np.uint8)), (1, np.zeros((4, 5, 3), np.uint8))]}, "one size"),
    ({"gyro_rad_s": np.zeros((3, 3))}, r"gyro \(N, 3\)"),
    ({"imu_t_us": np.array([3, 2, 1, 0, 4, 5, 6, 7, 8, 9])}, "non-decreasing"),
    ({"imu_t_us": np.arange(10) * 0.5}, "integer microseconds"),
    ({"start_offset_us": 200_001}, "before the file's start"),
    ({"imu_block": MAX_LACED_FRAMES + 1}, "1 to 256 samples"),
])
def test_bad_input_is_one_line_naming_the_file_and_writes_nothing(tmp_path, kwargs, message):
    t, gyro, acc = _imu(10)
    args = {"frames": _frames(), "imu_t_us": t, "gyro_rad_s": gyro, "acc_m_s2": acc} | kwargs
    path = tmp_path / "bad.mkv"
    with pytest.raises(InputError, match=message) as e:
        write_kinect_mkv(path, **args)
    assert "bad.mkv" in str(e.value) and "\n" not in str(e.value)
    assert list(tmp_path.iterdir()) == []
