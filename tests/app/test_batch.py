"""Monte Carlo batches (uuvnet.app.batch): JSONL output, reproducibility, resume, failures."""

from __future__ import annotations

import json
import os
import shutil
import statistics
import threading
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

import uuvnet
import uuvnet.app.batch.executors as batch
from uuvnet.app.batch import Stats, read_records, run_batch, summarise
from uuvnet.app.cli.mc import mc_command
from uuvnet.app.scenarios import ScenarioError
from uuvnet.sim.simulation import Simulation

SEEDS = [0, 1, 2, 3]


def _comparable(rec: dict[str, Any]) -> dict[str, Any]:
    """A record without its wall-clock time (the only field that may differ)."""
    return {k: v for k, v in rec.items() if k != "wall_time_s"}


def _by_seed(records: list[dict[str, Any]]) -> dict[int, dict[str, Any]]:
    return {r["seed"]: _comparable(r) for r in records}


@pytest.fixture(scope="module")
def reference() -> dict[int, dict[str, Any]]:
    """In-process uuvnet.run results, through the same JSON round trip as the file."""
    out = {}
    for s in SEEDS:
        rec = uuvnet.run("quick", seed=s, record_trajectory=False).to_dict()
        out[s] = _comparable(json.loads(json.dumps(rec)))
    return out


@pytest.fixture(scope="module")
def batch4(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Any]:
    """A 4-run batch of `quick` on 2 worker processes."""
    out = tmp_path_factory.mktemp("batch") / "quick.jsonl"
    summary = run_batch("quick", SEEDS, out, workers=2, progress=False)
    return out, summary


def test_process_batch_matches_inprocess_runs(batch4, reference) -> None:
    out, summary = batch4
    records = read_records(out)
    lines = out.read_text().splitlines()
    assert len(lines) == len(SEEDS) and all(json.loads(line) for line in lines)
    assert sorted(r["seed"] for r in records) == SEEDS
    assert _by_seed(records) == reference
    assert "trajectory" not in records[0]
    assert summary.n_runs == summary.n_executed == 4 and summary.n_skipped == 0
    assert summary.n_success == sum(r["success"] for r in reference.values())
    assert summary.complete and summary.workers == 2
    assert summary.wall_time_s > 0 and summary.runs_per_s > 0


def test_worker_count_does_not_change_results(tmp_path: Path, reference) -> None:
    out = tmp_path / "one.jsonl"
    run_batch("quick", SEEDS[:2], out, workers=1, progress=False)
    got = _by_seed(read_records(out))
    assert got == {s: reference[s] for s in SEEDS[:2]}


def test_pool_started_while_threads_run(tmp_path: Path, reference) -> None:
    """With other threads alive the workers start by forkserver, not fork: same results."""
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait, daemon=True)
    thread.start()
    try:
        assert batch._mp_context().get_start_method() in ("forkserver", "spawn")
        out = tmp_path / "threads.jsonl"
        run_batch("quick", SEEDS[2:], out, workers=2, progress=False)
    finally:
        stop.set()
        thread.join()
    assert _by_seed(read_records(out)) == {s: reference[s] for s in SEEDS[2:]}


def test_summary_statistics(batch4, reference) -> None:
    out, summary = batch4
    again = summarise(out)
    times = [r["rendezvous_time_s"] for r in reference.values() if r["success"]]
    assert again.rendezvous_time_s == summary.rendezvous_time_s == Stats.of(times)
    assert again.rendezvous_time_s.min == min(times)
    assert again.rendezvous_time_s.max == max(times)
    depths = [r["tree_depth"] for r in reference.values()]
    assert again.tree_depth.median == pytest.approx(statistics.median(depths))
    sent = [sum(r["messages_sent"].values()) for r in reference.values()]
    assert again.messages_sent.mean == pytest.approx(sum(sent) / len(sent))
    assert again.success_rate == summary.success_rate
    assert again.wall_time_s is None and again.runs_per_s is None
    d = summary.to_dict()
    assert json.loads(json.dumps(d))["rendezvous_time_s"]["median"] == Stats.of(times).median


def test_stats_of() -> None:
    s = Stats.of([1.0, 2.0, 3.0, 4.0, None, float("nan")])
    assert (s.n, s.mean, s.median, s.min, s.max) == (4, 2.5, 2.5, 1.0, 4.0)
    assert s.p10 == pytest.approx(1.3) and s.p90 == pytest.approx(3.7)
    assert Stats.of([]) == Stats(0)


