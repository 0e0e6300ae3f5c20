"""tools/bench.py's scaling study: a complete case, a case stopped by its budget, the
progress record of a killed case, the figures and the table."""

from __future__ import annotations

import resource
import sys
from pathlib import Path

TOOLS = Path(__file__).resolve().parents[2] / "tools"
sys.path.insert(0, str(TOOLS))

import bench  # noqa: E402
import bench_scaling  # noqa: E402


def maxrss() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def test_scaling_cases_report_what_they_reached(tmp_path, capsys):
    done = bench_scaling.child_scaling({"n": 20, "t_max": 6.0, "budget_s": None}, maxrss)
    assert not done["timed_out"] and done["sim_time_s"] == 6.0 and done["ticks"] == 20
    assert set(bench_scaling.COMPONENTS) <= set(done["us_per_tick"])
    assert done["messages_per_uuv"] > 0 and done["tree_depth"] >= 1
    # a budget far below what the run needs (its hundreds of ticks take well over 0.05 s
    # of wall time): it stops at a tick and says where
    cut = bench_scaling.child_scaling({"n": 60, "t_max": 5000.0, "budget_s": 0.05}, maxrss)
    assert cut["timed_out"] and 0 < cut["sim_time_s"] < 5000.0
    assert cut["rendezvous_time_s"] is None
    printed = capsys.readouterr().out
    last = bench_scaling.last_progress(printed)
    assert last is not None and last["n"] == 60 and last["phase"] in ("built", "running")
    rows = [
        {**done, "n": 20},
        {**cut, "n": 60},
        {"n": 5000, "error": "killed", "progress": {"phase": "building", "wall_s": 9.0}},
    ]
    table = bench_scaling.scaling_table(rows)
    assert "stopped at t =" in table and "killed while building" in table
    paths = bench_scaling.plot_scaling(rows, tmp_path, "test")
    assert [p.name for p in paths] == ["scaling-cost.png", "scaling-algorithm.png"]
    assert all(p.stat().st_size > 20_000 for p in paths)
    fits = bench_scaling.exponents(rows, bench.fit_exponent)
    assert fits["sizes"] == [20]  # only complete runs are fitted


def test_last_progress_reads_the_last_record_of_killed_output():
    out = b'noise\nBENCH-PROGRESS {"phase": "built", "n": 7}\nBENCH-PROGRESS {"phase": "running"}\n'
    assert bench_scaling.last_progress(out) == {"phase": "running"}
    assert bench_scaling.last_progress(None) is None
    assert bench_scaling.last_progress("no record here") is None
