"""One recorded (or simulated) RGB-D-E sequence as a typed container: ``load_sequence`` / ``save_sequence``.

The container and its checks live in ``rgbde.io.sequence_container`` (re-exported here);
this module only picks the layout, so the layouts never import it back.

``Sequence``'s conventions and its lazily backed data are described in
``rgbde.io.sequence_container``.
"""

from __future__ import annotations

import os
from pathlib import Path

from rgbde.errors import InputError
from rgbde.io.sequence_container import (  # noqa: F401  (the container's home; re-exported)
    as_event_source,
    check_camera,
    check_depth_values,
    check_event_array,
    check_event_source,
    check_frame_times,
    check_frames,
    check_poses,
    EVENT_CHUNK,
    EventSource,
    FrameSource,
    InMemoryEvents,
    pose_from_json,
    read_all_events,
    Sequence,
)


# --------------------------------------------------------------------------- load / save

LAYOUTS = ("h5", "paper")
H5_SUFFIXES = (".h5", ".hdf5")


def detect_layout(path: str | os.PathLike) -> str:
    """``"paper"`` for a folder holding ``frames.npz``, ``"h5"`` for an HDF5 file."""
    path = Path(path)
    if path.is_dir():
        if not (path / "frames.npz").is_file():
            raise InputError(path / "frames.npz", "missing: a paper-layout sequence folder must hold frames.npz")
        return "paper"
    if not path.exists():
        raise InputError(path, "does not exist")
    import h5py

    if path.suffix.lower() in H5_SUFFIXES or h5py.is_hdf5(path):
        return "h5"
    raise InputError(path, "is neither a paper-layout folder nor an HDF5 (.h5) file")


def load_sequence(path: str | os.PathLike, *, lazy: bool = True, check_events: bool = True) -> Sequence:
    """Read a sequence from a paper-layout folder or an rgbde ``.h5`` file.

    ``lazy`` (HDF5 only) keeps frames and events on disk and reads them on
    demand; the paper layout is always read into memory. ``check_events=False``
    skips the scan of all events (sortedness, sensor bounds).
    """
    layout = detect_layout(path)
    if layout == "paper":
        from rgbde.io.paper_layout import load_paper_sequence

        return load_paper_sequence(path)
    from rgbde.io.h5_layout import load_h5_sequence

    return load_h5_sequence(path, lazy=lazy, check_events=check_events)


def save_sequence(
    seq: Sequence, path: str | os.PathLike, *, layout: str | None = None, overwrite: bool = False
) -> Path:
    """Write ``seq`` atomically; returns the path written.

    ``layout``: ``"h5"`` (one HDF5 file) or ``"paper"`` (the paper's folder);
    ``None`` picks ``"h5"`` for a ``.h5``/``.hdf5`` path, else ``"paper"``. An
    existing file or non-empty folder is refused unless ``overwrite=True``; a
    failed write leaves no partial output and the old one intact.
    """
    path = Path(path)
    if layout is None:
        layout = "h5" if path.suffix.lower() in H5_SUFFIXES else "paper"
    if layout not in LAYOUTS:
        raise InputError("layout", f"unknown layout {layout!r}; expected one of {LAYOUTS}")
    if layout == "paper":
        from rgbde.io.paper_layout import save_paper_sequence

        return save_paper_sequence(seq, path, overwrite=overwrite)
    from rgbde.io.h5_layout import save_h5_sequence

    return save_h5_sequence(seq, path, overwrite=overwrite)
