"""Real recordings into rgbde: Azure Kinect MKV, event files, registration, conversion.

* ``KinectRecording`` (``mkv``): an Azure Kinect ``.mkv`` read frame by frame
  through PyAV, no Kinect SDK: colour -> RGB uint8, depth -> float32 metres,
  IR, IMU, device timestamps, and the attached factory calibration as camera
  models (``rgbde.calib.kinect_factory``).
* ``DepthRegistration`` / ``register_depth`` (``registration``): depth warped
  into the colour camera with a z-buffer, holes 0.
* Event files (``event_files``): AEDAT 4 (``aedat4``, through the ``aedat``
  package), DSEC-style HDF5 (``dsec_h5``), RPG text (``rpg_text``) and the
  paper's ``fevents.npz``; ``open_events`` gives an ``EventSource`` read by time
  window in bounded memory; writers for HDF5, text and npz.
* ``load_rig_file`` (``rig_file``): the rig JSON of ``rgbde convert``.
* ``convert_recording`` (``convert``): MKV + events + rig -> a sequence in the
  rgbde HDF5 or the paper layout, paired in time.
* ``inspect_recording`` (``summary``): a JSON-able summary for ``rgbde inspect``.

Usage and formats: ``docs/recordings.md``. Data flows one way: this package
reads files into rgbde's containers (``rgbde.events``, ``rgbde.io``) with
rgbde's units (``docs/conventions.md``) and nothing in the core imports it.
"""

from rgbde.recordings.aedat4 import (
    Aedat4Events,
    aedat4_streams,
    iter_aedat4_frames,
    read_aedat4_events,
    read_aedat4_triggers,
)
from rgbde.recordings.convert import convert_events, convert_recording, load_poses, pair_clocks
from rgbde.recordings.dsec_h5 import H5EventWriter, H5Events, write_events_h5
from rgbde.recordings.event_files import open_events, read_events, read_events_npz, write_events, write_events_npz
from rgbde.recordings.summary import inspect_recording
from rgbde.recordings.mkv import IMU_DTYPE, KinectCapture, KinectFrame, KinectRecording, KinectTrack
from rgbde.recordings.registration import DepthRegistration, register_depth, registration_for
from rgbde.recordings.rig_file import RigFile, SyncSpec, load_rig_file, rig_dict, save_rig_file
from rgbde.recordings.rpg_text import TextEvents, read_text_events, write_text_events

__all__ = [
    "IMU_DTYPE",
    "Aedat4Events",
    "DepthRegistration",
    "H5EventWriter",
    "H5Events",
    "KinectCapture",
    "KinectFrame",
    "KinectRecording",
    "KinectTrack",
    "RigFile",
    "SyncSpec",
    "TextEvents",
    "aedat4_streams",
    "convert_events",
    "convert_recording",
    "inspect_recording",
    "iter_aedat4_frames",
    "load_poses",
    "load_rig_file",
    "open_events",
    "pair_clocks",
    "read_aedat4_events",
    "read_aedat4_triggers",
    "read_events",
    "read_events_npz",
    "read_text_events",
    "register_depth",
    "registration_for",
    "rig_dict",
    "save_rig_file",
    "write_events",
    "write_events_h5",
    "write_events_npz",
    "write_text_events",
]
