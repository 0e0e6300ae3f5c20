"""Parameter sweeps: a scenario run over the cartesian product of value lists, with the
same seeds in every cell (common random numbers), into one table.

>>> from uuvnet.app.batch.sweep import plan_sweep, run_sweep
>>> plan = plan_sweep("quick", {"channel.sound_speed_m_s": [1400, 1500]}, runs=2)
>>> result = run_sweep(plan, "out/sound")  # doctest: +SKIP

The grid comes from arguments (the CLI's ``--set KEY=V1,V2``) and/or the ``[sweep]`` table
of the scenario file (``runs``, ``seed_start``, ``[sweep.grid]``), which the scenario
loader ignores. ``DIR/runs.jsonl`` gets one record per run (with its ``params``), so a
sweep run again skips the (cell, seed) pairs already there; ``DIR/results.parquet`` (and
``results.csv`` on request) has one row per (cell, seed): the swept parameters as columns
named by their dotted keys, then the scalar results (:mod:`uuvnet.app.batch.table`).
"""

from __future__ import annotations

import itertools
import json
import math
import time
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
from pydantic import BaseModel, ConfigDict, Field, ValidationError
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from uuvnet.app.batch.executors import MAX_WORKERS, Job, check_seeds, start_jobs
from uuvnet.app.batch.records import FileLock, _Appender, _Outcome, _read
from uuvnet.app.batch.table import record_row, rows_to_table
from uuvnet.app.errors import OVERRIDE_SOURCE, literal
from uuvnet.app.outputs import (
    LOCK_FILE,
    FolderLock,
    OutputError,
    atomic_output,
    writable_dir,
    write_text_atomic,
)
from uuvnet.app.scenarios import (
    MAX_FILE_BYTES,
    ScenarioError,
    _parse_value,
    _show_path,
    find_scenario,
    load_scenario_with_path,
)
from uuvnet.core.config import MAX_SEED, Scenario, config_hash

#: The most cells one sweep takes (each is a scenario loaded and checked before it runs).
MAX_CELLS = 10_000
#: The results of every run, one JSON object per line.
RUNS_FILE = "runs.jsonl"
#: One row per (cell, seed).
RESULTS_FILE = "results.parquet"
#: The plan: scenario, grid, seeds and cells.
PLAN_FILE = "sweep.json"


class SweepTable(BaseModel):
    """The ``[sweep]`` table of a scenario file."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    runs: int | None = Field(None, ge=1, le=1_000_000, description="seeds per cell")
    seed_start: int = Field(
        0, ge=0, le=MAX_SEED, description="run i of every cell uses seed_start + i"
    )
    grid: dict[str, list[Any]] = Field(default_factory=dict, description="dotted key -> values")


@dataclass(frozen=True)
class Cell:
    """One combination of swept values and the scenario it gives."""

    index: int
    params: dict[str, Any]
    scenario: Scenario

    @property
    def scenario_hash(self) -> str:
        return config_hash(self.scenario)

    def key(self, seed: int) -> tuple[str, str, int]:
        """What identifies one run of this cell in ``runs.jsonl`` (for resuming)."""
        return (self.scenario_hash, _canonical(self.params), int(seed))


@dataclass
class SweepPlan:
    """A validated sweep: every cell's scenario is loaded before anything runs."""

    source: Path
    grid: dict[str, list[Any]]
    seeds: list[int]
    cells: list[Cell]

    @property
    def params(self) -> list[str]:
        """The swept keys, in grid order (the parameter columns)."""
        return list(self.grid)

    @property
    def base_dir(self) -> Path:
        return self.source.parent

    def to_dict(self) -> dict[str, Any]:
        return {
            "scenario": self.cells[0].scenario.name if self.cells else None,
            "source": str(self.source),
            "params": self.params,
            "grid": self.grid,
            "seeds": self.seeds,
            "cells": [
                {"cell": c.index, "params": c.params, "scenario_hash": c.scenario_hash}
                for c in self.cells
            ],
        }


@dataclass
class SweepResult:
    """What :func:`run_sweep` did and where it wrote it."""

    plan: SweepPlan
    table: pa.Table
    out_dir: Path
    results_path: Path
    runs_path: Path
    csv_path: Path | None
    n_executed: int = 0
    n_skipped: int = 0
    lost: dict[tuple[int, int], str] = field(default_factory=dict)
    workers: int = 0
    wall_time_s: float = 0.0

    @property
    def complete(self) -> bool:
        """True when every (cell, seed) pair has a row."""
        return not self.lost and self.table.num_rows == len(self.plan.cells) * len(self.plan.seeds)


