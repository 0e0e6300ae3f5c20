"""Outputs: checked before the work, written so that nothing is torn.

Every command uses the same four pieces: :func:`writable_file` and :func:`writable_dir`
check an output before the (slow) work, so a result is never computed only to be lost;
:func:`atomic_output` and :func:`write_text_atomic` write a whole file through a temporary
file in the same folder and ``os.replace``, so a reader sees the old file or the new one,
never half of one; :class:`LineAppender` appends whole lines only (a line cut by a full
disk is cut off again); :class:`FolderLock` keeps two processes out of one output.

Only regular files are outputs: a directory, a device (``/dev/full``, ``/dev/null``) or a
pipe is refused, and so is a path under a file or in a place that cannot be written. A
check fails with :class:`OutputError` (bad input, exit 2); a write that fails during the
work (a full disk, a file size limit) with :class:`OutputWriteError` (exit 1).
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "LOCK_FILE",
    "FolderLock",
    "LineAppender",
    "OutputError",
    "OutputLocked",
    "OutputWriteError",
    "atomic_output",
    "repair_torn_tail",
    "writable_dir",
    "writable_file",
    "write_text_atomic",
]

#: The lock file a command holds in an output folder while it writes there.
LOCK_FILE = ".uuvnet.lock"


class OutputError(ValueError):
    """An output path that cannot be written; the message names the option and the path."""


class OutputWriteError(OutputError):
    """A write that failed during the work (full disk, file size limit, I/O error); what
    was written before it is whole. Exit code 1, not 2: the input was fine."""


class OutputLocked(OutputError):
    """Another process is writing this output (it holds the lock)."""


def _reason(e: BaseException) -> str:
    if isinstance(e, OSError) and e.strerror:
        return e.strerror
    return str(e) or type(e).__name__


def _make_parents(folder: Path, what: str, path: Path) -> None:
    existing = next((a for a in (folder, *folder.parents) if a.exists()), None)
    if existing is not None and not existing.is_dir():
        raise OutputError(f"{what} {path}: {existing} is not a folder")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(
            f"{what} {path}: cannot create the folder {folder}: {_reason(e)}"
        ) from None
    if not folder.is_dir():
        raise OutputError(f"{what} {path}: {folder} is not a folder")


def writable_file(path: str | Path, what: str) -> Path:
    """``path`` as a file that can be written (created with its folders if missing; an
    existing file is left as it is); ``what`` names it in messages, e.g. ``--json``."""
    p = Path(path)
    if p.exists() and not p.is_file():
        kind = "a folder" if p.is_dir() else "a device or pipe"
        raise OutputError(f"{what} {p}: is {kind}, not a regular file")
    _make_parents(p.parent, what, p)
    existed = p.exists()
    try:
        with p.open("ab"):
            pass
    except OSError as e:
        raise OutputError(f"{what} {p}: cannot write: {_reason(e)}") from None
    if not existed:
        with contextlib.suppress(OSError):
            p.unlink()
    return p


def writable_dir(path: str | Path, what: str) -> Path:
    """``path`` as a folder in which files can be written (created if missing)."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what} {p}: is not a folder")
    _make_parents(p, what, p)
    try:
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        raise OutputError(f"{what} {p}: cannot write in this folder: {_reason(e)}") from None
    return p


# --------------------------------------------------------------------------- whole files


def _fsync(path: Path) -> None:
    with contextlib.suppress(OSError), path.open("rb") as f:
        os.fsync(f.fileno())


@contextlib.contextmanager
def atomic_output(path: str | Path, what: str) -> Iterator[Path]:
    """A temporary path next to ``path`` to write the whole file to; on success it replaces
    ``path`` (``os.replace``), on any failure it is removed and ``path`` is left as it was.

    A write error (``OSError``: full disk, file size limit) becomes one
    :class:`OutputWriteError` naming ``what`` and ``path``. Writers that pick the format by
    the file's suffix (matplotlib) get a temporary path with the same suffix.
    """
    target = Path(path)
    if target.is_symlink():  # write the file it names; the link stays a link
        target = target.resolve()
    if target.exists() and not target.is_file():  # never replace a device, pipe or folder
        kind = "a folder" if target.is_dir() else "a device or pipe"
        raise OutputError(f"{what} {path}: is {kind}, not a regular file")
    try:
        fd, name = tempfile.mkstemp(
            prefix=f".{target.name}.", suffix=f".tmp{target.suffix}", dir=target.parent
        )
    except OSError as e:
        raise OutputWriteError(f"{what} {path}: cannot write: {_reason(e)}") from None
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, target)
    except OSError as e:
        raise OutputWriteError(f"{what} {target}: cannot write: {_reason(e)}") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink()


