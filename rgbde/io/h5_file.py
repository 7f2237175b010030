"""HDF5 files at rgbde's boundary: the millisecond index, damage-checked reading, atomic writing.

Shared by rgbde's sequence layout (``rgbde.io.h5_layout``) and the DSEC-style
event files (``rgbde.recordings.dsec_h5``):

- ``ms_to_idx_entries`` / ``first_index_at``: DSEC's ``ms_to_idx`` table
  (``ms_to_idx[m]``: the index of the first event with ``t >= t_offset_us + 1000 m``);
- ``open_h5``, ``reading_h5``, ``check_self_contained``, ``read_int``, ``read_text``,
  ``check_dataset``: a damaged, foreign or not self-contained file is an
  ``InputError`` naming it;
- ``AtomicH5Writer``: a file built in a temporary sibling and renamed into place
  by ``close()``, discarded on any failure.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import h5py
import numpy as np

from rgbde.errors import InputError
from rgbde.geometry.conventions import US_PER_MS
from rgbde.io.atomic import check_can_write_file, commit_file, remove_path, temp_sibling


# --------------------------------------------------------------------------- the index


def ms_to_idx_entries(t: np.ndarray, base: int, t_offset_us: int, first_ms: int) -> np.ndarray:
    """Index entries for milliseconds ``first_ms ..`` whose boundary lies in this packet.

    ``t`` (n,) int64 are the packet's sorted timestamps, whose first event has
    global index ``base``; all earlier events are ``<= t[0]``. Entry ``m`` is the
    global index of the first event with ``t >= t_offset_us + 1000 m``, given for
    every boundary ``<= t[-1]`` (later ones belong to later packets).
    """
    last_ms = (int(t[-1]) - t_offset_us) // US_PER_MS
    if last_ms < first_ms:
        return np.zeros(0, dtype=np.int64)
    bounds = t_offset_us + US_PER_MS * np.arange(first_ms, last_ms + 1, dtype=np.int64)
    return base + np.searchsorted(t, bounds, side="left").astype(np.int64)


def first_index_at(t_us: int, ms_to_idx: np.ndarray, t_offset_us: int, read_t) -> int:
    """Index of the first event with ``t >= t_us``, reading at most one millisecond.

    ``read_t(i0, i1)`` returns timestamps ``i0 .. i1 - 1``.
    """
    last = ms_to_idx.shape[0] - 1
    m = (int(t_us) - t_offset_us) // US_PER_MS
    lo = int(ms_to_idx[min(max(m, 0), last)])
    hi = int(ms_to_idx[min(max(m + 1, 0), last)])
    if lo == hi:
        return lo
    return lo + int(np.searchsorted(read_t(lo, hi), t_us, side="left"))


# --------------------------------------------------------------------------- opening

#: What h5py raises for damaged object headers, links and chunks (SystemError: h5py's lock
#: wrapper around an error raised inside HDF5's callbacks, e.g. a link name that is not UTF-8).
H5_READ_ERRORS = (KeyError, OSError, RuntimeError, SystemError)


@contextlib.contextmanager
def reading_h5(where: str | os.PathLike):
    """Turn h5py's errors for a damaged file into an ``InputError`` naming ``where``."""
    try:
        yield
    except H5_READ_ERRORS as exc:
        raise InputError(where, f"is damaged: HDF5 could not read it ({exc})") from None



def open_h5(path: str | os.PathLike) -> h5py.File:
    """Open an HDF5 file read-only, refusing one that would read other files.

    Every reader of HDF5 input goes through here. HDF5 lets an object pull its
    bytes from elsewhere: external links (to an object of another file),
    external raw storage (a dataset whose bytes are any local file) and virtual
    datasets (mapped from other files). rgbde's own files and DSEC's use none,
    and a crafted file could use them to read any file of the user into an
    output, so ``check_self_contained`` refuses them, and soft links too (they
    may point anywhere in the link graph and none of our layouts has one).

    Raises:
        InputError: naming ``path``, when it is not HDF5 or not self-contained.
    """
    path = Path(path)
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise InputError(path, f"cannot be opened as HDF5: {exc}") from None
    try:
        check_self_contained(f, path)
    except BaseException:
        f.close()
        raise
    return f


