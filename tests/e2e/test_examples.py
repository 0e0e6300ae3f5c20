"""The example scripts in scenarios/examples run and say what they claim."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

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
    out = run_example("sound_speed_sweep.py", "--seed", "1", "--speeds", "1500,15")
    rows = [line.split() for line in out.splitlines()[1:]]
    built = {float(r[0]): float(r[1]) for r in rows}
    assert built[15.0] > built[1500.0]
    assert all(r[2] != "None" for r in rows)  # both reach rendezvous


@pytest.mark.xfail(
    strict=True,
    reason="known limit (docs/protocol.md): on a 5 kbit/s half-duplex collision channel the "
    "membership probes lose most acknowledgements and confirm healthy UUVs faulty",
)
def test_lossy_modem_still_reaches_rendezvous():
    out = run_example("lossy_modem.py", "--seeds", "2")
    lines = [line for line in out.splitlines() if "seed" in line]
    assert len(lines) == 4 and all("success=True" in line for line in lines)
    lossy = [line for line in lines if "kbit" in line]
    assert all("lost+collided=0" not in line for line in lossy)
