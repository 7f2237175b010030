"""Azure Kinect recordings (``.mkv`` from ``k4arecorder``) without the Kinect SDK, through PyAV.

The Kinect recorder writes a Matroska file (Azure Kinect "recording file
format") with up to four tracks, named by their title:

=========  ==============================================  ==========================================
track      in the file                                     what the reader gives (per frame)
=========  ==============================================  ==========================================
``COLOR``  MJPG (JPEG per frame), or raw BGRA / NV12 /     ``image``: (H, W, 3) uint8, **RGB**
           YUY2; mode tag ``K4A_COLOR_MODE`` (MJPG_720P)
``DEPTH``  raw 16-bit grey (``b16g``, big-endian), mm,     ``image``: (H, W) float32 **metres**,
           0 = no measurement; ``K4A_DEPTH_MODE``          0 = missing (``m_from_mm``)
``IR``     raw 16-bit grey, ``K4A_IR_MODE``                ``image``: (H, W) uint16, raw IR counts
``IMU``    blocks of 40-byte samples: acc t [ns], acc      ``imu()``: ``IMU_DTYPE`` rows, t [us],
           [m/s^2] x3, gyro t [ns], gyro [rad/s] x3        m/s^2, rad/s
=========  ==============================================  ==========================================

plus the attachment ``calibration.json`` (the factory calibration, parsed by
``rgbde.calib.kinect_factory``) and tags such as ``K4A_START_OFFSET_NS``.

Timestamps. Matroska block times count from the start of the recording
(``file_t_us``, what ``ffprobe`` shows); the SDK's **device timestamp** is
that plus ``K4A_START_OFFSET_NS`` (``t_us``): pyk4a's test recording has one
capture at ``file_t_us`` 463 945 us, device time 800 222 us. Device time is the
Kinect's clock since its sensors started, the one its sync pulses follow.

Everything streams: PyAV reads one packet at a time, and ``frames`` /
``captures`` decode one frame at a time. A truncated file (the Matroska
segment declares more bytes than the file has, or a frame's data is cut short)
raises ``InputError`` naming the file.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import US_PER_S, m_from_mm, us_from_ns

VIDEO_TRACKS = ("color", "depth", "ir")
_TITLES = {"COLOR": "color", "DEPTH": "depth", "IR": "ir", "IMU": "imu"}
#: Raw colour formats of the Kinect and the PyAV pixel formats they decode as.
RAW_COLOR_FORMATS = ("bgra", "nv12", "yuyv422")
IMU_SAMPLE_BYTES = 40
IMU_DTYPE = np.dtype([("acc_t_us", "<i8"), ("acc", "<f4", (3,)), ("gyro_t_us", "<i8"), ("gyro", "<f4", (3,))])
_IMU_RAW = np.dtype([("acc_t_ns", "<u8"), ("acc", "<f4", (3,)), ("gyro_t_ns", "<u8"), ("gyro", "<f4", (3,))])

_DEPTH_MODE_BY_SIZE = {(640, 576): "nfov_unbinned", (320, 288): "nfov_2x2binned", (1024, 1024): "wfov_unbinned",
                       (512, 512): "wfov_2x2binned"}
_COLOR_MODE_BY_HEIGHT = {720: "720p", 1080: "1080p", 1440: "1440p", 1536: "1536p", 2160: "2160p", 3072: "3072p"}


def _us_from_ns(ns: int) -> int:
    """Kinect tags and IMU samples are in ns; the conversion itself lives in the conventions module."""
    return int(us_from_ns(int(ns)))


# --------------------------------------------------------------------------- containers


@dataclass(frozen=True)
class KinectTrack:
    """One track of a Kinect recording."""

    name: str  # color, depth, ir, imu
    index: int  # stream index in the file
    codec: str  # mjpeg, rawvideo, ... ("" for the IMU)
    pix_fmt: str | None  # yuvj422p, gray16be, bgra, nv12, yuyv422
    width: int | None
    height: int | None
    mode: str | None  # the K4A_*_MODE tag, e.g. MJPG_720P, NFOV_UNBINNED, ACTIVE
    fps: float | None
    time_base: Fraction

    def to_dict(self) -> dict:
        return {"name": self.name, "index": self.index, "codec": self.codec, "pix_fmt": self.pix_fmt,
                "size": None if self.width is None else [self.width, self.height], "mode": self.mode, "fps": self.fps}


@dataclass(frozen=True)
class KinectFrame:
    """One decoded frame of a video track.

    ``image``: colour (H, W, 3) uint8 RGB; depth (H, W) float32 [m], 0 = missing;
    IR (H, W) uint16. ``t_us``: device timestamp [us]; ``file_t_us``: Matroska
    time [us] from the start of the recording; ``index``: frame number in its track.
    ``image`` is None for captures read with ``decode=False``.
    """

    track: str
    index: int
    t_us: int
    file_t_us: int
    image: np.ndarray | None = field(repr=False)


@dataclass(frozen=True)
class KinectCapture:
    """The frames the Kinect took together (any of them may be missing)."""

    index: int
    t_us: int  # device timestamp of the colour frame, else of the depth / IR frame
    color: KinectFrame | None = None
    depth: KinectFrame | None = None
    ir: KinectFrame | None = None


# --------------------------------------------------------------------------- Matroska checks


def _vint(buf: bytes, i: int, *, keep_marker: bool) -> tuple[int, int, bool]:
    """EBML variable-length integer at ``buf[i]`` -> (value, next index, all value bits set)."""
    if i >= len(buf):
        raise IndexError
    first = buf[i]
    n = 1
    while n <= 8 and not first & (0x80 >> (n - 1)):
        n += 1
    if n > 8:
        raise ValueError("invalid EBML integer")
    value = first if keep_marker else first & ((0x80 >> (n - 1)) - 1)
    for k in range(1, n):
        value = (value << 8) | buf[i + k]
    unknown = not keep_marker and value == (1 << (7 * n)) - 1
    return value, i + n, unknown


def check_matroska(path: Path) -> None:
    """Refuse a file that is not Matroska, or whose segment is cut short (reads 64 bytes)."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        head = f.read(64)
    try:
        ebml_id, i, _ = _vint(head, 0, keep_marker=True)
        if ebml_id != 0x1A45DFA3:
            raise InputError(path, "is not a Matroska (.mkv) file (no EBML header)")
        header_size, i, _ = _vint(head, i, keep_marker=False)
        i += header_size
        seg_id, i, _ = _vint(head, i, keep_marker=True)
        if seg_id != 0x18538067:
            raise InputError(path, "is not a Matroska file (no Segment after the EBML header)")
        seg_size, i, unknown = _vint(head, i, keep_marker=False)
    except (IndexError, ValueError):
        raise InputError(path, f"is not a Matroska (.mkv) file, or is truncated ({size} bytes)") from None
    if not unknown:
        if i + seg_size > size:
            raise InputError(path, f"is truncated: its Matroska segment needs {i + seg_size} bytes, the file has "
                                   f"{size} (the copy or the recording was cut off)")
        return
    # A segment of unknown size (a recorder that never finished): walk its top-level
    # elements (clusters, cues, ...) by their sizes; the last one must end in the file.
    with open(path, "rb") as f:
        pos = i
        while pos < size:
            f.seek(pos)
            head = f.read(16)
            try:
                _, j, _ = _vint(head, 0, keep_marker=True)
                elem_size, j, elem_unknown = _vint(head, j, keep_marker=False)
            except (IndexError, ValueError):
                raise InputError(path, f"is truncated or corrupt: no complete Matroska element at byte {pos}") from None
            if elem_unknown:
                return  # a live-written cluster: its end cannot be checked
            end = pos + j + elem_size
            if end > size:
                raise InputError(path, f"is truncated: the Matroska element at byte {pos} needs {end} bytes, the "
                                       f"file has {size} (the copy or the recording was cut off)")
            pos = end


