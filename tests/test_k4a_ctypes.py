"""The Azure Kinect SDK through ctypes (rgbde.live.k4a_ctypes) against rgbde's own MKV reader, on the shipped
recording: libk4arecord's playback and recorder, and the device path refusing without a camera."""

from __future__ import annotations

import ctypes
import json
from pathlib import Path

import numpy as np
import pytest

from rgbde.errors import InputError
from rgbde.live import k4a_ctypes as k4a

av = pytest.importorskip("av")
cv2 = pytest.importorskip("cv2")

from rgbde.calib.kinect_factory import parse_kinect_calibration  # noqa: E402
from rgbde.recordings.mkv import KinectRecording  # noqa: E402

MKV = Path(__file__).parent / "data" / "kinect" / "pyk4a_recording.mkv"

needs_sdk = pytest.mark.skipif(k4a.sdk_problem() is not None,
                               reason=f"the Azure Kinect SDK's libraries: {k4a.sdk_problem()}")


def sdk_frames(path: Path) -> list[tuple[k4a.K4aImage | None, k4a.K4aImage | None]]:
    """(colour, depth) of every capture of ``path``, read by libk4arecord's playback."""
    with k4a.Playback(path) as playback:
        out = []
        for cap in playback.captures():
            out.append((cap.color(), cap.depth()))
            cap.release()
    return out


def jpeg_packets(path: Path) -> list[bytes]:
    """The COLOR track's JPEGs as the file holds them (PyAV, as rgbde's reader demuxes them)."""
    with av.open(str(path)) as container:
        stream = next(s for s in container.streams if s.metadata.get("title", "").upper() == "COLOR")
        return [bytes(p) for p in container.demux(stream) if p.size and p.pts is not None]


def decode_like_rgbde(jpeg: bytes) -> np.ndarray:
    """A JPEG decoded the way rgbde's reader decodes a COLOR packet (FFmpeg's MJPEG decoder, rgb24)."""
    codec = av.CodecContext.create("mjpeg", "r")
    (frame,) = codec.decode(av.Packet(jpeg))
    return frame.to_ndarray(format="rgb24")