def check_self_contained(f: h5py.File, where: str | os.PathLike) -> None:
    """``InputError(where, ...)`` for the first link or dataset of ``f`` that reads outside the file.

    Walks every link once (hard links are followed, each group visited once):
    external and soft links, datasets with external raw storage, virtual datasets.
    """
    problems: list[str] = []

    def visit(name: str) -> bool | None:
        link = f.get(name, getlink=True)
        if isinstance(link, h5py.ExternalLink):
            problems.append(f"/{name} is an external link to {link.path!r} in file {link.filename!r}")
        elif isinstance(link, h5py.SoftLink):
            problems.append(f"/{name} is a soft link to {link.path!r}")
        elif not isinstance(link, h5py.HardLink):
            problems.append(f"/{name} is a link of an unknown kind ({type(link).__name__})")
        else:
            obj = f.get(name)
            if isinstance(obj, h5py.Dataset):
                if obj.is_virtual:
                    sources = sorted({src.file_name for src in obj.virtual_sources()})
                    problems.append(f"/{name} is a virtual dataset mapped from {sources}")
                elif obj.external:
                    files = sorted({os.fsdecode(e[0]) for e in obj.external})
                    problems.append(f"/{name} stores its bytes in external file(s) {files}")
        return True if problems else None  # a true value stops the walk

    try:
        f.visit_links(visit)
    except (*H5_READ_ERRORS, ValueError) as exc:  # ValueError: a name that is not UTF-8, among others
        raise InputError(where, f"is damaged: HDF5 could not list its objects ({exc})") from None
    if problems:
        raise InputError(where, f"{problems[0]}; rgbde reads only self-contained HDF5 files "
                                "(no external or soft links, external storage or virtual datasets)")


def read_int(value, where: str | os.PathLike, name: str) -> int:
    """One integer from an HDF5 attribute or scalar dataset value (as read); ``InputError`` otherwise.

    Integers must fit int64 (they are times and counts); a float is refused, as
    is text or an array of more than one value.
    """
    a = np.asarray(value)
    if a.size != 1 or a.dtype.kind not in "iu" or a.ndim > 1:
        raise InputError(where, f"{name} must be one integer, got {short_text(value)}")
    v = int(a.reshape(()))
    if not -(2**63) <= v < 2**63:
        raise InputError(where, f"{name} = {v} does not fit int64")
    return v


def read_text(value) -> str | None:
    """An HDF5 string attribute as ``str`` (h5py gives ``str`` or ``bytes``); None for anything else."""
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    return value if isinstance(value, str) else None


def short_text(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_dataset(ds, where: str | os.PathLike, *, kinds: str, ndim: int) -> h5py.Dataset:
    """``ds`` must be a dataset of ``ndim`` dimensions whose dtype kind is one of ``kinds`` (numpy's codes)."""
    if ds.dtype.kind not in kinds or ds.ndim != ndim:
        raise InputError(where, f"{ds.name} must be {ndim}-D of kind {kinds!r} (numpy dtype kinds), got shape "
                                f"{ds.shape} dtype {ds.dtype}")
    return ds


# --------------------------------------------------------------------------- atomic writing


class AtomicH5Writer:
    """Lifecycle shared by writers that build an HDF5 file in a temporary sibling.

    A subclass calls ``_start(path, overwrite=...)`` (``path`` checked as an
    output, ``self._file`` opened on a fresh temporary sibling) and implements
    ``_finish()`` (its last datasets and attributes); ``close()`` runs it,
    closes the file and renames it into place. Leaving a ``with`` block by an
    exception, an error inside ``close()``, or dropping the writer without
    ``close()``, discards the temporary: ``path`` is left as it was.
    """

    def _start(self, path: str | os.PathLike, *, overwrite: bool) -> None:
        self.path = Path(path)
        check_can_write_file(self.path, overwrite=overwrite)
        self._tmp = temp_sibling(self.path)
        remove_path(self._tmp)
        self._file = h5py.File(self._tmp, "w")
        self._done = False

    def _check_open(self) -> None:
        if self._done:
            raise InputError(self.path, "writer is already closed")

    def _finish(self) -> None:
        """Write what the file needs at the end (index, attributes); the file is still open."""
        raise NotImplementedError

    def close(self) -> Path:
        """Finish the file and rename it into place; returns ``path``."""
        self._check_open()
        try:
            self._finish()
            self._file.close()
            commit_file(self._tmp, self.path)
        except BaseException:
            self.abort()
            raise
        self._done = True
        return self.path

    def abort(self) -> None:
        """Discard everything written; ``path`` is left as it was."""
        if self._done:
            return
        self._done = True
        if self._file.id.valid:
            self._file.close()
        remove_path(self._tmp)

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self.abort()
        elif not self._done:
            self.close()

    def __del__(self):
        # A writer dropped without close() must not leave its temporary behind.
        if getattr(self, "_done", True) is False:
            self.abort()
