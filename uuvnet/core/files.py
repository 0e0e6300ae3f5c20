"""Which files a scenario or world file may name: regular files of the right kind, never
the kernel's and devices' pseudo-files (docs/scenarios.md, "Files a scenario names").

A path is checked before anything opens it, so a FIFO cannot hang a command and
``/proc/self/environ`` is never read."""

from __future__ import annotations

import os
import stat
from collections.abc import Iterable
from pathlib import Path

__all__ = ["SYSTEM_DIRS", "file_problem"]

#: Folders of pseudo-files and devices: nothing under them is a scenario's file.
SYSTEM_DIRS = (Path("/proc"), Path("/sys"), Path("/dev"))


def file_problem(
    path: str | os.PathLike[str], suffixes: Iterable[str] | None, what: str
) -> str | None:
    """Why ``path`` cannot be read as ``what`` (a short phrase), or None when it can: it
    must resolve (symbolic links followed) outside :data:`SYSTEM_DIRS`, end in one of
    ``suffixes`` (any case; None: any suffix) and be an existing regular file."""
    p = Path(path)
    real = Path(os.path.realpath(p))
    for d in SYSTEM_DIRS:
        if real == d or d in real.parents:
            return f"under {d}: not {what} (system and device files are never read)"
    if suffixes is not None:
        allowed = sorted({s.lower() for s in suffixes})
        if p.suffix.lower() not in allowed:
            shown = ", ".join(allowed) if len(allowed) <= 8 else ", ".join(allowed[:8]) + ", ..."
            return f"not {what}: expected a file ending in {shown}"
    try:
        st = os.stat(real)
    except FileNotFoundError:
        return "no such file"
    except OSError as e:
        return f"cannot read: {e.strerror or e}"
    if not stat.S_ISREG(st.st_mode):
        return f"not {what}: not a regular file (a directory, device or FIFO)"
    return None
