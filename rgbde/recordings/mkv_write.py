"""Azure Kinect recordings written the way libk4arecord writes them: a small Matroska (EBML) writer of our own.

Why a writer of our own, and not FFmpeg's output patched afterwards. The SDK's
playback (``k4a_playback_open``, ``matroska_read.cpp``) accepts only a narrow
layout: video tracks with the codec ID ``V_MS/VFW/FOURCC`` and a 40-byte
BITMAPINFOHEADER as CodecPrivate (FOURCC ``MJPG``, ``b16g``, ``NV12``,
``YUY2`` or ``BGRA``), a frame period of 5, 15 or 30 fps, and each tag in a
Tag element of its own (its ``get_tag`` reads only the first SimpleTag of
each Tag), the ``K4A_*_TRACK`` tags naming the tracks' UIDs. FFmpeg's Matroska
muxer (through PyAV) cannot write that: it gives MJPEG the codec ID
``V_MJPEG`` with no option to change it, groups a track's tags in one Tag,
writes new UIDs and a ``DURATION`` tag, and cannot mux the IMU track at all.
Patching its output means growing the Tracks and Tags elements in place
(every CodecID and CodecPrivate longer, one Tag per tag) and then moving or
re-pointing what follows (SeekHead, Cues, cluster positions), all keyed to
FFmpeg's layout of the day, and it would still leave the IMU out. No
maintained Python library muxes Matroska with chosen codec IDs: rgbde's
environment has PyAV (FFmpeg) only; PyPI has generic EBML codecs
(``ebmlite``, maintained; ``python-ebml``, last released 2014) and wrappers of
mkvtoolnix's command-line tools, none of which lays out clusters, blocks, cues
and seek positions. An EBML codec would replace only the few lines below
that encode an element (an ID, a size, a payload), so it is not worth a
dependency; this module writes the part of Matroska libk4arecord uses
directly, laid out as the shipped k4arecorder file
``tests/data/kinect/pyk4a_recording.mkv`` is (``tests/test_mkv_write.py``
compares the two element by element):

* EBML header: DocType ``matroska``, DocTypeVersion / ReadVersion 2;
* Segment: SeekHead (Info, Tracks, Attachments, Tags, Cues), Info
  (TimestampScale 1000 ns: block times in microseconds, as the Kinect
  recorder writes them; Title; Duration), Tracks (``COLOR`` / ``DEPTH`` /
  ``IR`` as VFW tracks with their BITMAPINFOHEADER and DefaultDuration,
  ``IMU`` as a subtitle track ``S_K4A/IMU``), Attachments
  (``calibration.json``), Tags (one SimpleTag per Tag; ``K4A_<T>_TRACK`` and
  ``K4A_<T>_MODE`` target their track's UID, ``K4A_CALIBRATION_FILE`` the
  attachment's, the others the whole file), Clusters (a Timestamp, a
  SimpleBlock per video frame, a BlockGroup with BlockDuration per IMU block,
  a CRC-32 as libmatroska writes it), Cues (one CuePoint per cluster with a
  video frame). An IMU block of several samples is laced as libmatroska laces
  frames of one size (fixed-size lacing, one 40-byte sample per frame): the
  SDK's playback reads sample k of a block as the block's frame k and refuses
  a frame of another size; FFmpeg splits the frames into packets, timed within
  the block's BlockDuration.

A file that is never closed (the process killed) is still readable up to its
last finished cluster: the Segment is written with the "unknown" size, the
Cues' SeekHead entry and the Duration as Void elements, each cluster is
flushed whole, and ``close`` fills them in (rgbde's reader, FFmpeg and the
SDK's playback read such a file: tests/test_mkv_write.py, docs/live.md). A
file closed without a block gets one empty cluster, without which FFmpeg
does not open it.

What is not written: DateUTC (the source's date is not kept), custom tracks
and attachments other than the calibration, per-track tags other than the
mode (libk4arecord writes no others).
"""

from __future__ import annotations

import os
import secrets
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from rgbde.errors import InputError
from rgbde.recordings.mkv import IMU_SAMPLE_BYTES

# --------------------------------------------------------------------------- EBML

