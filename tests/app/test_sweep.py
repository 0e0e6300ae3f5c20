"""Parameter sweeps (uuvnet.app.batch.sweep): common seeds, resume, the parquet table,
errors before any run, the [sweep] table of a study file; the batch summary's counts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import uuvnet
from uuvnet.app.batch import read_records, run_batch, summarise
from uuvnet.app.batch.sweep import (
    parse_grid_options,
    plan_sweep,
    run_sweep,
    split_values,
)
from uuvnet.app.batch.table import table_params
from uuvnet.app.cli.main import main
from uuvnet.app.scenarios import BUILTIN_DIR, ScenarioError, load_scenario

GRID = {"fleet.n_uuvs": [6, 8], "channel.sound_speed_m_s": [1400.0, 1500.0]}
FAULTS = '[{time_s = 8.0, kind = "dead", count = 2}]'


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A 2 x 2 sweep of `quick`, 2 seeds, in this process."""
    out = tmp_path_factory.mktemp("sweep")
    plan = plan_sweep("quick", GRID, runs=2)
    return run_sweep(plan, out, workers=1, progress=False, csv=True)


def _rows(path: Path) -> list[dict[str, Any]]:
    return pq.read_table(path).to_pylist()


def test_cells_share_seeds_and_rows_are_the_runs(swept) -> None:
    rows = _rows(swept.results_path)
    assert len(rows) == 4 * 2
    seeds_of: dict[tuple, list[int]] = {}
    for r in rows:
        key = (r["fleet.n_uuvs"], r["channel.sound_speed_m_s"])
        seeds_of.setdefault(key, []).append(r["seed"])
    assert sorted(seeds_of) == [(6, 1400.0), (6, 1500.0), (8, 1400.0), (8, 1500.0)]
    assert all(sorted(s) == [0, 1] for s in seeds_of.values())  # the same seeds everywhere
    # a row is the run of its cell's scenario with its seed (an independent uuvnet.run)
    r = next(r for r in rows if r["fleet.n_uuvs"] == 8 and r["seed"] == 1)
    ref = uuvnet.run(
        "quick",
        seed=1,
        overrides={"fleet.n_uuvs": 8, "channel.sound_speed_m_s": r["channel.sound_speed_m_s"]},
        record_trajectory=False,
    ).summary
    assert r["n_uuvs"] == 8 == ref["n_uuvs"]
    assert r["rendezvous_time_s"] == pytest.approx(ref["rendezvous_time_s"])
    assert r["messages_sent"] == sum(ref["messages_sent"].values())
    assert r["messages_sent_encounter"] == ref["messages_sent"]["encounter"]
    # common random numbers: with the same fleet size, the cells deploy the same world
    # (the speed of sound does not touch the deployment) so their first tree is the same
    d = {(r["fleet.n_uuvs"], r["channel.sound_speed_m_s"], r["seed"]): r for r in rows}
    for n in (6, 8):
        for s in (0, 1):
            assert d[(n, 1400.0, s)]["tree_depth"] == d[(n, 1500.0, s)]["tree_depth"]


def test_parquet_has_the_parameter_columns_and_the_results(swept) -> None:
    table = pq.read_table(swept.results_path)
    assert table.column_names[:2] == list(GRID)
    assert table_params(table) == list(GRID)
    for col in ("success", "rendezvous_time_s", "tree_depth", "rebuilds", "power_raises",
                "theorem1_violations", "n_healthy", "n_arrived", "messages_sent",
                "messages_received", "messages_collided", "obstacle_contacts",
                "wall_time_s", "seed", "scenario_hash", "cell"):  # fmt: skip
        assert col in table.column_names, col
    assert str(table.schema.field("success").type) == "bool"
    assert str(table.schema.field("fleet.n_uuvs").type) == "int64"
    pairs = {(r["cell"], r["seed"]) for r in table.to_pylist()}
    assert len(pairs) == table.num_rows  # one row per (cell, seed)
    csv = pacsv.read_csv(swept.csv_path)
    assert csv.num_rows == table.num_rows and csv.column_names == table.column_names
    plan = json.loads((swept.out_dir / "sweep.json").read_text())
    assert plan["params"] == list(GRID) and plan["seeds"] == [0, 1] and len(plan["cells"]) == 4
    assert len(read_records(swept.runs_path)) == 8
    assert all(r["params"] for r in read_records(swept.runs_path))