def _open_container(path: Path):
    import av

    try:
        return av.open(str(path))
    except av.error.FFmpegError as exc:
        raise InputError(path, f"cannot be opened as a Matroska recording: {exc}") from None
    except UnicodeDecodeError as exc:  # PyAV decodes the file's tags as UTF-8
        raise InputError(path, f"is corrupt: a tag or track name is not UTF-8 text ({exc})") from None


def _fraction(x) -> Fraction:
    return Fraction(x.numerator, x.denominator) if x is not None else Fraction(1, US_PER_S)


def _us(pts: int, time_base: Fraction) -> int:
    """Stream time ``pts * time_base`` [s] -> integer microseconds (exact for the Kinect's 1/1e6 base)."""
    return round(Fraction(int(pts)) * time_base * US_PER_S)


# --------------------------------------------------------------------------- the recording


class KinectRecording:
    """An Azure Kinect ``.mkv`` recording, read frame by frame.

    Example:
        >>> rec = KinectRecording("tests/data/kinect/pyk4a_recording.mkv")
        >>> rec.color_mode, rec.depth_mode, rec.rgb_camera.size
        ('720p', 'nfov_unbinned', (1280, 720))
        >>> for cap in rec.captures():  # decodes every frame (seconds)  # doctest: +SKIP
        ...     rgb, depth_m = cap.color.image, cap.depth.image

    Opening reads the header only (tracks, tags, attachment list); nothing is
    decoded until asked. ``calibration`` raises ``InputError`` when the file has
    no ``calibration.json`` attachment.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        if not self.path.is_file():
            raise InputError(self.path, "no such file")
        check_matroska(self.path)
        container = _open_container(self.path)
        try:
            self.tags = {str(k): str(v) for k, v in container.metadata.items()}
            self.tracks = self._read_tracks(container)
            self._calibration_json = None
            for att in container.streams.attachments:
                if str(att.name).lower() == "calibration.json" or "K4A_CALIBRATION_FILE" in att.metadata:
                    self._calibration_json = bytes(att.data)
                    break
        except UnicodeDecodeError as exc:  # PyAV decodes tags and track names as UTF-8
            raise InputError(self.path, f"is corrupt: a tag or track name is not UTF-8 text ({exc})") from None
        finally:
            container.close()
        if not any(name in self.tracks for name in VIDEO_TRACKS):
            raise InputError(self.path, "has no COLOR, DEPTH or IR track: not an Azure Kinect recording")
        self.start_offset_us = _us_from_ns(self._int_tag("K4A_START_OFFSET_NS"))
        self.depth_delay_us = _us_from_ns(self._int_tag("K4A_DEPTH_DELAY_NS"))
        self._calibration = None

    def _int_tag(self, name: str) -> int:
        text = self.tags.get(name, "0") or "0"
        try:
            return int(text)
        except ValueError:
            raise InputError(self.path, f"tag {name} must be an integer [ns], got {text[:40]!r}") from None

    def _read_tracks(self, container) -> dict[str, KinectTrack]:
        tracks = {}
        for s in container.streams:
            title = str(s.metadata.get("title", "")).upper()
            name = _TITLES.get(title)
            if name is None or name in tracks:
                continue
            ctx = s.codec_context
            mode_key = {"color": "K4A_COLOR_MODE", "depth": "K4A_DEPTH_MODE", "ir": "K4A_IR_MODE",
                        "imu": "K4A_IMU_MODE"}[name]
            rate = getattr(s, "average_rate", None) or getattr(s, "guessed_rate", None)
            tracks[name] = KinectTrack(
                name=name, index=s.index,
                codec="" if ctx is None else str(ctx.name),
                pix_fmt=None if ctx is None or name == "imu" else (None if ctx.pix_fmt is None else str(ctx.pix_fmt)),
                width=None if ctx is None or name == "imu" else int(ctx.width),
                height=None if ctx is None or name == "imu" else int(ctx.height),
                mode=s.metadata.get(mode_key), fps=None if rate is None else float(rate),
                time_base=_fraction(s.time_base))
        return tracks

    # ------------------------------------------------------------------ modes and calibration

    def require(self, *names: str) -> None:
        """``InputError`` unless the recording has all these tracks."""
        missing = [n for n in names if n not in self.tracks]
        if missing:
            have = ", ".join(t.upper() for t in self.tracks) or "none"
            raise InputError(self.path, f"has no {' or '.join(m.upper() for m in missing)} track "
                                        f"(tracks: {have}); record with it enabled")

    @property
    def fps(self) -> float | None:
        """Frame rate of the video tracks [Hz] (from the tracks' default duration)."""
        for name in VIDEO_TRACKS:
            if name in self.tracks and self.tracks[name].fps:
                return self.tracks[name].fps
        return None

    @property
    def color_mode(self) -> str | None:
        """Colour resolution as ``rgbde.calib.kinect_factory`` names it (``720p`` ...), or None."""
        t = self.tracks.get("color")
        if t is None:
            return None
        if t.mode and "_" in t.mode:
            return t.mode.split("_", 1)[1].lower()
        return _COLOR_MODE_BY_HEIGHT.get(t.height)

    @property
    def depth_mode(self) -> str | None:
        """Depth mode (``nfov_unbinned`` ...; ``passive_ir`` for IR only), or None."""
        t = self.tracks.get("depth")
        if t is not None:
            return t.mode.lower() if t.mode else _DEPTH_MODE_BY_SIZE.get((t.width, t.height))
        ir = self.tracks.get("ir")
        if ir is not None and (ir.mode or "").upper() == "PASSIVE":
            return "passive_ir"
        return None if ir is None else _DEPTH_MODE_BY_SIZE.get((ir.width, ir.height))

    @property
    def has_calibration(self) -> bool:
        return self._calibration_json is not None

    @property
    def calibration(self):
        """The attached factory calibration (``rgbde.calib.kinect_factory.KinectFactoryCalibration``)."""
        if self._calibration is None:
            from rgbde.calib.kinect_factory import parse_kinect_calibration

            if self._calibration_json is None:
                raise InputError(self.path, "has no calibration.json attachment (the Kinect recorder attaches one; "
                                            "was the file re-muxed?); give the cameras in the rig file instead")
            try:
                data = json.loads(self._calibration_json.decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise InputError(self.path, f"its calibration.json attachment is not valid JSON ({exc})") from None
            self._calibration = parse_kinect_calibration(data, source=str(self.path))
        return self._calibration

    @property
    def calibration_json(self) -> bytes | None:
        """The raw attachment, or None."""
        return self._calibration_json

    @property
    def rgb_camera(self):
        """Factory ``CameraModel`` of the colour camera in the recording's colour mode."""
        self.require("color")
        return self.calibration.color_camera(self.color_mode or "720p")

    @property
    def depth_camera(self):
        """Factory ``CameraModel`` of the depth (and IR) camera in the recording's depth mode."""
        return self.calibration.depth_camera(self.depth_mode or "nfov_unbinned")

    @property
    def T_rgb_depth(self) -> np.ndarray:
        """(4, 4) factory extrinsics: depth-camera points -> colour-camera points [m]."""
        return self.calibration.T_rgb_depth

    # ------------------------------------------------------------------ decoding

    def _decode(self, track: KinectTrack, packet, index: int) -> KinectFrame:
        file_t = _us(packet.pts, track.time_base)
        raw = bytes(packet)
        where = f"{track.name.upper()} frame {index} (t = {file_t} us)"
        if track.name in ("depth", "ir") and track.pix_fmt in ("gray16be", "gray16le"):
            expected = track.width * track.height * 2
            if len(raw) != expected:
                raise InputError(self.path, f"{where} holds {len(raw)} bytes, expected {expected}: the file is "
                                            "truncated or corrupt")
            dtype = ">u2" if track.pix_fmt == "gray16be" else "<u2"
            img = np.frombuffer(raw, dtype=dtype).reshape(track.height, track.width).astype(np.uint16)
        else:
            if track.codec == "mjpeg" and b"\xff\xd9" not in raw[-64:]:
                raise InputError(self.path, f"{where}: its JPEG data has no end marker: the file is truncated or "
                                            "corrupt")
            img = self._decode_with_ffmpeg(track, packet, where)
        if track.name == "depth":
            img = m_from_mm(img).astype(np.float32)
        return KinectFrame(track.name, index, file_t + self.start_offset_us, file_t, img)

    def _decode_with_ffmpeg(self, track: KinectTrack, packet, where: str) -> np.ndarray:
        import av

        try:
            frames = packet.decode()
        except av.error.FFmpegError as exc:
            raise InputError(self.path, f"{where} cannot be decoded ({exc}): the file is truncated or "
                                        "corrupt") from None
        if len(frames) != 1:
            raise InputError(self.path, f"{where} decoded to {len(frames)} images, expected 1")
        frame = frames[0]
        if (frame.width, frame.height) != (track.width, track.height):
            raise InputError(self.path, f"{where} is {frame.width}x{frame.height}, its track says "
                                        f"{track.width}x{track.height}")
        if track.name == "color":
            return np.ascontiguousarray(frame.to_ndarray(format="rgb24"))
        return np.ascontiguousarray(frame.to_ndarray(format="gray16le")).astype(np.uint16)

    def _packets(self, names: tuple[str, ...]) -> Iterator[tuple[KinectTrack, object]]:
        """(track, packet) of the named tracks in file order, skipping Matroska's empty flush packets."""
        import av

        tracks = [self.tracks[n] for n in names if n in self.tracks]
        if not tracks:
            return
        by_index = {t.index: t for t in tracks}
        container = _open_container(self.path)
        try:
            streams = [container.streams[t.index] for t in tracks]
            for s in streams:  # one packet in, one image out: no frame-threading delay
                if s.type == "video" and s.codec_context is not None:
                    s.codec_context.thread_type = "SLICE"
            demux = container.demux(streams)
            while True:
                try:
                    packet = next(demux)
                except StopIteration:
                    return
                except av.error.FFmpegError as exc:
                    raise InputError(self.path, f"cannot be read further ({exc}): truncated or corrupt") from None
                if packet.size == 0 or packet.pts is None:
                    continue
                yield by_index[packet.stream.index], packet
        finally:
            container.close()

    def frames(self, track: str) -> Iterator[KinectFrame]:
        """Decoded frames of one video track (``color``, ``depth`` or ``ir``), one at a time."""
        if track not in VIDEO_TRACKS:
            raise InputError("track", f"unknown track {track!r}; expected one of {VIDEO_TRACKS}")
        self.require(track)
        for n, (t, packet) in enumerate(self._packets((track,))):
            yield self._decode(t, packet, n)

    def captures(self, tracks: tuple[str, ...] = VIDEO_TRACKS, *, decode: bool = True) -> Iterator[KinectCapture]:
        """Captures in time order, each with the decoded frames of ``tracks`` taken together.

        ``decode=False`` gives the same captures with ``image`` None (timestamps only, fast).

        Frames of one capture share the device timestamp (depth and IR later by
        ``K4A_DEPTH_DELAY_NS``); a frame more than half a frame period away, or a
        second frame of a track, starts the next capture.
        """
        tracks = tuple(t for t in tracks if t in VIDEO_TRACKS)
        if not any(t in self.tracks for t in tracks):
            self.require(*tracks)
        half_period = round(US_PER_S / (2 * self.fps)) if self.fps else US_PER_S // 60
        counts = dict.fromkeys(VIDEO_TRACKS, 0)
        current: dict[str, KinectFrame] = {}
        current_t: int | None = None
        n = 0
        for track, packet in self._packets(tracks):
            if decode:
                frame = self._decode(track, packet, counts[track.name])
            else:
                file_t = _us(packet.pts, track.time_base)
                frame = KinectFrame(track.name, counts[track.name], file_t + self.start_offset_us, file_t, None)
            counts[track.name] += 1
            t = frame.t_us - (self.depth_delay_us if track.name != "color" else 0)
            if current and (track.name in current or abs(t - current_t) > half_period):
                yield self._capture(n, current)
                n += 1
                current = {}
            if not current:
                current_t = t
            current[track.name] = frame
        if current:
            yield self._capture(n, current)

    @staticmethod
    def _capture(n: int, frames: dict[str, KinectFrame]) -> KinectCapture:
        first = frames.get("color") or frames.get("depth") or frames.get("ir")
        return KinectCapture(n, first.t_us, frames.get("color"), frames.get("depth"), frames.get("ir"))

    def imu(self) -> np.ndarray:
        """All IMU samples (``IMU_DTYPE``: device times [us], acc [m/s^2], gyro [rad/s]); empty without IMU."""
        parts = []
        for track, packet in self._packets(("imu",)):
            raw = bytes(packet)
            if len(raw) % IMU_SAMPLE_BYTES:
                t = _us(packet.pts, track.time_base)
                raise InputError(self.path, f"IMU block at t = {t} us holds {len(raw)} bytes, not a multiple of "
                                            f"{IMU_SAMPLE_BYTES}: the file is truncated or corrupt")
            s = np.frombuffer(raw, dtype=_IMU_RAW)
            out = np.empty(s.shape[0], dtype=IMU_DTYPE)
            out["acc_t_us"] = us_from_ns(s["acc_t_ns"])
            out["gyro_t_us"] = us_from_ns(s["gyro_t_ns"])
            out["acc"], out["gyro"] = s["acc"], s["gyro"]
            parts.append(out)
        return np.concatenate(parts) if parts else np.zeros(0, dtype=IMU_DTYPE)

    def count(self) -> dict[str, dict]:
        """Per track: frames (IMU: samples) and first/last device and file timestamps, without decoding."""
        out = {}
        for name in self.tracks:
            out[name] = {"count": 0, "t_first_us": None, "t_last_us": None, "file_t_first_us": None,
                         "file_t_last_us": None}
        for track, packet in self._packets(tuple(self.tracks)):
            d = out[track.name]
            file_t = _us(packet.pts, track.time_base)
            if track.name == "imu":
                samples = np.frombuffer(bytes(packet)[: packet.size // IMU_SAMPLE_BYTES * IMU_SAMPLE_BYTES],
                                        dtype=_IMU_RAW)
                d["count"] += int(samples.size)
                if samples.size == 0:
                    continue
                lo, hi = _us_from_ns(int(samples["acc_t_ns"].min())), _us_from_ns(int(samples["acc_t_ns"].max()))
            else:
                d["count"] += 1
                lo = hi = file_t + self.start_offset_us
            d["t_first_us"] = lo if d["t_first_us"] is None else min(d["t_first_us"], lo)
            d["t_last_us"] = hi if d["t_last_us"] is None else max(d["t_last_us"], hi)
            d["file_t_first_us"] = file_t if d["file_t_first_us"] is None else min(d["file_t_first_us"], file_t)
            d["file_t_last_us"] = file_t if d["file_t_last_us"] is None else max(d["file_t_last_us"], file_t)
        return out


__all__ = ["IMU_DTYPE", "KinectCapture", "KinectFrame", "KinectRecording", "KinectTrack", "check_matroska"]