def write_text_atomic(path: str | Path, text: str, what: str) -> Path:
    """Write ``text`` (UTF-8) as the whole of ``path``, atomically (:func:`atomic_output`)."""
    with atomic_output(path, what) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


# --------------------------------------------------------------------------- whole lines


def repair_torn_tail(path: Path) -> int:
    """Cut a last line without its newline (a write cut by a crash) off the file, so that
    every line is whole again (``jq`` reads the file); returns the bytes cut."""
    if not path.is_file() or path.stat().st_size == 0:
        return 0
    with path.open("r+b") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return 0
        keep, pos = 0, size
        while pos > 0 and not keep:  # find the last newline, reading backwards
            step = min(65536, pos)
            pos -= step
            f.seek(pos)
            i = f.read(step).rfind(b"\n")
            if i >= 0:
                keep = pos + i + 1
        f.truncate(keep)
        os.fsync(f.fileno())
        return size - keep


class LineAppender:
    """Appends whole lines to a file, each written, flushed and fsynced before the next.

    A line the system cuts short (``ENOSPC``, ``EFBIG`` under a file size limit) is cut off
    the file again before :class:`OutputWriteError` is raised, so every line in the file
    stays whole and a resumed writer finds only complete records. Opening it cuts a torn
    last line left by a crash (:func:`repair_torn_tail`).
    """

    def __init__(self, path: str | Path, what: str) -> None:
        self.path, self.what = Path(path), what
        try:
            repair_torn_tail(self.path)
            self.fd: int | None = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        except OSError as e:
            raise OutputWriteError(f"{what} {self.path}: cannot write: {_reason(e)}") from None

    def write_line(self, line: str) -> None:
        """Append ``line`` and a newline, all of it or nothing."""
        if self.fd is None:
            raise OutputWriteError(f"{self.what} {self.path}: already closed")
        data = (line.rstrip("\n") + "\n").encode("utf-8")
        start = os.fstat(self.fd).st_size
        try:
            view = memoryview(data)
            while view:
                n = os.write(self.fd, view)
                if n == 0:  # pragma: no cover - write(2) returns 0 only for 0 bytes
                    raise OSError(errno.EIO, os.strerror(errno.EIO))
                view = view[n:]
            os.fsync(self.fd)
        except OSError as e:
            with contextlib.suppress(OSError):  # truncating needs no space
                os.ftruncate(self.fd, start)
            raise OutputWriteError(
                f"{self.what} {self.path}: cannot write: {_reason(e)}; the lines already "
                "written are whole"
            ) from None

    def close(self) -> None:
        if self.fd is not None:
            with contextlib.suppress(OSError):
                os.close(self.fd)
            self.fd = None

    def __enter__(self) -> LineAppender:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------- locks


class FolderLock:
    """An exclusive ``flock`` on ``path`` (a results file, or the lock file of an output
    folder) while a command writes: two commands on one output would run the same work
    twice and interleave their writes. No-op where ``fcntl`` is missing (Windows) or the
    file system has no locks.

    ``holder`` names the kind of command in the refusal, e.g. ``uuvnet sweep``.
    """

    def __init__(self, path: str | Path, holder: str = "uuvnet") -> None:
        self.path = Path(path)
        self.holder = holder
        self.f: Any = None

    def __enter__(self) -> FolderLock:
        try:
            import fcntl
        except ImportError:
            return self
        self.f = self.path.open("a")
        try:
            fcntl.flock(self.f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if not isinstance(e, BlockingIOError):  # no locks on this file system: go on
                return self
            self.f.close()
            self.f = None
            raise OutputLocked(
                f"{self.path}: another {self.holder} is writing here (it holds this lock); "
                "wait for it to end, or give another --out"
            ) from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self.f is not None:
            self.f.close()  # closing the file releases the lock
            self.f = None