def test_resume_skips_finished_pairs(tmp_path) -> None:
    grid = {"fleet.n_uuvs": [6], "channel.sound_speed_m_s": [1400.0, 1500.0]}
    first = run_sweep(plan_sweep("quick", grid, runs=2), tmp_path, workers=1, progress=False)
    assert (first.n_executed, first.n_skipped) == (4, 0)
    before = {(r["cell"], r["seed"]): r["wall_time_s"] for r in read_records(first.runs_path)}
    # one more seed and one more cell: only the 1 + 3 new pairs run
    grid2 = {**grid, "channel.sound_speed_m_s": [1400.0, 1500.0, 1550.0]}
    second = run_sweep(plan_sweep("quick", grid2, runs=3), tmp_path, workers=2, progress=False)
    assert (second.n_executed, second.n_skipped) == (5, 4)
    assert second.table.num_rows == 9 and second.complete
    records = read_records(second.runs_path)
    assert len(records) == 9
    old = [r for r in records if r["params"]["channel.sound_speed_m_s"] != 1550.0]
    old = [r for r in old if (r["cell"], r["seed"]) in before]
    assert {(r["cell"], r["seed"]): r["wall_time_s"] for r in old} == before  # untouched
    # negative control: without resume every pair runs again
    third = run_sweep(
        plan_sweep("quick", grid, runs=2), tmp_path, workers=1, progress=False, resume=False
    )
    assert (third.n_executed, third.n_skipped) == (4, 0)
    assert len(read_records(third.runs_path)) == 4


def test_pool_gives_the_in_process_results(swept, tmp_path) -> None:
    pooled = run_sweep(plan_sweep("quick", GRID, runs=2), tmp_path, workers=2, progress=False)
    drop = {"wall_time_s"}
    a = [{k: v for k, v in r.items() if k not in drop} for r in swept.table.to_pylist()]
    b = [{k: v for k, v in r.items() if k not in drop} for r in pooled.table.to_pylist()]
    assert a == b


def test_a_bad_value_is_one_line_before_any_run(tmp_path) -> None:
    out = tmp_path / "bad"
    res = CliRunner().invoke(
        main,
        ["sweep", "quick", "--set", "fleet.n_uuvs=6,1", "--runs", "2", "--out", str(out)],
    )
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert "fleet.n_uuvs" in lines[0] and "value 1" in lines[0] and ">= 2" in lines[0]
    assert "quick.toml" in lines[0]
    assert not out.exists()  # nothing ran, nothing written
    # a cell that only fails as a combination is caught before running too
    with pytest.raises(ScenarioError, match="radius_max_m"):
        plan_sweep("quick", {"obstacles.radius_min_m": [3.0, 9.0]}, runs=1)
    with pytest.raises(ScenarioError, match="unknown key"):
        plan_sweep("quick", {"channel.sound_sped": [1]}, runs=1)
    with pytest.raises(ScenarioError, match="runs"):
        plan_sweep("quick", GRID)  # no runs anywhere


def _study(tmp_path: Path, sweep_table: str) -> Path:
    p = tmp_path / "study.toml"
    p.write_text(
        f'extends = "{(BUILTIN_DIR / "quick.toml").as_posix()}"\nname = "study"\n\n'
        f"[fleet]\nn_uuvs = 6\n\n{sweep_table}"
    )
    return p


def test_study_file_sweep_table(tmp_path) -> None:
    p = _study(
        tmp_path,
        "[sweep]\nruns = 2\nseed_start = 5\n\n"
        '[sweep.grid]\n"channel.sound_speed_m_s" = [1400, 1500]\n',
    )
    sc = load_scenario(p)  # the [sweep] table does not break loading it as a scenario
    assert sc.name == "study" and sc.fleet.n_uuvs == 6
    plan = plan_sweep(p)
    assert plan.params == ["channel.sound_speed_m_s"] and plan.seeds == [5, 6]
    assert len(plan.cells) == 2
    # the command line adds an axis and replaces the number of runs
    plan = plan_sweep(p, {"fleet.n_uuvs": [6, 7]}, runs=1)
    assert len(plan.cells) == 4 and plan.seeds == [5]
    res = CliRunner().invoke(
        main, ["sweep", str(p), "--out", str(tmp_path / "o"), "--no-progress", "--runs", "1"]
    )
    assert res.exit_code == 0, res.output
    assert pq.read_table(tmp_path / "o" / "results.parquet").num_rows == 2
    bad = _study(tmp_path, "[sweep]\nrunz = 2\n")
    with pytest.raises(ScenarioError, match=r"study.toml: sweep.runz"):
        plan_sweep(bad)
    bad = _study(tmp_path, '[sweep.grid]\n"fleet.n_uuvs" = [1]\n')
    with pytest.raises(ScenarioError, match=r"\[sweep.grid\] fleet.n_uuvs"):
        plan_sweep(bad, runs=1)