def _canonical(params: Mapping[str, Any]) -> str:
    return json.dumps(params, sort_keys=True, separators=(",", ":"))


def split_values(text: str) -> list[str]:
    """``"1400,1500,[1, 2]"`` -> ``["1400", "1500", "[1, 2]"]``: commas inside brackets,
    braces or quotes do not split."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid_options(items: Sequence[str]) -> dict[str, list[Any]]:
    """``["channel.sound_speed_m_s=1400,1500"]`` -> ``{"channel.sound_speed_m_s": [1400,
    1500]}`` (each value read as a TOML literal, else kept as a string)."""
    grid: dict[str, list[Any]] = {}
    given: dict[str, str] = {}
    for item in items:
        key, sep, values = item.partition("=")
        key = key.strip()
        parts = split_values(values)
        if not sep or not key or any(p == "" for p in parts):
            raise ScenarioError(
                f"{OVERRIDE_SOURCE} {item!r}: expected KEY=V1,V2,... with a dotted key, "
                "e.g. channel.sound_speed_m_s=1400,1500"
            )
        if key in given:
            raise ScenarioError(
                f"{OVERRIDE_SOURCE} {key}: given twice ({given[key]!r} and {item!r}); give "
                "all its values in one list"
            )
        given[key] = item
        grid[key] = [_parse_value(p) for p in parts]
    return grid


def read_sweep_table(path: str | Path) -> SweepTable | None:
    """The ``[sweep]`` table of a scenario file (``None`` when it has none)."""
    path = Path(path)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            return None  # not a scenario: the loader says so
        raw = tomllib.loads(path.read_text(encoding="utf-8")).get("sweep")
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, RecursionError):
        return None  # the scenario loader reports unreadable files
    if raw is None:
        return None
    if not isinstance(raw, dict):
        raise ScenarioError(f"{_show_path(path)}: sweep = {literal(raw)}: expected a table")
    try:
        return SweepTable.model_validate(raw)
    except ValidationError as e:
        err = e.errors()[0]
        loc = ".".join(str(p) for p in ("sweep", *err["loc"]))
        raise ScenarioError(f"{_show_path(path)}: {loc}: {err['msg']}") from None


def _first_line_after(msg: str, marker: str) -> str:
    line = msg.splitlines()[0] if msg else ""
    return line.split(marker, 1)[1] if marker in line else line


def _check_size(shown: str, grid: Mapping[str, list[Any]], n_runs: int, start: int) -> None:
    """At most :data:`MAX_CELLS` cells and :data:`~uuvnet.app.batch.executors.MAX_RUNS`
    runs, seeds in [0, 2^63 - 1]: one line naming the limit, before any work."""
    sizes = {k: len(v) for k, v in grid.items()}
    n_cells = math.prod(sizes.values())
    if n_cells > MAX_CELLS:
        axes = " x ".join(f"{n} {k}" for k, n in sizes.items())
        raise ScenarioError(
            f"{shown}: the grid has {n_cells:,} cells ({axes}): at most {MAX_CELLS:,} in one "
            "sweep; split it into several sweeps, each into its own --out"
        )
    try:
        check_seeds(
            n_cells * n_runs, start, start + n_runs - 1, f"{n_cells:,} cells x {n_runs:,} runs"
        )
    except ValueError as e:
        raise ScenarioError(f"{shown}: {e}") from None


def plan_sweep(
    scenario: str | Path,
    grid: Mapping[str, Sequence[Any]] | None = None,
    runs: int | None = None,
    seed_start: int | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> SweepPlan:
    """Resolve and validate a sweep; raises :class:`ScenarioError` (one line naming the
    key and the value) before anything runs.

    ``grid`` (dotted key -> values) is merged over the file's ``[sweep.grid]`` (a key given
    here replaces the file's list); ``runs`` and ``seed_start`` default to the file's.
    ``overrides`` are fixed for every cell.
    """
    path = find_scenario(scenario)
    table = read_sweep_table(path) or SweepTable()
    shown = _show_path(path)
    where = {k: f"{shown}: [sweep.grid]" for k in table.grid}
    full: dict[str, list[Any]] = {k: list(v) for k, v in table.grid.items()}
    for k, v in (grid or {}).items():
        full[k] = list(v)
        where[k] = f"{shown}: {OVERRIDE_SOURCE}"
    n_runs = runs if runs is not None else table.runs
    if n_runs is None or n_runs < 1:
        raise ScenarioError(
            f"{shown}: the number of runs per cell is missing or < 1: give --runs N "
            "or runs = N in the file's [sweep] table"
        )
    start = table.seed_start if seed_start is None else seed_start
    if start < 0:
        raise ScenarioError(f"seed_start = {start}: must be >= 0")
    _check_size(shown, full, n_runs, start)  # before any cell is listed or loaded
    fixed = dict(overrides or {})
    load_scenario_with_path(path, fixed)  # the base scenario itself must load
    for key, values in full.items():
        if not values:
            raise ScenarioError(f"{where[key]} {key}: needs at least one value")
        seen: dict[str, Any] = {}  # scenario hash -> the value that gave it
        for v in values:
            try:
                sc, _ = load_scenario_with_path(path, {**fixed, key: v})
            except ScenarioError as e:
                reason = _first_line_after(str(e), f"{key} = {literal(v)}: ")
                raise ScenarioError(
                    f"{where[key]} {key} = {literal(values)}: value {literal(v)}: {reason}"
                ) from None
            h = config_hash(sc)
            if h in seen:  # 1 and 1 (or 1 and 1.0): the same cell twice, every run twice
                if literal(seen[h]) == literal(v):
                    same = f"value {literal(v)} given twice"
                else:
                    same = f"values {literal(seen[h])} and {literal(v)} give the same scenario"
                raise ScenarioError(
                    f"{where[key]} {key} = {literal(values)}: {same}; give each value once"
                )
            seen[h] = v
    cells = []
    for i, combo in enumerate(itertools.product(*full.values())):
        params = dict(zip(full, combo, strict=True))
        try:
            sc, _ = load_scenario_with_path(path, {**fixed, **params})
        except ScenarioError as e:
            shown_params = ", ".join(f"{k} = {literal(v)}" for k, v in params.items())
            raise ScenarioError(f"sweep cell {shown_params}: {str(e).splitlines()[0]}") from None
        cells.append(Cell(i, params, sc))
    return SweepPlan(path, full, list(range(start, start + n_runs)), cells)


def _progress(console: Console, disable: bool) -> Progress:
    return Progress(
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("ok {task.fields[ok]}  raised {task.fields[raised]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=console,
        disable=disable,
    )


def run_sweep(
    plan: SweepPlan,
    out_dir: str | Path,
    workers: int = 2,
    scheduler: str | None = None,
    progress: bool = True,
    *,
    resume: bool = True,
    retry_errors: bool = False,
    csv: bool = False,
    cluster_options: Mapping[str, Any] | None = None,
    console: Console | None = None,
) -> SweepResult:
    """Run every (cell, seed) pair of ``plan`` not yet in ``out_dir/runs.jsonl`` on one
    pool (see :func:`~uuvnet.app.batch.executors.start_jobs`), then write the table."""
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers = {workers}: must be in [1, {MAX_WORKERS}]")
    out = writable_dir(out_dir, "sweep folder")
    # one sweep per folder at a time, and no mc on its runs.jsonl meanwhile
    with FolderLock(out / LOCK_FILE, "uuvnet sweep"), FileLock(out / RUNS_FILE):
        check_same_sweep(plan, out, resume)
        return _run_locked(
            plan, out, workers, scheduler, progress, resume, retry_errors, csv,
            cluster_options, console,
        )  # fmt: skip


def check_same_sweep(plan: SweepPlan, out: Path, resume: bool = True) -> None:
    """Refuse (:class:`SweepMismatch`, one line naming the difference) a plan that is not
    the folder's sweep or an extension of it (more values, more seeds): it would replace
    ``sweep.json`` and ``results.parquet`` and drop rows already computed. With
    ``resume=False`` the folder is started afresh, so any plan goes."""
    path = out / PLAN_FILE
    if not resume or not path.exists():
        return
    new_folder = f"give a new --out (e.g. {out}-2), or --no-resume to replace this sweep"
    try:
        old = json.loads(path.read_text(encoding="utf-8"))
        old_params = list(old["params"])
        old_cells = {_canonical(c["params"]): str(c["scenario_hash"]) for c in old["cells"]}
        old_seeds = {int(x) for x in old["seeds"]}
    except (OSError, ValueError, KeyError, TypeError):
        raise SweepMismatch(f"{path}: not a readable sweep plan; {new_folder}") from None
    if old_params != plan.params:
        raise SweepMismatch(
            f"{out} holds a sweep of {literal(old_params)}, not {literal(plan.params)}; "
            + new_folder
        )
    mine = {_canonical(c.params): c.scenario_hash for c in plan.cells}
    for key, h in old_cells.items():
        if key not in mine:
            raise SweepMismatch(
                f"{out} holds the cell {_shown(key)}, which this sweep drops; {new_folder}"
            )
        if mine[key] != h:
            raise SweepMismatch(
                f"{out}: cell {_shown(key)} has another scenario now (hash {h} there, "
                f"{mine[key]} here: the scenario or a fixed override changed); {new_folder}"
            )
    dropped = sorted(old_seeds - set(plan.seeds))
    if dropped:
        raise SweepMismatch(
            f"{out} holds seeds {min(old_seeds)}..{max(old_seeds)}; this sweep drops "
            f"{len(dropped)} of them (seed {dropped[0]}); {new_folder}"
        )


def _shown(canonical: str) -> str:
    return ", ".join(f"{k} = {literal(v)}" for k, v in json.loads(canonical).items())


class SweepMismatch(OutputError):
    """An output folder that holds another sweep."""


def _run_locked(
    plan: SweepPlan,
    out: Path,
    workers: int,
    scheduler: str | None,
    progress: bool,
    resume: bool,
    retry_errors: bool,
    csv: bool,
    cluster_options: Mapping[str, Any] | None,
    console: Console | None,
) -> SweepResult:
    """The sweep, while this process holds the folder's lock."""
    runs_path = out / RUNS_FILE
    if not resume and runs_path.exists():
        runs_path.open("w").close()  # emptied, not removed: the lock is on this file
    plan_text = json.dumps(plan.to_dict(), indent=1, default=str) + "\n"
    write_text_atomic(out / PLAN_FILE, plan_text, "sweep plan")
    done = set()
    if resume:
        for rec in _read(runs_path)[0]:
            if retry_errors and "error" in rec:
                continue
            done.add(_record_key(rec))
    pairs = [(c, s) for c in plan.cells for s in plan.seeds if c.key(s) not in done]
    n_skipped = len(plan.cells) * len(plan.seeds) - len(pairs)
    jobs: list[Job] = [(c.scenario, str(plan.base_dir), s) for c, s in pairs]
    console = console or Console(stderr=True)
    lost: dict[tuple[int, int], str] = {}
    executed = n_ok = n_raised = 0
    name = plan.cells[0].scenario.name
    desc = f"{name}: {len(plan.cells)} cells x {len(plan.seeds)} seeds"
    if n_skipped:
        desc += f" ({n_skipped} already done)"
    t0 = time.perf_counter()
    with ExitStack() as stack:
        outcomes: Iterator[_Outcome]
        outcomes, n_used = start_jobs(jobs, workers, scheduler, stack, cluster_options)
        writer = _Appender(runs_path, "sweep runs file")
        stack.callback(writer.close)
        stack.callback(getattr(outcomes, "close", lambda: None))
        with _progress(console, not progress) as bar:
            task = bar.add_task(desc, total=len(jobs), ok=0, raised=0)
            for i, rec, why in outcomes:
                cell, seed = pairs[i]
                if rec is None:
                    lost[(cell.index, seed)] = why or "did not complete"
                else:
                    rec["params"] = cell.params
                    rec["cell"] = cell.index
                    writer.write(rec)
                    executed += 1
                    n_ok += rec.get("success") is True
                    n_raised += "error" in rec
                bar.update(task, advance=1, ok=n_ok, raised=n_raised)
    wall = time.perf_counter() - t0
    table = sweep_table(plan, runs_path)
    results_path = out / RESULTS_FILE
    with atomic_output(results_path, "sweep table") as tmp:
        pq.write_table(table, tmp)
    csv_path = None
    if csv:
        csv_path = out / "results.csv"
        with atomic_output(csv_path, "sweep table") as tmp:
            pacsv.write_csv(table, tmp)
    return SweepResult(
        plan, table, out, results_path, runs_path, csv_path,
        executed, n_skipped, lost, n_used, wall,
    )  # fmt: skip


def _record_key(rec: Mapping[str, Any]) -> tuple[str, str, int]:
    return (str(rec.get("scenario_hash")), _canonical(rec.get("params") or {}), int(rec["seed"]))


def sweep_table(plan: SweepPlan, runs_path: str | Path) -> pa.Table:
    """One row per (cell, seed) of ``plan`` found in ``runs_path`` (its last record),
    ordered by cell then seed."""
    latest = {_record_key(r): r for r in _read(Path(runs_path))[0]}
    rows = []
    for c in plan.cells:
        for s in plan.seeds:
            rec = latest.get(c.key(s))
            if rec is not None:
                rows.append({**record_row(rec, c.params), "cell": c.index})
    return rows_to_table(rows, plan.params)
