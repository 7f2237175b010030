"""What ``rgbde record`` writes: the Kinect MKV, the events as AEDAT 4, the clock mapping.

* ``remux_kinect(src, dst, last_file_t_us)``: the captures a file source
  delivered, and the IMU blocks up to the last of them, copied block for block
  (no re-encoding) into a new Matroska file laid out as libk4arecord lays out
  its recordings (``rgbde.recordings.mkv_write``: VFW tracks with the Kinect
  recorder's BITMAPINFOHEADER, one tag per Tag, the calibration attached), so
  the SDK's playback, FFmpeg and rgbde's reader all read it. Why rgbde writes
  the Matroska elements itself rather than through FFmpeg is in that module's
  docstring: FFmpeg's muxer cannot write the codec IDs and tags the SDK needs.
  A device source is written by libk4arecord itself (``rgbde.live.sources``).
* ``Aedat4Writer``: dv-processing's ``MonoCameraWriter`` (event-only), each
  packet's ``dv.EventStore`` written as it came.
"""

from __future__ import annotations

from pathlib import Path

#: The tracks ``remux_kinect`` copies by default: all four of a Kinect recording.
KINECT_TRACKS = ("COLOR", "DEPTH", "IR", "IMU")


def remux_kinect(src: str | Path, dst: str | Path, last_file_t_us: int | None,
                 tracks: tuple[str, ...] = KINECT_TRACKS) -> int:
    """Copy the blocks of ``tracks`` with Matroska time <= ``last_file_t_us`` [us] from ``src`` to ``dst``.

    ``dst`` is written atomically (a temporary sibling renamed at the end), with the tags and the
    ``calibration.json`` of ``src``. Returns the number of blocks written (frames and IMU blocks).
    ``last_file_t_us`` None copies nothing but the header.
    """
    from rgbde import __version__
    from rgbde.io.atomic import atomic_write_path
    from rgbde.recordings.mkv import KinectRecording
    from rgbde.recordings.mkv_write import K4aMkvWriter, k4a_blocks, k4a_layout_of

    rec = KinectRecording(src)
    k4a_tracks, tags, attachments = k4a_layout_of(rec, tracks)
    with atomic_write_path(dst) as tmp, K4aMkvWriter(tmp, k4a_tracks, tags=tags, attachments=attachments,
                                                     writing_app=f"rgbde-{__version__}") as out:
        if last_file_t_us is not None:
            for name, t_us, data, duration_us in k4a_blocks(rec, tuple(t.name for t in k4a_tracks)):
                if t_us <= last_file_t_us:
                    out.write(name, t_us, data, duration_us)
    return out.num_blocks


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


__all__ = ["KINECT_TRACKS", "Aedat4Writer", "remux_kinect"]
