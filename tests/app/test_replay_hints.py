"""Hints that tell the user to run the viewer name it by its real path (issue 18, item 9):
a newcomer who has not activated the venv can paste them as printed."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

from click.testing import CliRunner

from uuvnet.app.cli.main import main
from uuvnet.app.replay import instructions, tool_path


def _runnable(word: str) -> bool:
    """An absolute path to an executable file that answers ``--version``."""
    p = Path(word)
    if not (p.is_absolute() and p.is_file() and os.access(p, os.X_OK)):
        return False
    res = subprocess.run([word, "--version"], capture_output=True, timeout=60, env={})
    return res.returncode == 0


def _hint_commands(text: str) -> list[list[str]]:
    """The commands of the no-display hint (after 'display:', 'here):' and 'or:')."""
    cmds = re.findall(r"(?:display|here\)):\s+(.+)", text)
    cmds += re.findall(r"\(or: (.+?)\)", text)
    return [shlex.split(c) for c in cmds]


def test_no_display_hint_names_executables_by_path(tmp_path):
    rrd = tmp_path / "my run.rrd"  # a space: the hint quotes it
    cmds = _hint_commands(instructions(rrd))
    assert len(cmds) == 3
    for cmd in cmds:
        assert _runnable(cmd[0]), cmd
        assert str(rrd) in cmd
    assert Path(cmds[0][0]).name == "rerun" and Path(cmds[2][0]).name == "uuvnet"


def test_negative_control_bare_names_fail_the_check(tmp_path, monkeypatch):
    """Without uuvnet next to the Python and nothing on PATH the hint falls back to the
    bare names, which the check refuses."""
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    monkeypatch.setenv("PATH", str(tmp_path))
    assert tool_path("rerun") == "rerun"
    cmds = _hint_commands(instructions(tmp_path / "r.rrd"))
    assert not any(_runnable(c[0]) for c in cmds)


def test_run_record_hint_names_uuvnet_by_path(tmp_path):
    rrd = tmp_path / "q.rrd"
    res = CliRunner().invoke(main, ["run", "quick", "--seed", "1", "--record", str(rrd)])
    assert res.exit_code in (0, 1), res.output
    (cmd,) = re.findall(r"\(replay: (.+?)\)", res.output.replace("\n", " "))
    words = shlex.split(cmd)
    assert _runnable(words[0]) and words[1:] == ["replay", str(rrd)]