def test_value_lists_split_at_top_level_commas() -> None:
    assert split_values("1400,1500, 1550") == ["1400", "1500", "1550"]
    assert split_values('[1, 2],{a = 1, b = 2},"x,y"') == ["[1, 2]", "{a = 1, b = 2}", '"x,y"']
    grid = parse_grid_options(
        ["workspace.size_m=[60, 60, 60],[80, 80, 80]", "fleet.deployment=walk,ball"]
    )
    assert grid == {
        "workspace.size_m": [[60, 60, 60], [80, 80, 80]],
        "fleet.deployment": ["walk", "ball"],
    }
    with pytest.raises(ScenarioError, match="KEY=V1,V2"):
        parse_grid_options(["fleet.n_uuvs"])


def test_batch_summary_counts_theorem1_arrivals_rebuilds(tmp_path) -> None:
    out = tmp_path / "f.jsonl"
    s = run_batch(
        "quick", [0, 1, 2], out, workers=1, progress=False, overrides={"faults.schedule": FAULTS}
    )
    recs = read_records(out)
    assert s.n_theorem1_runs == sum(r["theorem1_violations"] > 0 for r in recs)
    assert s.theorem1_violations.mean == pytest.approx(
        sum(r["theorem1_violations"] for r in recs) / 3
    )
    assert s.arrived_total == sum(r["n_arrived"] for r in recs)
    assert s.healthy_total == sum(r["n_healthy"] for r in recs) == 3 * (12 - 2)
    assert s.rebuilds.max == max(r["rebuilds"] for r in recs) and s.rebuilds.max >= 1
    assert s.power_raises.n == 3
    d = summarise(out).to_dict()
    assert d["arrived_fraction"] == pytest.approx(s.arrived_total / s.healthy_total)
    text = str(s.to_rich().renderables[0].columns[0]._cells)
    assert "Theorem 1" in text and "healthy UUVs arrived" in text


def test_the_shipped_study_plans() -> None:
    study = BUILTIN_DIR / "studies" / "sound-speed.toml"
    plan = plan_sweep(study)
    assert plan.params == ["channel.sound_speed_m_s"] and plan.seeds == list(range(30))
    assert [c.scenario.channel.sound_speed_m_s for c in plan.cells] == [1400.0, 1500.0, 1550.0]
    assert all(c.scenario.fleet.n_uuvs == 50 for c in plan.cells)  # the paper's fleet
    assert len({c.scenario_hash for c in plan.cells}) == 3


# --------------------------------------------------------------------------- as safe as mc


@pytest.mark.parametrize(
    ("sets", "expect"),
    [
        (["fleet.n_uuvs=6,6"], "fleet.n_uuvs = [6, 6]: value 6 given twice"),
        (["channel.sound_speed_m_s=1500,1500.0"], "values 1500 and 1500.0 give the same"),
        (["channel.sound_speed_m_s=1400,1500,1400"], "value 1400 given twice"),
        (["fleet.n_uuvs=6", "fleet.n_uuvs=8"], "--set fleet.n_uuvs: given twice"),
        (["run.seed=1,2"], "give the same scenario"),  # every cell would be one cell
    ],
)
def test_duplicates_are_refused_before_any_run(tmp_path: Path, sets, expect) -> None:
    args = ["sweep", "quick", "--runs", "1", "--no-progress", "--out", str(tmp_path / "o")]
    for s in sets:
        args += ["--set", s]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], res.output
    assert not (tmp_path / "o").exists()


def test_distinct_values_and_keys_are_accepted() -> None:
    """Negative control of the duplicate checks."""
    grid = parse_grid_options(["fleet.n_uuvs=6,8", "channel.sound_speed_m_s=1400,1500.5"])
    assert len(plan_sweep("quick", grid, runs=1).cells) == 4


def _sweep_args(out: Path, *sets: str, runs: int = 1) -> list[str]:
    args = ["sweep", "quick", "--runs", str(runs), "-w", "1", "--no-progress", "--out", str(out)]
    for s in sets:
        args += ["--set", s]
    return args