#: Element IDs (Matroska specification), with their marker bits.
EBML, SEGMENT, SEEK_HEAD, SEEK, SEEK_ID, SEEK_POSITION = 0x1A45DFA3, 0x18538067, 0x114D9B74, 0x4DBB, 0x53AB, 0x53AC
INFO, TIMESTAMP_SCALE, MUXING_APP, WRITING_APP, TITLE, DURATION = 0x1549A966, 0x2AD7B1, 0x4D80, 0x5741, 0x7BA9, 0x4489
TRACKS, TRACK_ENTRY, TRACK_NUMBER, TRACK_UID, TRACK_TYPE = 0x1654AE6B, 0xAE, 0xD7, 0x73C5, 0x83
CODEC_ID, TRACK_NAME, CODEC_PRIVATE, DEFAULT_DURATION = 0x86, 0x536E, 0x63A2, 0x23E383
VIDEO, PIXEL_WIDTH, PIXEL_HEIGHT = 0xE0, 0xB0, 0xBA
ATTACHMENTS, ATTACHED_FILE, FILE_NAME, FILE_MIME_TYPE, FILE_DATA, FILE_UID = (0x1941A469, 0x61A7, 0x466E, 0x4660,
                                                                             0x465C, 0x46AE)
TAGS, TAG, TARGETS, TARGET_TYPE, TAG_TRACK_UID, TAG_ATTACHMENT_UID = 0x1254C367, 0x7373, 0x63C0, 0x63CA, 0x63C5, 0x63C6
SIMPLE_TAG, TAG_NAME, TAG_STRING = 0x67C8, 0x45A3, 0x4487
CLUSTER, CLUSTER_TIMESTAMP, SIMPLE_BLOCK, BLOCK_GROUP, BLOCK, BLOCK_DURATION = 0x1F43B675, 0xE7, 0xA3, 0xA0, 0xA1, 0x9B
CUES, CUE_POINT, CUE_TIME, CUE_TRACK_POSITIONS, CUE_TRACK, CUE_CLUSTER_POSITION = (0x1C53BB6B, 0xBB, 0xB3, 0xB7, 0xF7,
                                                                                  0xF1)
CRC32, VOID = 0xBF, 0xEC

#: Matroska TrackType values.
TRACK_TYPE_VIDEO, TRACK_TYPE_SUBTITLE = 1, 0x11
#: An 8-byte EBML size whose value bits are all set: "unknown" (a segment still being written).
UNKNOWN_SIZE_8 = b"\x01\xff\xff\xff\xff\xff\xff\xff"
#: Block flags: no lacing; fixed-size lacing (the frame count - 1 follows the flags, then the frames).
_NO_LACING, _FIXED_LACING = 0x00, 0x04
#: Frames one laced block can hold (its count is one byte).
MAX_LACED_FRAMES = 256
#: Block times are signed 16-bit offsets from their cluster's timestamp [us].
MAX_BLOCK_OFFSET_US = 32_767
#: TimestampScale [ns per tick]: ticks of 1 us, as libk4arecord writes them.
TIMESTAMP_SCALE_NS = 1000
#: DefaultDuration [ns] of the Kinect's frame rates, as libk4arecord writes it (one second // fps); the SDK's
#: playback accepts no other rate.
FRAME_PERIOD_NS = {5: 200_000_000, 15: 66_666_666, 30: 33_333_333}
#: BITMAPINFOHEADER per FOURCC, as libk4arecord's populate_bitmap_info_header fills it: bits per pixel and the
#: image size in bytes per pixel as a fraction (0 for the variable-size JPEG).
_BITMAP_FORMATS = {"MJPG": (24, 0, 1), "b16g": (16, 2, 1), "NV12": (12, 3, 2), "YUY2": (16, 2, 1),
                   "BGRA": (32, 4, 1)}
_BIH = struct.Struct("<IiiHH4sIiiII")


