"""I/O: files become typed containers (``Sequence``) at this boundary, and back.

Two on-disk layouts (``docs/dataset_layouts.md``): the paper's per-sequence
folder (``rgbde.io.paper_layout``) and rgbde's HDF5 file for long sequences,
read lazily (``rgbde.io.h5_layout``). ``load_sequence`` / ``save_sequence``
pick the layout from the path. Every write is atomic (``rgbde.io.atomic``).
"""

from rgbde.io.atomic import atomic_dir, atomic_write_path
from rgbde.io.h5_layout import H5EventSource, H5Frames, H5SequenceWriter, load_h5_sequence, save_h5_sequence
from rgbde.io.paper_layout import load_paper_sequence, save_paper_sequence
from rgbde.io.sequence import (
    EventSource,
    FrameSource,
    InMemoryEvents,
    Sequence,
    as_event_source,
    detect_layout,
    load_sequence,
    read_all_events,
    save_sequence,
)
from rgbde.io.stats import pose_speeds, sequence_stats

__all__ = [
    "EventSource",
    "FrameSource",
    "H5EventSource",
    "H5Frames",
    "H5SequenceWriter",
    "InMemoryEvents",
    "Sequence",
    "as_event_source",
    "atomic_dir",
    "atomic_write_path",
    "detect_layout",
    "load_h5_sequence",
    "load_paper_sequence",
    "load_sequence",
    "pose_speeds",
    "read_all_events",
    "save_h5_sequence",
    "save_paper_sequence",
    "save_sequence",
    "sequence_stats",
]
