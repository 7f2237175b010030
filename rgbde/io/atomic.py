"""Write files and folders so that nothing a user made is lost.

Everything rgbde writes goes first to a temporary sibling (same directory, so
the final ``os.replace`` is an atomic rename on one file system) and is moved
over the destination only once it is complete. An exception on the way removes
the temporary and leaves the destination as it was.

Example:
    >>> from pathlib import Path
    >>> with atomic_write_path("notes.txt") as tmp:      # an error inside leaves notes.txt alone
    ...     _ = Path(tmp).write_text("done")
    >>> Path("notes.txt").read_text()
    'done'
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import sys
from collections.abc import Iterator
from pathlib import Path

from rgbde.errors import InputError


def temp_sibling(path: str | os.PathLike, tag: str = "tmp") -> Path:
    """The temporary name ``.<name>.<tag>-<pid>`` next to ``path``."""
    path = Path(path)
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}")


def pid_is_running(pid: int) -> bool:
    """Whether a process ``pid`` exists on this host (one of another user's counts)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OverflowError:
        return False
    return True


def _temporary_re(names) -> re.Pattern:
    """``.<name>.tmp-<pid>...`` / ``.<name>.old-<pid>...`` (also a writer's temporary of such a temporary)."""
    alternatives = "|".join(re.escape(n) for n in names)
    return re.compile(rf"^\.+(?:{alternatives})\.(tmp|old)-(\d+)(?:\D.*)?$")


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove the temporaries that killed processes (dead pids) left beside ``path``; returns them.

    A kept-aside earlier version (``.old-``) is moved back when ``path`` itself is
    missing (a run killed in the middle of its commit), else removed.
    """
    path = Path(path)
    names = {path.name, path.stem} if path.stem else {path.name}
    return _sweep(path.parent, _temporary_re(sorted(names)), final=path)


def remove_stale_temporaries_in(folder: str | os.PathLike) -> list[Path]:
    """Remove every stale temporary (dead pid) directly inside ``folder`` (a resumable run's or dataset's)."""
    return _sweep(Path(folder), re.compile(r"^\.+.+?\.(tmp|old)-(\d+)(?:\D.*)?$"), final=None)


def _sweep(folder: Path, pattern: re.Pattern, final: Path | None) -> list[Path]:
    removed = []
    try:
        entries = list(folder.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = pattern.match(entry.name)
        if m is None:
            continue
        pid = int(m.group(2))
        if pid == os.getpid() or pid_is_running(pid):
            continue
        if m.group(1) == "old" and final is not None and not os.path.lexists(final):
            with contextlib.suppress(OSError):
                os.rename(entry, final)
                print(f"rgbde: restored {final} from {entry.name}, left by a killed run (pid {pid})", file=sys.stderr)
                continue
        remove_path(entry)
        removed.append(entry)
        print(f"rgbde: removed {entry}, a temporary left by a killed run (pid {pid})", file=sys.stderr)
    return removed


def remove_path(path: str | os.PathLike) -> None:
    """Delete a file or a folder tree if it exists; never raises for a missing path."""
    path = Path(path)
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        with contextlib.suppress(FileNotFoundError):
            path.unlink()


def fsync_tree(path: str | os.PathLike) -> None:
    """Flush a file, or every file under a folder, to disk before a rename.

    Without it a crash right after the rename could leave a complete-looking
    name over incomplete data on some file systems.
    """
    path = Path(path)
    files = [path] if path.is_file() else [p for p in path.rglob("*") if p.is_file()]
    for f in files:
        fd = os.open(f, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def commit_file(tmp: str | os.PathLike, path: str | os.PathLike) -> None:
    """Move a finished temporary file over ``path`` (atomic on one file system)."""
    tmp = Path(tmp)
    if not tmp.is_file():
        raise InputError(path, f"nothing was written (temporary file {tmp.name} is missing)")
    if Path(path).is_dir():
        raise InputError(path, "is a folder; expected a file path")
    fsync_tree(tmp)
    os.replace(tmp, path)


def make_parent_folders(path: str | os.PathLike) -> None:
    """Create ``path``'s missing parent folders; a parent that exists as a file is an ``InputError``."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError):
        blocker = next((p for p in path.parents if p.exists() and not p.is_dir()), path.parent)
        raise InputError(path, f"cannot make its folder: {blocker} exists and is not a folder") from None


def check_can_write_file(path: str | os.PathLike, *, overwrite: bool) -> Path:
    """Refuse to replace an existing file unless ``overwrite``; create missing parents."""
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder; expected a file path")
    if path.exists() and not overwrite:
        raise InputError(path, "already exists; pass --overwrite (overwrite=True from Python) to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


@contextlib.contextmanager
def atomic_write_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it over ``path`` on success.

    The temporary is ``.<name>.tmp-<pid>`` in the same directory. If the body
    raises, the temporary is removed and ``path`` (if it existed) is untouched.
    Missing parent folders are created.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(path, "is a folder; expected a file path")
    make_parent_folders(path)
    tmp = temp_sibling(path)
    remove_path(tmp)  # a leftover of an earlier crash of a process with our pid
    remove_stale_temporaries(path)
    try:
        yield tmp
        commit_file(tmp, path)
    except BaseException:
        remove_path(tmp)
        raise


def _is_nonempty_dir(path: Path) -> bool:
    return path.is_dir() and any(path.iterdir())


@contextlib.contextmanager
def atomic_dir(path: str | os.PathLike, *, overwrite: bool = False) -> Iterator[Path]:
    """Yield a temporary folder next to ``path``; rename it to ``path`` on success.

    An existing non-empty folder is refused (``InputError``) unless
    ``overwrite=True``; then it is replaced only after the new folder is
    complete: old -> ``.<name>.old-<pid>``, new -> ``path``, old deleted. If the
    body raises, the temporary folder is removed and ``path`` is untouched.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise InputError(path, "exists and is not a folder")
    if _is_nonempty_dir(path) and not overwrite:
        raise InputError(path, "folder exists and is not empty; pass --overwrite (overwrite=True from Python) to replace it")
    make_parent_folders(path)
    tmp = temp_sibling(path)
    remove_path(tmp)
    remove_stale_temporaries(path)
    tmp.mkdir()
    try:
        yield tmp
        fsync_tree(tmp)
        _swap_in_dir(tmp, path)
    except BaseException:
        remove_path(tmp)
        raise


def _swap_in_dir(tmp: Path, path: Path) -> None:
    """Rename ``tmp`` to ``path``, moving an existing ``path`` aside first."""
    if not path.exists():
        os.rename(tmp, path)
        return
    old = temp_sibling(path, "old")
    remove_path(old)
    os.rename(path, old)
    try:
        os.rename(tmp, path)
    except BaseException:
        os.rename(old, path)  # put the user's folder back
        raise
    remove_path(old)