def ebml_id(value: int) -> bytes:
    """An element ID as written (its marker bits are part of the value)."""
    return value.to_bytes((value.bit_length() + 7) // 8, "big")


def ebml_size(n: int, width: int | None = None) -> bytes:
    """``n`` as an EBML variable-size integer, in the fewest bytes (or ``width`` bytes)."""
    if width is None:
        width = 1
        while n >= (1 << (7 * width)) - 1:  # all value bits set means "unknown"
            width += 1
    if width > 8 or n >= (1 << (7 * width)) - 1:
        raise ValueError(f"{n} does not fit an EBML size of {width} bytes")
    return ((1 << (7 * width)) | n).to_bytes(width, "big")


def element(eid: int, payload: bytes) -> bytes:
    return ebml_id(eid) + ebml_size(len(payload)) + payload


def uint_element(eid: int, value: int, width: int | None = None) -> bytes:
    n = width if width is not None else max(1, (value.bit_length() + 7) // 8)
    return element(eid, value.to_bytes(n, "big"))


def str_element(eid: int, text: str) -> bytes:
    return element(eid, text.encode("utf-8"))


def float_element(eid: int, value: float) -> bytes:
    return element(eid, struct.pack(">d", value))


def master(eid: int, *children: bytes, crc: bool = False) -> bytes:
    """A master element; ``crc``: with a CRC-32 first child over the others, as libmatroska writes it."""
    body = b"".join(children)
    if crc:
        body = element(CRC32, struct.pack("<I", zlib.crc32(body))) + body
    return element(eid, body)


def void(total: int) -> bytes:
    """A Void element of exactly ``total`` bytes (at least 2)."""
    if total < 2:
        raise ValueError("a Void element takes at least 2 bytes")
    width = 1 if total - 2 < 127 else 8
    return ebml_id(VOID) + ebml_size(total - 1 - width, width) + bytes(total - 1 - width)


# --------------------------------------------------------------------------- what the file holds


def bitmap_info_header(fourcc: str, width: int, height: int) -> bytes:
    """The 40-byte BITMAPINFOHEADER of a Kinect track (CodecPrivate), byte for byte what libk4arecord writes."""
    if fourcc not in _BITMAP_FORMATS:
        raise ValueError(f"unknown Kinect image format {fourcc!r}; expected one of {sorted(_BITMAP_FORMATS)}")
    bits, num, den = _BITMAP_FORMATS[fourcc]
    return _BIH.pack(_BIH.size, width, height, 1, bits, fourcc.encode("ascii"), width * height * num // den,
                     0, 0, 0, 0)


def new_uid(taken: set[int] | None = None) -> int:
    """A random non-zero 60-bit Matroska UID (libk4arecord's kind), not in ``taken``."""
    while True:
        uid = secrets.randbits(60)
        if uid and (taken is None or uid not in taken):
            return uid


@dataclass(frozen=True)
class K4aTrack:
    """One track: ``name`` COLOR, DEPTH, IR or IMU; video tracks have ``fourcc``, size and ``frame_period_ns``.

    ``mode`` is the value of its ``K4A_<name>_MODE`` tag (MJPG_720P, NFOV_UNBINNED, ACTIVE, ON), None for none.
    """

    name: str
    uid: int
    fourcc: str | None = None
    width: int | None = None
    height: int | None = None
    frame_period_ns: int | None = None
    mode: str | None = None

    @property
    def is_video(self) -> bool:
        return self.name != "IMU"

    def entry(self, number: int) -> bytes:
        """Its TrackEntry (``number`` from 1, in file order)."""
        head = [uint_element(TRACK_NUMBER, number), uint_element(TRACK_UID, self.uid, 8)]
        if not self.is_video:
            return master(TRACK_ENTRY, *head, uint_element(TRACK_TYPE, TRACK_TYPE_SUBTITLE),
                          str_element(CODEC_ID, "S_K4A/IMU"), str_element(TRACK_NAME, self.name))
        return master(TRACK_ENTRY, *head, uint_element(TRACK_TYPE, TRACK_TYPE_VIDEO),
                      str_element(CODEC_ID, "V_MS/VFW/FOURCC"), str_element(TRACK_NAME, self.name),
                      element(CODEC_PRIVATE, bitmap_info_header(self.fourcc, self.width, self.height)),
                      uint_element(DEFAULT_DURATION, self.frame_period_ns),
                      master(VIDEO, uint_element(PIXEL_WIDTH, self.width), uint_element(PIXEL_HEIGHT, self.height)))


@dataclass(frozen=True)
class K4aAttachment:
    """An attached file; ``tag``: the (name, value) of the tag that targets it (``K4A_CALIBRATION_FILE``)."""

    name: str
    data: bytes = field(repr=False)
    uid: int
    mimetype: str = "application/octet-stream"
    tag: tuple[str, str] | None = None


def _tag(name: str, value: str, target_type: str | None = None, target_eid: int = 0, uid: int = 0) -> bytes:
    targets = b"" if target_type is None else str_element(TARGET_TYPE, target_type) + uint_element(target_eid, uid, 8)
    return master(TAG, element(TARGETS, targets), master(SIMPLE_TAG, str_element(TAG_NAME, name),
                                                         str_element(TAG_STRING, value)))


# --------------------------------------------------------------------------- the writer


class K4aMkvWriter:
    """Writes a Kinect recording block by block; ``close`` (or leaving the ``with``) finishes the file.

    ``tags``: the file's other tags, (name, value) in order (``K4A_DEPTH_DELAY_NS``, ``K4A_START_OFFSET_NS``,
    ...). Blocks go in with ``write(track, file_t_us, data)``, times in the file's microseconds (device time
    minus ``K4A_START_OFFSET_NS``), non-decreasing within a track; a cluster holds at most
    ``MAX_BLOCK_OFFSET_US`` of them. The file is written where ``path`` says, growing cluster by cluster (a
    reader of a file being written sees the clusters so far); for an all-or-nothing output write to
    ``rgbde.io.atomic.atomic_write_path`` (``remux_kinect`` does).
    """

    def __init__(self, path: str | os.PathLike, tracks: list[K4aTrack], *, tags: list[tuple[str, str]] = (),
                 attachments: list[K4aAttachment] = (), title: str = "Azure Kinect",
                 writing_app: str = "rgbde"):
        self.path = Path(path)
        names = [t.name for t in tracks]
        if not tracks or len(set(names)) != len(names) or not set(names) <= {"COLOR", "DEPTH", "IR", "IMU"}:
            raise InputError(self.path, f"cannot write Kinect tracks {names}: expected distinct COLOR, DEPTH, IR, "
                                        "IMU")
        for t in tracks:
            if t.is_video and (t.fourcc not in _BITMAP_FORMATS or not t.width or not t.height
                               or t.frame_period_ns not in FRAME_PERIOD_NS.values()):
                raise InputError(self.path, f"track {t.name}: {t.fourcc} {t.width}x{t.height} at "
                                            f"{t.frame_period_ns} ns per frame is not a Kinect video format the "
                                            f"SDK plays (FOURCC {sorted(_BITMAP_FORMATS)}, 5/15/30 fps)")
        self.tracks = list(tracks)
        self._number = {t.name: k + 1 for k, t in enumerate(self.tracks)}
        self._last_t = dict.fromkeys(names, -1)
        self._cluster: list[bytes] = []
        self._cluster_t: int | None = None
        self._cluster_cue: tuple[int, int] | None = None  # (time, track number) of its first video block
        self._cues: list[tuple[int, int, int]] = []  # (time, track number, cluster position)
        self._max_t: int | None = None
        self.num_blocks = 0
        self._file = open(self.path, "wb")
        try:
            self._write_head(tags, attachments, title, writing_app)
        except BaseException:
            self._file.close()
            raise

    # ------------------------------------------------------------------ the head

    def _write_head(self, tags, attachments, title, writing_app) -> None:
        head = master(EBML, uint_element(0x4286, 1), uint_element(0x42F7, 1), uint_element(0x42F2, 4),
                      uint_element(0x42F3, 8), str_element(0x4282, "matroska"), uint_element(0x4287, 2),
                      uint_element(0x4285, 2))
        self._duration_void = void(len(float_element(DURATION, 0.0)))
        info = master(INFO, uint_element(TIMESTAMP_SCALE, TIMESTAMP_SCALE_NS), str_element(MUXING_APP, writing_app),
                      str_element(WRITING_APP, writing_app), str_element(TITLE, title), self._duration_void)
        tracks = master(TRACKS, *(t.entry(k + 1) for k, t in enumerate(self.tracks)))
        att = (master(ATTACHMENTS, *(master(ATTACHED_FILE, str_element(FILE_NAME, a.name),
                                            str_element(FILE_MIME_TYPE, a.mimetype), element(FILE_DATA, a.data),
                                            uint_element(FILE_UID, a.uid, 8)) for a in attachments))
               if attachments else b"")
        tag_list = []
        for t in self.tracks:
            tag_list.append(_tag(f"K4A_{t.name}_TRACK", str(t.uid), "TRACK", TAG_TRACK_UID, t.uid))
            if t.mode is not None:
                tag_list.append(_tag(f"K4A_{t.name}_MODE", t.mode, "TRACK", TAG_TRACK_UID, t.uid))
        tag_list += [_tag(name, value) for name, value in tags]
        tag_list += [_tag(*a.tag, "ATTACHMENT", TAG_ATTACHMENT_UID, a.uid) for a in attachments if a.tag]
        tags_el = master(TAGS, *tag_list, crc=True)
        sections = [(INFO, info), (TRACKS, tracks), (ATTACHMENTS, att), (TAGS, tags_el)]
        sections = [(eid, data) for eid, data in sections if data]
        seek_len = len(self._seek(CUES, 0))
        seek_head_len = len(master(SEEK_HEAD, b"\0" * (seek_len * (len(sections) + 1))))
        pos, seeks = seek_head_len, []
        for eid, data in sections:
            seeks.append(self._seek(eid, pos))
            pos += len(data)
        self._cues_void = void(seek_len)
        seek_head = master(SEEK_HEAD, *seeks, self._cues_void)
        assert len(seek_head) == seek_head_len
        segment_head = ebml_id(SEGMENT) + UNKNOWN_SIZE_8
        self._file.write(head + segment_head)
        self._segment_data = len(head) + len(segment_head)  # positions in the segment count from here
        self._cues_void_at = self._segment_data + len(seek_head) - len(self._cues_void)
        self._duration_void_at = self._segment_data + seek_head_len + len(info) - len(self._duration_void)
        self._file.write(seek_head + b"".join(data for _, data in sections))
        self._head_end = self._file.tell()

    @staticmethod
    def _seek(eid: int, position: int) -> bytes:
        return master(SEEK, element(SEEK_ID, ebml_id(eid)), uint_element(SEEK_POSITION, position, 8))

    # ------------------------------------------------------------------ blocks

    def write(self, track: str, file_t_us: int, data: bytes, duration_us: int | None = None) -> None:
        """One frame (a video track) or one block of IMU samples at ``file_t_us`` [us] from the file's start.

        IMU ``data``: 40-byte samples (``rgbde.recordings.mkv``'s layout); several are laced, one per frame, at most
        ``MAX_LACED_FRAMES``. ``duration_us``: the IMU block's BlockDuration (FFmpeg times the laced samples by it).
        """
        if track not in self._number:
            raise InputError(self.path, f"has no {track} track (tracks: {', '.join(self._number)})")
        t = int(file_t_us)
        if t < 0 or t < self._last_t[track]:
            raise InputError(self.path, f"{track} block at {t} us after one at {self._last_t[track]} us: block "
                                        "times must be non-negative and in order")
        flags_and_frames = self._imu_lacing(t, bytes(data)) if track == "IMU" else b"\x80" + bytes(data)  # a keyframe
        self._last_t[track] = t
        if self._cluster_t is None or not 0 <= t - self._cluster_t <= MAX_BLOCK_OFFSET_US:
            self._flush_cluster()
            self._cluster_t = t
            self._cluster = [uint_element(CLUSTER_TIMESTAMP, t)]
        number = self._number[track]
        block = ebml_size(number) + struct.pack(">h", t - self._cluster_t)
        if track == "IMU":  # libk4arecord puts IMU samples in a BlockGroup, with their duration
            group = [element(BLOCK, block + flags_and_frames)]
            if duration_us is not None:
                group.append(uint_element(BLOCK_DURATION, int(duration_us)))
            self._cluster.append(master(BLOCK_GROUP, *group))
        else:
            self._cluster.append(element(SIMPLE_BLOCK, block + flags_and_frames))
            if self._cluster_cue is None:
                self._cluster_cue = (t, number)
        self._max_t = t if self._max_t is None else max(self._max_t, t)
        self.num_blocks += 1

    def _imu_lacing(self, t: int, data: bytes) -> bytes:
        """The flags and frames of an IMU block: one sample (or bytes not made of samples) unlaced, several laced."""
        n = len(data) // IMU_SAMPLE_BYTES
        if n <= 1 or len(data) % IMU_SAMPLE_BYTES:
            return bytes([_NO_LACING]) + data
        if n > MAX_LACED_FRAMES:
            raise InputError(self.path, f"IMU block at {t} us holds {n} samples; one block laces at most "
                                        f"{MAX_LACED_FRAMES}")
        return bytes([_FIXED_LACING, n - 1]) + data

    def _flush_cluster(self) -> None:
        if len(self._cluster) <= 1:
            return
        position = self._file.tell() - self._segment_data
        self._file.write(master(CLUSTER, *self._cluster, crc=True))
        self._file.flush()  # a process killed later leaves this cluster whole
        if self._cluster_cue is not None:
            self._cues.append((*self._cluster_cue, position))
        self._cluster, self._cluster_t, self._cluster_cue = [], None, None

    # ------------------------------------------------------------------ the end

    def close(self) -> None:
        """Write the last cluster and the Cues, then the Segment size, the Cues' SeekHead entry and the Duration."""
        if self._file.closed:
            return
        try:
            self._flush_cluster()
            f = self._file
            if f.tell() == self._head_end:  # no block: one empty cluster, without which FFmpeg opens no file
                f.write(master(CLUSTER, uint_element(CLUSTER_TIMESTAMP, 0), crc=True))
            if self._cues:
                cues_position = f.tell() - self._segment_data
                f.write(master(CUES, *(master(CUE_POINT, uint_element(CUE_TIME, t),
                                              master(CUE_TRACK_POSITIONS, uint_element(CUE_TRACK, n),
                                                     uint_element(CUE_CLUSTER_POSITION, p)))
                                       for t, n, p in self._cues)))
                f.seek(self._cues_void_at)
                f.write(self._seek(CUES, cues_position))
            if self._max_t is not None:
                f.seek(self._duration_void_at)
                f.write(float_element(DURATION, float(self._max_t)))
            f.seek(0, os.SEEK_END)
            size = f.tell() - self._segment_data
            f.seek(self._segment_data - len(UNKNOWN_SIZE_8))
            f.write(ebml_size(size, 8))
        finally:
            self._file.close()

    def __enter__(self) -> K4aMkvWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# --------------------------------------------------------------------------- from a recording


#: The FOURCC of each track's data as rgbde's reader sees it (codec or pixel format of ``KinectTrack``).
_FOURCC = {"mjpeg": "MJPG", "gray16be": "b16g", "nv12": "NV12", "yuyv422": "YUY2", "bgra": "BGRA"}
#: Tags rgbde never copies: the ones FFmpeg's muxer added to files rgbde wrote before this writer.
_NOT_COPIED = {"DURATION", "ENCODER"}


def k4a_layout_of(rec, tracks: tuple[str, ...] = ("COLOR", "DEPTH", "IR", "IMU")):
    """The tracks, tags and calibration attachment of a ``KinectRecording``, as ``K4aMkvWriter`` takes them.

    Returns ``(tracks, tags, attachments)``; the UIDs are new. Tracks not in the recording are left out; a video
    track whose format the SDK does not play is an ``InputError`` naming the file.
    """
    fps = rec.fps
    period = FRAME_PERIOD_NS.get(round(fps)) if fps else None
    taken: set[int] = set()
    out = []
    for name in tracks:
        t = rec.tracks.get(name.lower())
        if t is None:
            continue
        uid = new_uid(taken)
        taken.add(uid)
        if name == "IMU":
            out.append(K4aTrack("IMU", uid, mode=t.mode))
            continue
        fourcc = _FOURCC.get(t.codec) or _FOURCC.get(t.pix_fmt or "")
        if fourcc is None or period is None:
            raise InputError(rec.path, f"its {name} track ({t.codec}, {t.pix_fmt}, {fps} fps) is not a Kinect format "
                                       "the SDK's playback reads (MJPG, BGRA, NV12, YUY2, b16g at 5/15/30 fps)")
        out.append(K4aTrack(name, uid, fourcc, t.width, t.height, period, t.mode))
    tags = [(k, v) for k, v in rec.tags.items() if k == k.upper() and k.upper() not in _NOT_COPIED]
    names = {t.name for t in out}
    depth = rec.tracks.get("depth")
    if "IR" in names and "DEPTH" not in names and "K4A_DEPTH_MODE" not in rec.tags and depth and depth.mode:
        tags.insert(0, ("K4A_DEPTH_MODE", depth.mode))  # the SDK needs the mode of an IR track (libk4arecord's
        # passive-IR files carry it so, without a DEPTH track)
    attachments = []
    if rec.calibration_json is not None:
        attachments.append(K4aAttachment("calibration.json", rec.calibration_json, new_uid(taken),
                                         tag=("K4A_CALIBRATION_FILE", "calibration.json")))
    return out, tags, attachments


def k4a_blocks(rec, tracks: tuple[str, ...] = ("COLOR", "DEPTH", "IR", "IMU")):
    """The blocks of ``tracks`` of a ``KinectRecording`` in file order, as ``K4aMkvWriter.write`` takes them:
    ``(track name, file_t_us, data, duration_us or None)``, read by rgbde's reader (no flush packets)."""
    from rgbde.recordings.mkv import _us

    names = tuple(n.lower() for n in tracks if n.lower() in rec.tracks)
    if not names:
        return
    for track, packet in rec._packets(names):
        duration_us = _us(packet.duration, track.time_base) if packet.duration else None
        yield track.name.upper(), _us(packet.pts, track.time_base), bytes(packet), duration_us


__all__ = ["FRAME_PERIOD_NS", "MAX_LACED_FRAMES", "K4aAttachment", "K4aMkvWriter", "K4aTrack", "bitmap_info_header",
           "k4a_blocks", "k4a_layout_of", "new_uid"]