def test_resume_runs_only_missing_seeds(tmp_path: Path, batch4, reference) -> None:
    out = tmp_path / "resume.jsonl"
    shutil.copy(batch4[0], out)
    summary = run_batch("quick", range(6), out, workers=2, progress=False)
    assert summary.n_executed == 2 and summary.n_skipped == 4
    assert summary.n_runs == 6 and summary.n_requested == 6
    records = read_records(out)
    assert len(out.read_text().splitlines()) == 6
    assert sorted(r["seed"] for r in records) == list(range(6))
    assert {s: r for s, r in _by_seed(records).items() if s in reference} == reference
    # A different configuration shares the file but not the finished seeds.
    other = run_batch("quick", [0], out, workers=1, overrides={"run.t_max_s": 599}, progress=False)
    assert other.n_executed == 1 and other.n_skipped == 0 and other.n_runs == 1
    assert len(read_records(out)) == 7
    assert summarise(out).n_runs == 7
    assert summarise(out, scenario_hash=summary.scenario_hash).n_runs == 6
    # Nothing left to do.
    again = run_batch("quick", range(6), out, workers=2, progress=False)
    assert again.n_executed == 0 and again.n_skipped == 6 and again.n_runs == 6


def test_no_resume_starts_afresh(tmp_path: Path, batch4) -> None:
    out = tmp_path / "fresh.jsonl"
    shutil.copy(batch4[0], out)
    summary = run_batch("quick", [7], out, workers=1, progress=False, resume=False)
    assert [r["seed"] for r in read_records(out)] == [7]
    assert summary.n_runs == 1 and summary.n_skipped == 0


def test_torn_last_line_is_repaired(tmp_path: Path, batch4) -> None:
    out = tmp_path / "torn.jsonl"
    text = batch4[0].read_text().splitlines()
    out.write_text("\n".join(text[:2]) + "\n" + text[2][:100])  # crash mid-write
    summary = run_batch("quick", SEEDS[:3], out, workers=1, progress=False)
    assert summary.n_skipped == 2 and summary.n_executed == 1
    assert summary.n_unreadable_lines == 0 and summary.n_runs == 3
    assert sorted(r["seed"] for r in read_records(out)) == SEEDS[:3]
    # every line is a whole JSON object again (what jq and pandas need)
    lines = out.read_text().splitlines()
    assert len(lines) == 3 and all(isinstance(json.loads(x), dict) for x in lines)
    # negative control: the fragment alone is not JSON (so it had to go)
    with pytest.raises(json.JSONDecodeError):
        json.loads(text[2][:100])


def test_failing_run_is_recorded_and_batch_goes_on(tmp_path: Path, monkeypatch) -> None:
    original = Simulation.run

    def run_or_fail(self: Simulation):
        if self.seed == 2:
            raise RuntimeError("boom at seed 2")
        return original(self)

    monkeypatch.setattr(Simulation, "run", run_or_fail)
    out = tmp_path / "fail.jsonl"
    summary = run_batch("quick", SEEDS, out, workers=1, progress=False)
    records = {r["seed"]: r for r in read_records(out)}
    assert sorted(records) == SEEDS
    bad = records[2]
    assert bad["success"] is False and bad["error"] == "boom at seed 2"
    assert bad["error_type"] == "RuntimeError" and "boom" in bad["traceback"]
    assert bad["scenario_hash"] == records[0]["scenario_hash"]
    assert all(records[s]["success"] for s in (0, 1, 3))
    assert summary.n_errors == 1 and summary.n_success == 3
    assert summary.errors == {"RuntimeError: boom at seed 2": 1}
    # A resumed batch keeps the recorded failure unless asked to retry it.
    monkeypatch.setattr(Simulation, "run", original)
    assert run_batch("quick", SEEDS, out, workers=1, progress=False).n_executed == 0
    retried = run_batch("quick", SEEDS, out, workers=1, progress=False, retry_errors=True)
    assert retried.n_executed == 1 and retried.n_errors == 0 and retried.n_success == 4
    assert len(read_records(out)) == 5  # the retry is appended; the last record counts


def test_interrupt_keeps_finished_runs(tmp_path: Path, monkeypatch) -> None:
    original = Simulation.run

    def ctrl_c_at_seed_2(self: Simulation):
        if self.seed == 2:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(Simulation, "run", ctrl_c_at_seed_2)
    out = tmp_path / "interrupted.jsonl"
    with pytest.raises(KeyboardInterrupt):
        run_batch("quick", SEEDS, out, workers=1, progress=False)
    assert [r["seed"] for r in read_records(out)] == [0, 1]  # not recorded as a failure
    monkeypatch.setattr(Simulation, "run", original)
    again = run_batch("quick", SEEDS, out, workers=1, progress=False)
    assert again.n_skipped == 2 and again.n_executed == 2 and again.n_success == 4


