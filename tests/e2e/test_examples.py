"""The example scripts in scenarios/examples run and say what they claim."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "scenarios" / "examples"


def run_example(name: str, *args: str) -> str:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


def test_sound_speed_sweep_slower_sound_builds_the_tree_later():
    """Same seeds at both speeds: the slow sound's median tree is later (each hop of
    Algorithm 1 waits for the sound) and every run still reaches rendezvous."""
    out = run_example("sound_speed_sweep.py", "--seeds", "3", "--speeds", "1500,15")
    rows = {float(r[0]): r for r in (line.split() for line in out.splitlines()[1:])}
    assert set(rows) == {1500.0, 15.0}
    assert float(rows[15.0][2]) > float(rows[1500.0][2])  # tree built later
    assert rows[1500.0][1] == rows[15.0][1] == "3/3"


def test_lossy_modem_costs_messages_and_the_ideal_one_reaches_rendezvous():
    """The lossy profile is not asserted to succeed: over quick seeds 0-99 it reached
    rendezvous in about 60% of the runs (before and after per-sample detection alike;
    a UUV whose every answer is lost gives up on its neighbours and the tree does not
    span the fleet), so which two seeds succeed is luck, not a property."""
    out = run_example("lossy_modem.py", "--seeds", "2")
    lines = [line for line in out.splitlines() if "seed" in line]
    assert len(lines) == 4
    ideal = [line for line in lines if "ideal" in line]
    lossy = [line for line in lines if "kbit" in line]
    assert len(ideal) == len(lossy) == 2
    assert all("success=True" in line and "lost+collided=0" in line for line in ideal)
    assert all("lost+collided=0" not in line for line in lossy)