def assert_same_captures(path: Path, sdk: list) -> None:
    """``sdk`` (from ``sdk_frames``) holds the colour frames, depth frames and timestamps rgbde reads in ``path``."""
    rec = KinectRecording(path)
    caps = list(rec.captures(("color", "depth")))
    jpegs = jpeg_packets(path)
    assert len(caps) == len(sdk) == len(jpegs) >= 1
    for cap, (color, depth), jpeg in zip(caps, sdk, jpegs):
        assert color.format == k4a.IMAGE_FORMATS["mjpg"] and depth.format == k4a.IMAGE_FORMATS["depth16"]
        assert (color.device_t_us, depth.device_t_us) == (cap.color.t_us, cap.depth.t_us)
        assert color.data == jpeg  # the same JPEG, so the same pixels under the same decoder
        np.testing.assert_array_equal(decode_like_rgbde(color.data), cap.color.image)
        rgb = k4a.rgb_from_image(color)
        assert rgb.shape == cap.color.image.shape == (color.height, color.width, 3) and rgb.dtype == np.uint8
        np.testing.assert_array_equal(rgb, cv2.cvtColor(cv2.imdecode(np.frombuffer(jpeg, np.uint8),
                                                                     cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB))
        # OpenCV's libjpeg and FFmpeg upsample the chroma differently: close, not equal
        assert np.abs(rgb.astype(int) - cap.color.image).mean() < 2.0
        depth_m = k4a.depth_m_from_image(depth)
        assert depth_m.dtype == np.float32
        np.testing.assert_array_equal(depth_m, cap.depth.image)


@needs_sdk
def test_playback_gives_the_frames_and_timestamps_rgbde_reads():
    sdk = sdk_frames(MKV)
    assert_same_captures(MKV, sdk)
    assert sdk[0][0].device_t_us == 800_222  # tests/data/kinect/README.md


@needs_sdk
def test_playback_calibration_parses_to_rgbde_cameras():
    with k4a.Playback(MKV) as playback:
        raw = playback.raw_calibration()
    rec = KinectRecording(MKV)
    cal = parse_kinect_calibration(json.loads(raw), source="k4a_playback_get_raw_calibration")
    assert cal.color_camera("720p") == rec.rgb_camera and cal.depth_camera("nfov_unbinned") == rec.depth_camera
    np.testing.assert_array_equal(cal.T_rgb_depth, rec.T_rgb_depth)


@needs_sdk
def test_recorder_writes_what_both_readers_read_back(tmp_path):
    rec = KinectRecording(MKV)
    config = k4a.device_configuration(color_format="mjpg", color_resolution=rec.color_mode,
                                      depth_mode=rec.depth_mode, fps=round(rec.fps))
    out = tmp_path / "again.mkv"
    recorder = k4a.Recorder(out, config, where=out)  # no device: the SDK writes no serial, no calibration
    with k4a.Playback(MKV) as playback:
        for cap in playback.captures():
            recorder.write(cap)
            cap.release()
    recorder.close()
    recorder.close()  # once
    sdk = sdk_frames(out)
    assert_same_captures(out, sdk)
    original = sdk_frames(MKV)
    for (c0, d0), (c1, d1) in zip(original, sdk):
        assert (c0, d0) == (c1, d1)  # format, size, stride, timestamp and bytes
    assert KinectRecording(out).has_calibration is False
    with k4a.Playback(out) as playback, pytest.raises(InputError, match="k4a_playback_get_raw_calibration failed"):
        playback.raw_calibration()


@needs_sdk
def test_no_camera_here_is_one_line_naming_the_flag():
    from rgbde.live.sources import KinectDevice

    assert k4a.installed_count() == 0
    with pytest.raises(InputError) as err:
        KinectDevice()
    assert str(err.value) == "--kinect device: no Azure Kinect is connected"
    with pytest.raises(InputError) as err:  # opened anyway: the call's failure, with the SDK's reason
        k4a.Device(0)
    assert str(err.value).startswith("--kinect device: k4a_device_open(0) failed (")
    assert len(str(err.value).splitlines()) == 1


@needs_sdk
def test_a_failed_call_names_the_file_and_the_call(tmp_path):
    bad = tmp_path / "not.mkv"
    bad.write_bytes(b"not a Matroska file")
    with pytest.raises(InputError) as err:
        k4a.Playback(bad)
    assert str(err.value).startswith(f"{bad}: k4a_playback_open failed")
    assert len(str(err.value).splitlines()) == 1


@needs_sdk
def test_a_released_capture_is_refused():
    with k4a.Playback(MKV) as playback:
        cap = next(playback.captures())
        cap.release()
        cap.release()
        with pytest.raises(InputError, match="already released"):
            cap.color()


def test_missing_libraries_name_the_flag(monkeypatch):
    monkeypatch.setattr(k4a, "_bundle_files", lambda: [])
    monkeypatch.setattr(k4a, "_SDK", None)
    with pytest.raises(InputError) as err:
        k4a.load()
    assert str(err.value).startswith("--kinect device: the Azure Kinect SDK's libk4a.so and libk4arecord.so are "
                                     "not installed")
    assert "pyk4a-bundle" in k4a.sdk_problem()


def test_device_configuration_is_the_sdk_struct():
    assert ctypes.sizeof(k4a.DeviceConfiguration) == 36  # 9 four-byte members, the two bools padded (k4atypes.h)
    config = k4a.device_configuration(color_format="bgra32", color_resolution="1080p", depth_mode="wfov_unbinned",
                                      fps=15)
    assert (config.color_format, config.color_resolution, config.depth_mode, config.camera_fps) == (3, 2, 4, 1)
    assert config.synchronized_images_only and not config.disable_streaming_indicator
    with pytest.raises(InputError, match="--kinect device: unknown frame rate 60"):
        k4a.device_configuration(fps=60)


def test_images_become_arrays_without_the_sdk():
    bgra = np.arange(2 * 3 * 4, dtype=np.uint8).reshape(2, 3, 4)
    padded = np.zeros((2, 16), np.uint8)
    padded[:, :12] = bgra.reshape(2, 12)  # rows padded to a stride of 16 bytes
    image = k4a.K4aImage(k4a.IMAGE_FORMATS["bgra32"], 3, 2, 16, 0, padded.tobytes())
    np.testing.assert_array_equal(k4a.rgb_from_image(image), bgra[:, :, 2::-1])
    mm = np.array([[0, 1000, 1491], [3690, 1, 65535]], dtype="<u2")
    depth = k4a.K4aImage(k4a.IMAGE_FORMATS["depth16"], 3, 2, 6, 0, mm.tobytes())
    np.testing.assert_array_equal(k4a.depth_mm_from_image(depth), mm)
    np.testing.assert_array_equal(k4a.depth_m_from_image(depth), (mm / 1000.0).astype(np.float32))
    with pytest.raises(InputError, match="expected DEPTH16"):
        k4a.depth_m_from_image(image)
    with pytest.raises(InputError, match="colour format NV12 is not read"):
        k4a.rgb_from_image(k4a.K4aImage(k4a.IMAGE_FORMATS["nv12"], 3, 2, 3, 0, bytes(9)))
