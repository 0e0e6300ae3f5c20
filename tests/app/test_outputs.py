"""Outputs (uuvnet.app.outputs): checked before the work, whole files replaced atomically,
appends of whole lines only (also when the disk is full or a file size limit bites), and
one writer per output (the lock)."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from uuvnet.app.outputs import (
    FolderLock,
    LineAppender,
    OutputError,
    OutputLocked,
    OutputWriteError,
    atomic_output,
    writable_dir,
    writable_file,
    write_text_atomic,
)

#: Bytes a process may write to one file in the size-limited subprocesses.
LIMIT = 4096

#: Runs CODE with a file size limit (RLIMIT_FSIZE) and SIGXFSZ ignored, so a write past
#: the limit fails with EFBIG (as a full disk fails with ENOSPC) instead of killing.
LIMITED = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
resource.setrlimit(resource.RLIMIT_FSIZE, ({limit}, {limit}))
{code}
"""


def _limited(code: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    script = LIMITED.format(limit=LIMIT, code=textwrap.dedent(code))
    return subprocess.run(
        [sys.executable, "-c", script], cwd=tmp_path, capture_output=True, text=True, timeout=60
    )


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if ".tmp" in p.name)


def test_atomic_output_keeps_the_old_file_when_the_writer_fails(tmp_path: Path) -> None:
    target = tmp_path / "summary.json"
    target.write_text("old\n")
    with pytest.raises(RuntimeError), atomic_output(target, "--out") as tmp:
        tmp.write_text("half of the new")
        raise RuntimeError("the writer broke")
    assert target.read_text() == "old\n" and _leftovers(tmp_path) == []
    # negative control: a writer that finishes replaces the file
    with atomic_output(target, "--out") as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".json"  # same folder, same kind
        tmp.write_text("new\n")
    assert target.read_text() == "new\n" and _leftovers(tmp_path) == []


def test_a_size_limit_is_one_error_and_the_old_file_stays(tmp_path: Path) -> None:
    """Under a file size limit an atomic write fails as OutputWriteError, the old file
    whole; the naive write under the same limit tears the file (the control)."""
    (tmp_path / "a.txt").write_text("old a\n")
    (tmp_path / "b.txt").write_text("old b\n")
    res = _limited(
        f"""
        from pathlib import Path
        from uuvnet.app.outputs import OutputWriteError, write_text_atomic
        try:
            write_text_atomic("a.txt", "x" * {3 * LIMIT}, "--out")
        except OutputWriteError as e:
            print("refused:", e)
        try:
            Path("b.txt").write_text("y" * {3 * LIMIT})
        except OSError as e:
            print("naive:", e.strerror)
        """,
        tmp_path,
    )
    assert "refused: --out a.txt: cannot write: File too large" in res.stdout, res.stderr
    assert (tmp_path / "a.txt").read_text() == "old a\n" and _leftovers(tmp_path) == []
    assert "naive: File too large" in res.stdout
    assert (tmp_path / "b.txt").read_text() == "y" * LIMIT  # torn: what the limit allowed


def test_appends_stay_whole_lines_when_the_disk_fills(tmp_path: Path) -> None:
    """LineAppender under a size limit: every line in the file is whole and the error
    says so; a buffered append under the same limit leaves a torn last line (control)."""
    record = json.dumps({"seed": 0, "pad": "z" * 300})
    res = _limited(
        f"""
        from uuvnet.app.outputs import LineAppender, OutputWriteError
        w = LineAppender("whole.jsonl", "--out")
        try:
            for i in range(100):
                w.write_line({record!r})
        except OutputWriteError as e:
            print("stopped:", e)
        w.close()
        try:
            with open("naive.jsonl", "a") as f:
                for i in range(100):
                    f.write({record!r} + "\\n")
                    f.flush()
        except OSError as e:
            print("naive:", e.strerror)
        """,
        tmp_path,
    )
    assert "stopped: --out whole.jsonl: cannot write: File too large" in res.stdout, res.stderr
    assert "already written are whole" in res.stdout
    whole = (tmp_path / "whole.jsonl").read_bytes()
    assert whole.endswith(b"\n") and len(whole.splitlines()) == LIMIT // (len(record) + 1)
    assert all(json.loads(x) for x in whole.splitlines())
    naive = (tmp_path / "naive.jsonl").read_bytes()
    assert "naive: File too large" in res.stdout and not naive.endswith(b"\n")


def test_appender_cuts_a_torn_tail_left_by_a_crash(tmp_path: Path) -> None:
    path = tmp_path / "runs.jsonl"
    path.write_text('{"seed": 0}\n{"seed": 1, "cut by a cr')
    with LineAppender(path, "--out") as w:
        w.write_line('{"seed": 2}')
    assert path.read_text() == '{"seed": 0}\n{"seed": 2}\n'


def test_devices_folders_and_paths_under_files_are_refused(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    for check, target, why in [
        (writable_file, "/dev/full", "a device or pipe, not a regular file"),
        (writable_file, str(tmp_path), "is a folder"),
        (writable_file, f"{tmp_path}/file/x.json", "is not a folder"),
        (writable_dir, f"{tmp_path}/file", "is not a folder"),
        (writable_dir, f"{tmp_path}/file/sub", "is not a folder"),
        (writable_dir, "/dev/full", "is not a folder"),
    ]:
        with pytest.raises(OutputError, match=why) as err:
            check(target, "--out")
        assert not isinstance(err.value, OutputWriteError)  # a check: exit 2, not 1
    # negative controls: new files and folders are fine
    assert writable_file(tmp_path / "new" / "r.json", "--out").parent.is_dir()
    assert writable_dir(tmp_path / "d" / "e", "--out").is_dir()


def test_atomic_writes_never_replace_a_device_pipe_or_folder(tmp_path: Path) -> None:
    """A pipe (or a device, or a folder) where a file should go is refused and left as it
    is (as root, ``os.replace`` would turn ``/dev/full`` into a file); a symlink to a file
    writes that file and stays a link (the control)."""
    pipe = tmp_path / "pipe"
    os.mkfifo(pipe)
    for target, why in [(pipe, "a device or pipe"), (tmp_path, "a folder")]:
        with pytest.raises(OutputError, match=why):
            write_text_atomic(target, "x", "--out")
    assert stat.S_ISFIFO(pipe.lstat().st_mode) and _leftovers(tmp_path) == []
    real = tmp_path / "real.json"
    real.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(real)
    write_text_atomic(link, "new", "--out")
    assert link.is_symlink() and real.read_text() == "new"


def test_a_second_holder_of_the_lock_is_refused(tmp_path: Path) -> None:
    lock = tmp_path / ".uuvnet.lock"
    code = (
        "import sys\nfrom uuvnet.app.outputs import FolderLock, OutputLocked\n"
        f"try:\n    FolderLock({str(lock)!r}, 'uuvnet sweep').__enter__()\n"
        "except OutputLocked as e:\n    print('locked:', e); sys.exit(3)\nprint('got it')\n"
    )
    with FolderLock(lock, "uuvnet sweep"):
        held = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        assert held.returncode == 3, held.stderr
        assert f"{lock}: another uuvnet sweep is writing here" in held.stdout
        with pytest.raises(OutputLocked):  # in this process too (another open file)
            FolderLock(lock).__enter__()
    free = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert free.returncode == 0 and "got it" in free.stdout  # negative control: released
