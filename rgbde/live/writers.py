"""What ``rgbde record`` writes: the Kinect MKV, the events as AEDAT 4, the clock mapping.

* ``remux_kinect(src, dst, last_file_t_us)``: the captures a file source
  delivered, copied packet for packet (no re-encoding) into a new Matroska file
  with the recording's tags and ``calibration.json``, so rgbde's reader and
  the SDK read it like a k4arecorder file. FFmpeg writes raw 16-bit depth/IR
  only as "VFW" tracks with an uncompressed header; the header is then given
  the Kinect recorder's FOURCC ``b16g`` (big-endian 16-bit grey) and a
  positive height, byte for byte what k4arecorder writes. The IMU track is not
  copied (FFmpeg cannot mux its codec).
* ``Aedat4Writer``: dv-processing's ``MonoCameraWriter`` (event-only), each
  packet's ``dv.EventStore`` written as it came.
"""

from __future__ import annotations

import struct
from fractions import Fraction
from pathlib import Path

from rgbde.errors import InputError

#: A BITMAPINFOHEADER as FFmpeg's Matroska muxer writes it for a raw 16-bit track: CodecPrivate (0x63A2),
#: size 40, biSize 40.
_VFW_HEADER = b"\x63\xa2\xa8\x28\x00\x00\x00"
_BIH = struct.Struct("<IiiHH4sIiiII")


def _fix_vfw_headers(path: Path, names: list[str]) -> int:
    """Give the raw 16-bit tracks of ``path`` the FOURCC ``b16g`` (in place); returns how many were fixed."""
    with open(path, "r+b") as f:
        head = f.read(1 << 16)
        fixed, i = 0, 0
        while True:
            i = head.find(_VFW_HEADER, i)
            if i < 0:
                break
            at = i + 3
            fields = list(_BIH.unpack_from(head, at))
            if fields[4] == 16 and fields[5] == b"\0\0\0\0":
                fields[2] = abs(fields[2])
                fields[5] = b"b16g"
                f.seek(at)
                f.write(_BIH.pack(*fields))
                fixed += 1
            i += 1
    if fixed != len(names):
        raise InputError(path, f"expected {len(names)} raw 16-bit tracks ({', '.join(names)}) to mark, found {fixed}")
    return fixed


_TIMESTAMP_SCALE_ID = b"\x2a\xd7\xb1"


def _set_microsecond_timestamps(path: Path) -> None:
    """Set the Matroska TimestampScale of ``path`` from 1 ms (FFmpeg's, fixed) to 1 us, in place.

    The packets were muxed with their microsecond times as milliseconds, so
    every time in the file (blocks, clusters, cues, duration) becomes exact;
    k4arecorder's files use 1 us too.
    """
    with open(path, "r+b") as f:
        head = f.read(1 << 16)
        i = head.find(_TIMESTAMP_SCALE_ID)
        if i < 0 or not head[i + 3] & 0x80:
            raise InputError(path, "has no TimestampScale element where FFmpeg writes it")
        n = head[i + 3] & 0x7F
        value = int.from_bytes(head[i + 4:i + 4 + n], "big")
        if value != 1_000_000:
            raise InputError(path, f"TimestampScale is {value} ns, expected FFmpeg's 1000000")
        f.seek(i + 4)
        f.write((1000).to_bytes(n, "big"))


def remux_kinect(src: str | Path, dst: str | Path, last_file_t_us: int | None,
                 tracks: tuple[str, ...] = ("COLOR", "DEPTH", "IR")) -> int:
    """Copy the packets of ``tracks`` with Matroska time <= ``last_file_t_us`` [us] from ``src`` to ``dst``.

    Returns the number of packets written. ``last_file_t_us`` None copies nothing but the header.
    """
    import av

    src, dst = Path(src), Path(dst)
    inp = av.open(str(src))
    try:
        out = av.open(str(dst), "w", format="matroska", options={"allow_raw_vfw": "1"})
        try:
            for k, v in inp.metadata.items():
                if k.upper() != "ENCODER":
                    out.metadata[k] = v
            streams, raw16 = {}, []
            for s in inp.streams:
                title = str(s.metadata.get("title", "")).upper()
                if s.type == "video" and title in tracks:
                    o = out.add_stream_from_template(s)
                    for k, v in s.metadata.items():
                        o.metadata[k] = v
                    o.codec_context.codec_tag = s.codec_context.codec_tag
                    streams[s.index] = o
                    if s.codec_context.name == "rawvideo":
                        raw16.append(title)
                elif s.type == "attachment":
                    out.add_attachment(s.name, s.mimetype, bytes(s.data))
            n = 0
            if last_file_t_us is not None:
                for p in inp.demux([inp.streams[i] for i in streams]):
                    if p.size == 0 or p.pts is None:
                        continue
                    if float(p.pts * p.time_base) * 1e6 > last_file_t_us + 0.5:
                        continue
                    t_us = round(Fraction(int(p.pts)) * Fraction(p.time_base) * 1_000_000)
                    q = av.Packet(bytes(p))
                    # microseconds handed to the muxer as its milliseconds; the scale is fixed below
                    q.pts, q.dts, q.time_base = t_us, t_us, Fraction(1, 1000)
                    q.is_keyframe = True
                    q.stream = streams[p.stream.index]
                    out.mux(q)
                    n += 1
        finally:
            out.close()
    finally:
        inp.close()
    _set_microsecond_timestamps(dst)
    if raw16:
        _fix_vfw_headers(dst, raw16)
    return n


class Aedat4Writer:
    """Events to an AEDAT 4 file through dv-processing, packet by packet; ``close`` finishes the file."""

    def __init__(self, path: str | Path, sensor_size: tuple[int, int], camera_name: str = "rgbde"):
        import dv_processing as dv

        self.path = Path(path)
        config = dv.io.MonoCameraWriter.EventOnlyConfig(camera_name or "rgbde", tuple(int(v) for v in sensor_size))
        self._writer = dv.io.MonoCameraWriter(str(self.path), config)
        self.num_events = 0

    def write(self, packet) -> None:
        from rgbde.live.sources import dv_store

        store = packet.store if packet.store is not None else dv_store(packet.events)
        self._writer.writeEvents(store)
        self.num_events += len(packet.events)

    def close(self) -> None:
        if self._writer is not None:
            self._writer = None  # the destructor writes the file's index and closes it


__all__ = ["Aedat4Writer", "remux_kinect"]
