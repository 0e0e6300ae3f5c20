"""tools/paired_differences.py: per-seed differences against a baseline cell, checked
against a hand calculation on a small table written with the sweep's own table code."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq

from uuvnet.app.batch.table import rows_to_table

ROOT = Path(__file__).resolve().parents[2]
TOOL = ROOT / "tools" / "paired_differences.py"


def _row(cell: int, bitrate: float, seed: int, rdv: float | None, ready: float) -> dict:
    return {
        "channel.bitrate_bps": bitrate,
        "cell": cell,
        "seed": seed,
        "success": rdv is not None,
        "rendezvous_time_s": rdv,
        "tree_ready_s": ready,
    }


def _run(tmp_path: Path, rows: list[dict], *baseline: str) -> list[str]:
    pq.write_table(rows_to_table(rows, ["channel.bitrate_bps"]), tmp_path / "results.parquet")
    args = [sys.executable, str(TOOL), str(tmp_path)]
    for b in baseline:
        args += ["--baseline", b]
    out = subprocess.run(args, capture_output=True, text=True, check=True, cwd=ROOT).stdout
    return [line for line in out.splitlines() if line.startswith("| ")]


def test_paired_differences_by_hand(tmp_path: Path) -> None:
    rows = [
        _row(0, float("inf"), 0, 100.0, 1.0),
        _row(0, float("inf"), 1, 200.0, 2.0),
        _row(0, float("inf"), 2, 150.0, 1.5),
        # the slow modem: seed 0 +10 s, seed 1 +30 s, seed 2 failed (left out)
        _row(1, 80.0, 0, 110.0, 11.0),
        _row(1, 80.0, 1, 230.0, 12.0),
        _row(1, 80.0, 2, None, 11.5),
    ]
    lines = _run(tmp_path, rows, "channel.bitrate_bps=inf")
    assert lines[1] == "| inf | 3 | +0.0 | 0/3 | +0 |"
    # median of (+10, +30) = +20; both slower; tree ready +10 in every seed
    assert lines[2] == "| 80.0 | 2 | +20.0 | 2/2 | +10 |"
    # negative control: the other baseline flips the signs
    flipped = _run(tmp_path, rows, "channel.bitrate_bps=80.0")
    assert flipped[1] == "| inf | 2 | -20.0 | 0/2 | -10 |"