def test_dead_worker_loses_only_its_runs(tmp_path: Path, monkeypatch) -> None:
    if batch._mp_context().get_start_method() != "fork":
        pytest.skip("needs fork workers (they inherit the patched Simulation.run)")
    original = Simulation.run

    def die_at_seed_1(self: Simulation):
        if self.seed == 1:
            os._exit(3)  # a killed worker: no exception, no result
        return original(self)

    monkeypatch.setattr(Simulation, "run", die_at_seed_1)
    out = tmp_path / "dead.jsonl"
    summary = run_batch("quick", [0, 1], out, workers=2, progress=False)
    assert not summary.complete and 1 in summary.lost  # seed 0 may be lost with it
    assert "BrokenProcessPool" in summary.lost[1]
    assert summary.n_lost + summary.n_runs == 2
    assert 1 not in [r["seed"] for r in read_records(out)]  # not recorded: rerun runs it
    monkeypatch.setattr(Simulation, "run", original)
    again = run_batch("quick", [0, 1], out, workers=2, progress=False)
    assert again.n_executed == summary.n_lost and again.n_runs == 2 and again.complete


def test_run_that_raises_in_a_worker_process(tmp_path: Path) -> None:
    out = tmp_path / "deploy.jsonl"
    impossible = {"fleet.walk_spacing": 0.95, "fleet.max_deploy_attempts": 1}
    summary = run_batch("quick", [0, 1], out, workers=2, overrides=impossible, progress=False)
    records = read_records(out)
    assert len(records) == 2 and summary.n_errors == 2 and summary.complete
    assert all(r["error_type"] == "DeploymentError" for r in records)
    assert all("cannot deploy" in r["error"] for r in records)


def test_scenario_error_fails_before_any_work(tmp_path: Path, monkeypatch) -> None:
    def no_pool(*args, **kwargs):
        raise AssertionError("a worker pool was started")

    monkeypatch.setattr(batch, "ProcessPoolExecutor", no_pool)
    out = tmp_path / "never.jsonl"
    with pytest.raises(ScenarioError, match="unknown scenario"):
        run_batch("no-such-scenario", SEEDS, out, workers=2, progress=False)
    with pytest.raises(ScenarioError, match=r"fleet\.n_uuvs = 1: must be >= 2"):
        run_batch("quick", SEEDS, out, overrides={"fleet.n_uuvs": 1}, progress=False)
    with pytest.raises(ValueError, match="local-dask"):
        run_batch("quick", SEEDS, out, scheduler="local-dsak", progress=False)
    assert not out.exists()


def test_local_dask_cluster_gives_same_results(tmp_path: Path, reference) -> None:
    pytest.importorskip("distributed")
    out = tmp_path / "dask.jsonl"
    summary = run_batch("quick", SEEDS, out, workers=2, scheduler="local-dask", progress=False)
    assert _by_seed(read_records(out)) == reference
    assert summary.n_executed == 4 and summary.scheduler == "local-dask"


def test_mc_command(tmp_path: Path) -> None:
    out = tmp_path / "mc.jsonl"
    runner = CliRunner()
    args = ["quick", "--runs", "3", "--seed-start", "10", "-w", "1", "--out", str(out)]
    res = runner.invoke(
        mc_command, [*args, "--no-progress", "--summary-json", str(tmp_path / "s.json")]
    )
    assert res.exit_code == 0, res.output
    assert "success rate" in res.output and "results:" in res.output and "mc.jsonl" in res.output
    assert sorted(r["seed"] for r in read_records(out)) == [10, 11, 12]
    assert json.loads((tmp_path / "s.json").read_text())["n_runs"] == 3

    res = runner.invoke(mc_command, [*args[:2], "4", *args[3:], "--no-progress"])
    assert res.exit_code == 0, res.output
    assert len(read_records(out)) == 4
    assert "skipped (in file)" in res.output

    res = runner.invoke(mc_command, ["quick", "--runs", "2", "--set", "fleet.n_uuvs=1"])
    assert res.exit_code == 2
    assert "scenario error" in res.output and "fleet.n_uuvs = 1" in res.output
    res = runner.invoke(mc_command, ["quick", "--runs", "2", "--dask", "lcl"])
    assert res.exit_code == 2 and "--dask" in res.output


def test_mc_command_default_file_and_set(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    res = CliRunner().invoke(
        mc_command, ["quick", "-n", "1", "-w", "1", "--set", "fleet.n_uuvs=6", "--no-progress"]
    )
    assert res.exit_code == 0, res.output
    files = list((tmp_path / "mc").glob("quick-*.jsonl"))
    assert len(files) == 1
    (rec,) = read_records(files[0])
    assert rec["n_uuvs"] == 6 and files[0].stem == f"quick-{rec['scenario_hash']}"