@pytest.mark.parametrize(
    ("sets", "runs", "expect"),
    [
        (["channel.sound_speed_m_s=1400,1500"], 2, "holds a sweep of"),
        (["fleet.n_uuvs=6,10"], 2, "holds the cell fleet.n_uuvs = 8, which this sweep drops"),
        (["fleet.n_uuvs=6,8"], 1, "this sweep drops 1 of them (seed 1)"),
        (["fleet.n_uuvs=6,8", "motion.s_max_m_s=2"], 2, "holds a sweep of"),
    ],
)
def test_another_sweep_in_the_same_folder_is_refused(tmp_path: Path, sets, runs, expect) -> None:
    """A second sweep with another grid (or fewer seeds) into a folder: exit 2, one line
    naming the difference and a new folder; sweep.json and results.parquet untouched."""
    out = tmp_path / "s"
    first = CliRunner().invoke(main, _sweep_args(out, "fleet.n_uuvs=6,8", runs=2))
    assert first.exit_code == 0, first.output
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    res = CliRunner().invoke(main, _sweep_args(out, *sets, runs=runs))
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and expect in lines[0], res.output
    assert f"give a new --out (e.g. {out}-2)" in lines[0]
    assert {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()} == before
    # negative controls: the same sweep again resumes, one that extends it runs the rest
    again = CliRunner().invoke(main, _sweep_args(out, "fleet.n_uuvs=6,8", runs=2))
    assert again.exit_code == 0 and "0 run now, 4 already done" in again.output, again.output
    more = CliRunner().invoke(main, _sweep_args(out, "fleet.n_uuvs=6,8,10", runs=2))
    assert more.exit_code == 0 and "2 run now, 4 already done" in more.output, more.output


def test_a_locked_sweep_folder_is_refused(tmp_path: Path) -> None:
    from uuvnet.app.outputs import LOCK_FILE, FolderLock

    out = tmp_path / "s"
    out.mkdir()
    with FolderLock(out / LOCK_FILE, "uuvnet sweep"):  # another sweep is writing there
        res = CliRunner().invoke(main, _sweep_args(out, "fleet.n_uuvs=6"))
    assert res.exit_code == 2, res.output
    assert res.output.strip().splitlines() == [
        f"uuvnet: {out / LOCK_FILE}: another uuvnet sweep is writing here (it holds this "
        "lock); wait for it to end, or give another --out"
    ]
    assert not (out / "runs.jsonl").exists()
    res = CliRunner().invoke(main, _sweep_args(out, "fleet.n_uuvs=6"))  # released: runs
    assert res.exit_code == 0, res.output


def test_two_sweeps_at_once_into_one_folder_run_each_pair_once(tmp_path: Path) -> None:
    """Two real ``uuvnet sweep`` processes into one --out: the second (started while the
    first runs) exits 2 naming the lock; every (cell, seed) is in runs.jsonl once."""
    import subprocess
    import sys
    import time

    exe = str(Path(sys.executable).with_name("uuvnet"))
    out = tmp_path / "s"
    args = _sweep_args(out, "fleet.n_uuvs=6,8", runs=10)
    first = subprocess.Popen([exe, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60  # wait for its first run (it holds the lock)
        while not ((out / "runs.jsonl").exists() and (out / "runs.jsonl").stat().st_size):
            assert first.poll() is None and time.monotonic() < deadline, "no first run"
            time.sleep(0.05)
        second = subprocess.run([exe, *args], capture_output=True, text=True, timeout=60)
        assert first.poll() is None, "the first sweep ended before the check: too fast"
        assert second.returncode == 2, second.stderr
        assert second.stderr.strip().splitlines() == [
            f"uuvnet: {out / '.uuvnet.lock'}: another uuvnet sweep is writing here (it holds "
            "this lock); wait for it to end, or give another --out"
        ]
        assert first.wait(timeout=120) == 0
    finally:
        if first.poll() is None:
            first.kill()
    keys = [(r["cell"], r["seed"]) for r in read_records(out / "runs.jsonl")]
    assert sorted(keys) == [(c, s) for c in range(2) for s in range(10)]  # each once


def test_a_sweep_and_an_mc_never_share_a_runs_file(tmp_path: Path) -> None:
    """A sweep holds its runs.jsonl's file lock (the one ``mc`` takes): with the lock held
    (planted: another writer), a sweep into the folder and an ``mc -o OUT/runs.jsonl``
    are refused in one line; released, both run (the control)."""
    from uuvnet.app.batch.records import FileLock

    out = tmp_path / "s"
    runs = out / "runs.jsonl"
    out.mkdir()
    mc = ["mc", "quick", "-n", "1", "-w", "1", "--no-progress", "-o", str(runs)]
    with FileLock(runs):
        for args in (_sweep_args(out, "fleet.n_uuvs=6"), mc):
            res = CliRunner().invoke(main, args)
            assert res.exit_code == 2, res.output
            assert "another uuvnet mc or sweep is writing here" in res.output
            assert len(res.output.strip().splitlines()) == 1 and runs.read_text() == ""
    res = CliRunner().invoke(main, _sweep_args(out, "fleet.n_uuvs=6"))
    assert res.exit_code == 0 and len(read_records(runs)) == 1, res.output
