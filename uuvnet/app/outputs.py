"""Output paths checked before the work: a run, a batch or a figure whose output cannot be
written fails at once with the option and the reason, instead of losing its result.

Only regular files are outputs: a directory, a device (``/dev/full``, ``/dev/null``) or a
pipe is refused, and so is a path under a file or in a place that cannot be written.
"""

from __future__ import annotations

import contextlib
import tempfile
from pathlib import Path

__all__ = ["OutputError", "writable_dir", "writable_file"]


class OutputError(ValueError):
    """An output path that cannot be written; the message names the option and the path."""


def _reason(e: OSError) -> str:
    return e.strerror or type(e).__name__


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
    _make_parents(p, what, p)
    try:
        with tempfile.TemporaryFile(dir=p):
            pass
    except OSError as e:
        raise OutputError(f"{what} {p}: cannot write in this folder: {_reason(e)}") from None
    return p
