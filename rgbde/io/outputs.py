"""One output policy for every command: no output destroys an input, nothing is half-written, one writer at a time.

A command declares its inputs, then each output; an ``OutputPlan`` checks and
locks every output before the work starts and commits them together at the end:

- an output that is an input, or lies inside an input folder (``os.path.samefile``
  and resolved paths, so symlinks and hard links count), is refused; so are two
  outputs naming one file, and an input inside an output folder that is replaced;
- an existing output is replaced only with ``overwrite`` (``--overwrite``);
- each output is locked: ``.<name>.lock`` beside it, created with ``O_EXCL`` and
  holding ``pid host``; a second writer stops at once (``OutputBusy``, exit 2); a
  lock left by a dead process on this host is taken over with a message;
- temporaries that killed runs left beside the output (``.<name>.tmp-<pid>...``
  of a dead pid) are removed;
- the work writes to temporary siblings (``plan.file``/``plan.folder`` return
  them, keeping the suffix that picks the format); on success every temporary is
  moved into place, the earlier files kept aside until all have moved (so a
  failure puts them all back); on an exception (or SIGTERM) the temporaries go and
  the earlier outputs stay as they were.

OS errors on the way (permission, no space, a file where a folder must be) are
``InputError`` naming the path. Example::

    with OutputPlan(inputs={"--data": args.data}, overwrite=args.overwrite) as plan:
        tmp = plan.file(args.out, "--out")
        np.save(tmp, poses)
    # args.out now holds the poses; an error above left it as it was
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import shutil
import socket
import sys
import time
from collections.abc import Mapping
from pathlib import Path

from rgbde.errors import InputError
from rgbde.io.atomic import (fsync_tree, make_parent_folders, pid_is_running, remove_path, remove_stale_temporaries,
                             remove_stale_temporaries_in)

#: Locks this process holds (a lock file naming our own pid but not in here is a stale one of an earlier process).
_HELD: set[Path] = set()
#: A lock file that is still empty after this long was left by a process killed while creating it.
EMPTY_LOCK_GRACE_S = 10.0


class OutputBusy(InputError):
    """Another process is writing the same output (its lock file exists)."""


def os_error(path, exc: OSError, doing: str = "cannot write") -> InputError:
    """An ``OSError`` as a one-line ``InputError`` naming the path (the error's own file if it has one)."""
    where = exc.filename if exc.filename is not None else path
    if where is None:
        where = exc.__class__.__name__
    reason = exc.strerror or exc.__class__.__name__
    if exc.errno == errno.ENOSPC:
        reason = "no space left on the device"
    return InputError(where, f"{doing}: {reason}")


def lock_path(path: str | os.PathLike) -> Path:
    """The lock file ``.<name>.lock`` beside ``path``."""
    path = Path(path)
    return path.with_name(f".{path.name}.lock")


def temporary_path(path: str | os.PathLike, tag: str = "tmp") -> Path:
    """``.<name>.<tag>-<pid><suffix>`` beside ``path``: hidden, ours, and with the suffix writers choose a format by."""
    path = Path(path)
    return path.with_name(f".{path.name}.{tag}-{os.getpid()}{path.suffix}")


def _host() -> str:
    return socket.gethostname()


def acquire_lock(path: str | os.PathLike, *, flag: str | None = None) -> Path:
    """Create ``path``'s lock file (``O_EXCL``); ``OutputBusy`` if a live process holds it. Returns the lock."""
    lock = lock_path(path)
    for _ in range(3):
        try:
            fd = os.open(lock, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        except FileExistsError:
            _take_over_if_stale(path, lock, flag)
            continue
        except OSError as exc:  # the folder is not writable: name the output, not its lock
            exc.filename = None
            raise os_error(path, exc, f"cannot write in {lock.parent}") from None
        try:
            os.write(fd, f"{os.getpid()} {_host()}\n".encode())
        finally:
            os.close(fd)
        _HELD.add(lock)
        return lock
    raise OutputBusy(path, f"its lock file {lock.name} keeps reappearing; another rgbde run is writing it")


def release_lock(lock: Path) -> None:
    _HELD.discard(lock)
    with contextlib.suppress(FileNotFoundError):
        lock.unlink()


def _read_lock(lock: Path) -> tuple[int | None, str | None, str]:
    try:
        text = lock.read_text(errors="replace")
    except FileNotFoundError:
        return None, None, ""
    parts = text.split()
    pid = int(parts[0]) if parts and parts[0].isdigit() else None
    return pid, (parts[1] if len(parts) > 1 else None), text


def _take_over_if_stale(path: Path, lock: Path, flag: str | None) -> None:
    """Remove ``lock`` if the process that made it is gone; otherwise ``OutputBusy``."""
    pid, host, text = _read_lock(lock)
    if not text:  # gone meanwhile (retry), or being written this instant (wait a little)
        if not lock.exists():
            return
        with contextlib.suppress(FileNotFoundError):
            if time.time() - lock.stat().st_mtime > EMPTY_LOCK_GRACE_S:
                _remove_stale_lock(lock, text, f"an empty lock file {lock}")
                return
        raise OutputBusy(path, f"another rgbde run is starting to write it (lock file {lock.name})")
    ours = host == _host()
    alive = pid is not None and (pid_is_running(pid) and not (pid == os.getpid() and lock not in _HELD))
    if pid is None or (ours and not alive):
        _remove_stale_lock(lock, text, f"the lock {lock} of process {pid}, which is no longer running")
        return
    who = f"process {pid}" + ("" if ours else f" on {host}")
    raise OutputBusy(path, f"{who} is writing it{f' ({flag})' if flag else ''}; wait for it to finish "
                           f"(or, if it is gone, delete {lock})")


def _remove_stale_lock(lock: Path, text: str, what: str) -> None:
    pid, _, now = _read_lock(lock)
    if now != text:  # another process took it over and holds it now
        return
    print(f"rgbde: taking over {what}", file=sys.stderr)
    with contextlib.suppress(FileNotFoundError):
        lock.unlink()


def _resolved(path: Path) -> Path:
    return Path(os.path.realpath(path))


def _same(a: Path, b: Path) -> bool:
    if _resolved(a) == _resolved(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _inside(inner: Path, outer: Path) -> bool:
    """``inner`` lies inside the folder ``outer`` (after resolving links)."""
    r_in, r_out = _resolved(inner), _resolved(outer)
    return r_out in r_in.parents


def _expand(value) -> list[Path]:
    """An input argument -> existing paths: a path, a glob pattern, or a list of either; names that are no paths drop."""
    if value is None:
        return []
    if isinstance(value, (list, tuple, set)):
        return [p for v in value for p in _expand(v)]
    text = os.fspath(value)
    if glob.has_magic(text):
        return [Path(p) for p in sorted(glob.glob(text))]
    path = Path(text)
    return [path] if os.path.lexists(path) else []


class OutputPlan:
    """The outputs of one command: checked, locked and given temporaries up front, committed together on success.

    Args:
        inputs: ``{flag: path | glob | [paths]}``; paths that do not exist (object names) are ignored.
        overwrite: replace existing outputs (``--overwrite``).
    """

    def __init__(self, *, inputs: Mapping[str, object] | None = None, overwrite: bool = False):
        self.overwrite = overwrite
        self.inputs = [(flag, p) for flag, value in (inputs or {}).items() for p in _expand(value)]
        self._outputs: list[tuple[str, Path, Path | None, str]] = []  # (flag, final, temporary or None, kind)
        self._locks: list[Path] = []
        self._names: dict[str, str] = {}  # temporary -> output, for messages

    # ---------------------------------------------------------------- declaring

    def file(self, path, flag: str = "--out", *, temporary: str | os.PathLike | None = None,
             allow_input: bool = False) -> Path:
        """Check and lock the output file ``path``; returns the temporary to write it to.

        ``temporary`` names the temporary when a writer derives it from another
        one's name; ``allow_input``: ``path`` may be an input the command reads
        completely before writing (an in-place edit, still only with overwrite).
        """
        path = Path(path)
        if path.is_dir():
            raise InputError(flag, f"{path} is a folder; expected a file path")
        self._check(path, flag, folder=False, allow_input=allow_input)
        self._claim(path, flag)  # first: a run writing it now is named as such
        if path.exists() and not self.overwrite:
            raise InputError(path, "already exists; pass --overwrite to replace it")
        tmp = Path(temporary) if temporary is not None else temporary_path(path)
        remove_path(tmp)
        self._outputs.append((flag, path, tmp, "file"))
        self._remember(tmp, path)
        return tmp

    def folder(self, path, flag: str = "--out") -> Path:
        """Check and lock an output folder that is written whole; returns the temporary folder path (not made)."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise InputError(flag, f"{path} exists and is not a folder")
        self._check(path, flag, folder=True)
        for f, p in self.inputs:
            if _inside(p, path) or (path.exists() and _same(p, path)):
                raise InputError(flag, f"{path} would replace the folder holding the input {p} ({f})")
        self._claim(path, flag)
        if path.is_dir() and any(path.iterdir()) and not self.overwrite:
            raise InputError(path, "folder exists and is not empty; pass --overwrite to replace it")
        tmp = temporary_path(path)
        remove_path(tmp)
        self._outputs.append((flag, path, tmp, "folder"))
        self._remember(tmp, path)
        return tmp

    def direct(self, path, flag: str = "--out") -> Path:
        """Check and lock an output file that its writer writes itself, atomically (a shard, ``object.json``);
        returns ``path``. Whether an existing one may be replaced is the writer's decision."""
        path = Path(path)
        if path.is_dir():
            raise InputError(flag, f"{path} is a folder; expected a file path")
        self._check(path, flag, folder=False)
        self._claim(path, flag)
        self._outputs.append((flag, path, None, "direct"))
        return path

    def in_place(self, path, flag: str = "--out") -> Path:
        """Check and lock a folder that is written in place (a resumable run or dataset); returns ``path``.

        Stale temporaries of killed runs inside it are removed; nothing is committed.
        """
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise InputError(flag, f"{path} exists and is not a folder")
        self._check(path, flag, folder=True)
        self._claim(path, flag)
        if path.is_dir():
            remove_stale_temporaries_in(path)
        self._outputs.append((flag, path, None, "in_place"))
        return path

    def _check(self, path: Path, flag: str, *, folder: bool, allow_input: bool = False) -> None:
        for f, p in self.inputs:
            if _same(path, p) and not allow_input:
                raise InputError(flag, f"{path} is also an input ({f}); write to another path")
            if _same(path, p) and not self.overwrite:
                raise InputError(path, "already exists; pass --overwrite to replace it")
            if _inside(path, p):
                raise InputError(flag, f"{path} lies inside the input {p} ({f}); write outside it")
        for f, p, _, kind in self._outputs:
            if _same(path, p):
                raise InputError(flag, f"{path} is also the output of {f}; give them different paths")
            if kind != "in_place" and (_inside(path, p) or _inside(p, path)):
                raise InputError(flag, f"{path} and the output of {f} ({p}) lie inside one another")

    def _claim(self, path: Path, flag: str) -> None:
        make_parent_folders(path)
        self._locks.append(acquire_lock(path, flag=flag))
        remove_stale_temporaries(path)

    # ---------------------------------------------------------------- finishing

    def __enter__(self) -> OutputPlan:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is None:
                self.commit()
            else:
                self._name_outputs_in(exc)
        finally:
            for _, _, tmp, _ in self._outputs:
                if tmp is not None:
                    remove_path(tmp)
            for lock in reversed(self._locks):
                release_lock(lock)
            self._locks.clear()

    def commit(self) -> None:
        """Move every temporary into place; if one move fails, put every earlier output back."""
        moves = [(flag, final, tmp) for flag, final, tmp, kind in self._outputs if tmp is not None]
        for flag, final, tmp in moves:
            if not os.path.lexists(tmp):
                raise InputError(final, f"nothing was written ({flag}: the temporary {tmp.name} is missing)")
            try:
                fsync_tree(tmp)
            except OSError as exc:
                exc.filename = str(final)
                raise os_error(final, exc) from None
        done: list[tuple[Path, Path | None]] = []  # (final, its earlier version kept aside, or None)
        for _, final, tmp in moves:
            try:
                kept = _keep_aside(final)
                try:
                    if os.path.isdir(tmp) and os.path.lexists(final):
                        remove_path(final)  # an empty folder the user made
                    os.replace(tmp, final)
                except OSError:
                    _undo_keep_aside(final, kept)
                    raise
            except OSError as exc:
                for moved, earlier in reversed(done):
                    _put_back(moved, earlier)
                exc.filename = str(final)
                raise os_error(final, exc) from None
            done.append((final, kept))
        for _, kept in done:
            if kept is not None:
                remove_path(kept)
        self._outputs = [(f, p, None, k) for f, p, _, k in self._outputs]

    def _remember(self, tmp: Path, path: Path) -> None:
        for t, p in ((tmp.absolute(), path.absolute()), (tmp, path), (tmp.name, path.name)):
            self._names[str(t)] = str(p)

    def _name_outputs_in(self, exc: BaseException) -> None:
        """A writer's error names the output, not the temporary it was writing."""
        if isinstance(exc, InputError):
            exc.where, exc.problem = self.public(exc.where), self.public(exc.problem)
            exc.args = (f"{exc.where}: {exc.problem}",)
        elif isinstance(exc, OSError):
            for attr in ("filename", "filename2"):
                if isinstance(getattr(exc, attr), str):
                    setattr(exc, attr, self.public(getattr(exc, attr)))

    def public(self, text: str) -> str:
        """``text`` with every temporary's name replaced by its output's (for messages from writers)."""
        for tmp, final in self._names.items():
            text = text.replace(tmp, final)
        return text


def _keep_aside(final: Path) -> Path | None:
    """Keep ``final``'s current version as ``.<name>.old-<pid>`` (a hard link for a file: ``final`` never goes
    missing); ``None`` if there is none. A killed commit's leftover is restored or removed on the next run."""
    if not os.path.lexists(final):
        return None
    old = temporary_path(final, "old")
    remove_path(old)
    if os.path.isdir(final) and not os.path.islink(final):
        if not any(final.iterdir()):
            return None
        os.rename(final, old)
        return old
    try:
        os.link(final, old, follow_symlinks=False)
    except OSError:  # no hard links here: replace without a way back
        return None
    return old


def _undo_keep_aside(final: Path, kept: Path | None) -> None:
    """After a failed move over ``final``: a folder moved aside goes back; a file's hard link goes (``final`` is
    still that file)."""
    if kept is None:
        return
    with contextlib.suppress(OSError):
        if os.path.isdir(kept) and not os.path.lexists(final):
            os.rename(kept, final)
        else:
            remove_path(kept)


def _put_back(final: Path, kept: Path | None) -> None:
    """Undo a finished move over ``final``: its earlier version back in place, or (there was none) it removed."""
    with contextlib.suppress(OSError):
        if kept is None:
            remove_path(final)
            return
        if os.path.isdir(kept):
            remove_path(final)
            os.rename(kept, final)
        else:
            os.replace(kept, final)


def check_fits(path, *, disk_bytes: int, memory_bytes: int, flag: str, what: str) -> None:
    """Refuse (``InputError`` naming ``flag``) a request whose estimate exceeds the free disk under ``path`` or the
    available memory, before anything is allocated."""
    probe = Path(os.path.abspath(path))
    while not probe.exists():
        probe = probe.parent
    free = shutil.disk_usage(probe).free
    if disk_bytes > free:
        raise InputError(flag, f"{what} needs at least {_size(disk_bytes)} on disk; {probe} has {_size(free)} free")
    available = available_memory_bytes()
    if available is not None and memory_bytes > available:
        raise InputError(flag, f"{what} needs at least {_size(memory_bytes)} of memory; {_size(available)} "
                               f"is available")


def available_memory_bytes() -> int | None:
    """MemAvailable from /proc/meminfo (Linux), else physical memory, else None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (AttributeError, ValueError, OSError):
        return None


def _size(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.1f} PiB"


def inputs_of(**flags) -> dict:
    """``inputs_of(data=..., object=...)`` -> ``{"--data": ..., "--object": ...}`` (underscores become dashes)."""
    return {f"--{k.replace('_', '-')}": v for k, v in flags.items() if v is not None}


__all__ = ["OutputBusy", "OutputPlan", "acquire_lock", "check_fits", "inputs_of", "lock_path", "os_error",
           "release_lock", "temporary_path"]
