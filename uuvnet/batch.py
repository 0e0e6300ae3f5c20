"""Monte Carlo batches: many seeds of one scenario, one JSON line per run.

>>> from uuvnet.batch import run_batch
>>> summary = run_batch("quick", range(20), "quick.jsonl", workers=2)  # doctest: +SKIP
>>> summary.success_rate, summary.rendezvous_time_s.median  # doctest: +SKIP

Runs execute locally in a :class:`~concurrent.futures.ProcessPoolExecutor` (``workers=1``
runs them in this process), on a dask ``LocalCluster`` (``scheduler="local-dask"``) or on a
running dask cluster (``scheduler="tcp://host:8786"``). Every finished run is appended to
the JSONL file at once (one :meth:`~uuvnet.results.RunResult.to_dict` object per line,
flushed), so an interrupted batch keeps every finished run, and running the same batch
again skips the seeds already in the file for the same ``scenario_hash``. A run that
raises becomes a line with ``success: false``, ``error`` and ``seed``; the batch goes on.
See ``docs/batch.md``.
"""

from __future__ import annotations

import json
import logging
import math
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import click
import numpy as np
from rich.console import Console, Group
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from uuvnet import __version__
from uuvnet.config import Scenario, config_hash
from uuvnet.scenario import ScenarioError, load_scenario_with_path, parse_set_options
from uuvnet.simulation import Simulation

__all__ = [
    "BatchSummary",
    "Stats",
    "failure_record",
    "mc_command",
    "read_records",
    "run_batch",
    "run_one",
    "summarise",
]

#: ``scheduler`` values that start a dask LocalCluster for the batch.
LOCAL_DASK = ("local-dask", "local")
#: Lines of the traceback kept in a failure record.
TRACEBACK_LINES = 12
#: How long to try to reach a dask scheduler given by address.
DASK_CONNECT_TIMEOUT = "20s"

# (seed, record or None, why the run did not complete or None)
_Outcome = tuple[int, dict[str, Any] | None, str | None]


# --------------------------------------------------------------------------- one run


def failure_record(
    scenario: Scenario, seed: int, error: BaseException, wall_time_s: float = 0.0
) -> dict[str, Any]:
    """The JSONL record of a run that raised: ``success: false`` with ``error``."""
    tb = traceback.format_exception(type(error), error, error.__traceback__)
    return {
        "success": False,
        "rendezvous_time_s": None,
        "error": str(error) or type(error).__name__,
        "error_type": type(error).__name__,
        "traceback": "".join(tb[-TRACEBACK_LINES:]),
        "n_uuvs": scenario.fleet.n_uuvs,
        "seed": int(seed),
        "scenario": scenario.name,
        "scenario_hash": config_hash(scenario),
        "version": __version__,
        "wall_time_s": wall_time_s,
    }


def run_one(scenario: Scenario, seed: int, base_dir: str | Path | None = None) -> dict[str, Any]:
    """Run ``scenario`` once with ``seed`` (no trajectory) and return its JSONL record.

    This is the function the workers execute. An exception of the run becomes a
    :func:`failure_record`, so only infrastructure problems (a killed worker) escape.
    """
    t0 = time.perf_counter()
    try:
        sim = Simulation(scenario, seed, base_dir=base_dir, record_trajectory=False)
        return sim.run().to_dict()
    except Exception as e:
        return failure_record(scenario, seed, e, time.perf_counter() - t0)


# --------------------------------------------------------------------------- the file


def _read(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The records of a JSONL file and the number of unreadable lines (a line torn by a
    crash in the middle of a write, for instance)."""
    records: list[dict[str, Any]] = []
    bad = 0
    if not path.exists():
        return records, bad
    with path.open(encoding="utf-8") as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError:
                bad += 1
                continue
            if isinstance(rec, dict) and "seed" in rec:
                records.append(rec)
            else:
                bad += 1
    return records, bad


def read_records(path: str | Path) -> list[dict[str, Any]]:
    """Every complete record of a batch file, in file (completion) order."""
    return _read(Path(path))[0]


def _latest(records: Iterable[dict[str, Any]]) -> dict[tuple[Any, int], dict[str, Any]]:
    """The last record per ``(scenario_hash, seed)`` (a retried run replaces the first)."""
    out: dict[tuple[Any, int], dict[str, Any]] = {}
    for rec in records:
        out[(rec.get("scenario_hash"), int(rec["seed"]))] = rec
    return out


class _Appender:
    """Appends one JSON object per line, flushed and fsynced after every record."""

    def __init__(self, path: Path) -> None:
        torn = path.exists() and path.stat().st_size > 0 and not _ends_with_newline(path)
        self.f = path.open("a", encoding="utf-8")
        if torn:  # a crash cut the last line: start ours on a fresh line
            self.f.write("\n")

    def write(self, record: dict[str, Any]) -> None:
        self.f.write(json.dumps(record, separators=(",", ":")) + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


def _ends_with_newline(path: Path) -> bool:
    with path.open("rb") as f:
        f.seek(-1, os.SEEK_END)
        return f.read(1) == b"\n"


# --------------------------------------------------------------------------- summary


@dataclass(frozen=True)
class Stats:
    """Order statistics of one quantity over runs (``None`` when there are no values)."""

    n: int
    mean: float | None = None
    median: float | None = None
    p10: float | None = None
    p90: float | None = None
    min: float | None = None
    max: float | None = None

    @classmethod
    def of(cls, values: Iterable[float | None]) -> Stats:
        """Stats of the finite values (``None`` and non-finite values are left out)."""
        v = np.asarray([float(x) for x in values if x is not None and math.isfinite(x)])
        if v.size == 0:
            return cls(0)
        p10, median, p90 = np.percentile(v, [10, 50, 90])
        return cls(
            int(v.size),
            float(v.mean()),
            float(median),
            float(p10),
            float(p90),
            float(v.min()),
            float(v.max()),
        )

    def to_dict(self) -> dict[str, Any]:
        return {k: getattr(self, k) for k in ("n", "mean", "median", "p10", "p90", "min", "max")}


@dataclass
class BatchSummary:
    """What a batch (or a batch file) amounts to.

    ``n_runs`` counts the recorded runs summarised: ``n_success`` reached rendezvous,
    ``n_errors`` raised (records with ``error``), the rest timed out. ``n_executed``,
    ``n_skipped`` (already in the file: resumed) and ``n_lost`` (did not complete: a worker
    died or the batch was interrupted) describe one :func:`run_batch` call, like
    ``wall_time_s`` and ``runs_per_s``; they are 0 / ``None`` for :func:`summarise`.
    """

    path: Path
    scenario: str
    scenario_hash: str | None
    n_runs: int
    n_success: int
    n_errors: int
    rendezvous_time_s: Stats
    tree_depth: Stats
    messages_sent: Stats
    messages_delivered: Stats
    run_wall_time_s: Stats
    sim_time_s: Stats
    errors: dict[str, int] = field(default_factory=dict)
    n_requested: int = 0
    n_executed: int = 0
    n_skipped: int = 0
    n_lost: int = 0
    lost: dict[int, str] = field(default_factory=dict)
    wall_time_s: float | None = None
    workers: int | None = None
    scheduler: str | None = None
    n_unreadable_lines: int = 0

    @property
    def success_rate(self) -> float | None:
        """Fraction of recorded runs that reached rendezvous (``None`` with no runs)."""
        return self.n_success / self.n_runs if self.n_runs else None

    @property
    def n_timeouts(self) -> int:
        """Runs that ended at ``t_max`` without rendezvous (and did not raise)."""
        return self.n_runs - self.n_success - self.n_errors

    @property
    def runs_per_s(self) -> float | None:
        """Runs executed per wall-clock second in this call (``None`` for a re-read file)."""
        if not self.wall_time_s or not self.n_executed:
            return None
        return self.n_executed / self.wall_time_s

    @property
    def complete(self) -> bool:
        """True when every requested run is in the file."""
        return self.n_lost == 0

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON types (stats as dicts, the path as a string)."""
        out: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if isinstance(v, Stats):
                out[k] = v.to_dict()
            elif isinstance(v, Path):
                out[k] = str(v)
            elif k == "lost":
                out[k] = {str(s): m for s, m in v.items()}
            else:
                out[k] = v
        out["success_rate"] = self.success_rate
        out["n_timeouts"] = self.n_timeouts
        out["runs_per_s"] = self.runs_per_s
        return out

    def to_rich(self) -> Group:
        """The summary as rich tables (counts, then statistics per quantity)."""
        counts = Table(title=f"Batch: {self.scenario}", show_header=False)
        counts.add_column("quantity", style="bold")
        counts.add_column("value", justify="right")
        rate = self.success_rate
        rows = [
            ("scenario hash", self.scenario_hash or "-"),
            ("runs recorded", str(self.n_runs)),
            ("rendezvous", str(self.n_success)),
            ("success rate", "-" if rate is None else f"{100 * rate:.1f} %"),
            ("timed out", str(self.n_timeouts)),
            ("raised", str(self.n_errors)),
        ]
        if self.n_requested:
            rows += [
                ("requested", str(self.n_requested)),
                ("executed now", str(self.n_executed)),
                ("skipped (in file)", str(self.n_skipped)),
            ]
            if self.n_lost:
                rows.append(("did not complete", str(self.n_lost)))
        if self.wall_time_s is not None:
            rows.append(("batch wall time", f"{self.wall_time_s:.2f} s"))
            rps = self.runs_per_s
            rows.append(("runs per second", "-" if rps is None else f"{rps:.3g}"))
            where = self.scheduler or "local processes"
            plural = "" if self.workers == 1 else "s"
            rows.append(("executed on", f"{where}, {self.workers} worker{plural}"))
        if self.n_unreadable_lines:
            rows.append(("unreadable lines", str(self.n_unreadable_lines)))
        for k, v in rows:
            counts.add_row(k, v)

        stats = Table(title="Per run")
        stats.add_column("quantity", style="bold")
        for col in ("n", "median", "mean", "p10", "p90", "min", "max"):
            stats.add_column(col, justify="right")
        for name, s, fmt in (
            ("rendezvous time (s)", self.rendezvous_time_s, "{:.1f}"),
            ("tree depth", self.tree_depth, "{:.3g}"),
            ("messages sent", self.messages_sent, "{:.0f}"),
            ("messages delivered", self.messages_delivered, "{:.0f}"),
            ("simulated time (s)", self.sim_time_s, "{:.1f}"),
            ("run wall time (s)", self.run_wall_time_s, "{:.2f}"),
        ):
            vals = [s.median, s.mean, s.p10, s.p90, s.min, s.max]
            stats.add_row(name, str(s.n), *("-" if v is None else fmt.format(v) for v in vals))
        parts: list[Any] = [counts, stats]
        if self.errors:
            err = Table(title="Errors")
            err.add_column("runs", justify="right")
            err.add_column("error", overflow="fold")
            for msg, n in sorted(self.errors.items(), key=lambda kv: -kv[1])[:10]:
                err.add_row(str(n), msg)
            parts.append(err)
        return Group(*parts)


def _messages(rec: dict[str, Any], key: str) -> float | None:
    by_kind = rec.get(key)
    return float(sum(by_kind.values())) if isinstance(by_kind, dict) else None


def _summary_of(
    path: Path,
    records: list[dict[str, Any]],
    scenario_hash: str | None,
    bad: int,
) -> BatchSummary:
    names = sorted({str(r.get("scenario")) for r in records})
    hashes = sorted({str(r.get("scenario_hash")) for r in records})
    if len(hashes) > 1 and scenario_hash is None:
        scenario = f"{', '.join(names)} ({len(hashes)} configurations)"
    else:
        scenario = names[0] if len(names) == 1 else ", ".join(names) or "-"
    errors: dict[str, int] = {}
    for r in records:
        if "error" in r:
            msg = f"{r.get('error_type', 'Error')}: {r['error']}".splitlines()[0]
            errors[msg] = errors.get(msg, 0) + 1
    ok = [r for r in records if r.get("success") is True]
    return BatchSummary(
        path=path,
        scenario=scenario,
        scenario_hash=scenario_hash or (hashes[0] if len(hashes) == 1 else None),
        n_runs=len(records),
        n_success=len(ok),
        n_errors=sum(errors.values()),
        rendezvous_time_s=Stats.of(r.get("rendezvous_time_s") for r in ok),
        tree_depth=Stats.of(r.get("tree_depth") for r in records),
        messages_sent=Stats.of(_messages(r, "messages_sent") for r in records),
        messages_delivered=Stats.of(_messages(r, "messages_delivered") for r in records),
        run_wall_time_s=Stats.of(r.get("wall_time_s") for r in records if "error" not in r),
        sim_time_s=Stats.of(r.get("sim_time_s") for r in records),
        errors=errors,
        n_unreadable_lines=bad,
    )


def summarise(
    jsonl_path: str | Path,
    scenario_hash: str | None = None,
    seeds: Iterable[int] | None = None,
) -> BatchSummary:
    """Summarise a batch file: every run in it, or those of one ``scenario_hash`` and/or
    ``seeds``. A seed recorded twice (a retried run) counts once, by its last record."""
    path = Path(jsonl_path)
    records, bad = _read(path)
    latest = _latest(records)
    wanted = None if seeds is None else {int(s) for s in seeds}
    chosen = [
        r
        for (h, s), r in sorted(latest.items(), key=lambda kv: (str(kv[0][0]), kv[0][1]))
        if (scenario_hash is None or h == scenario_hash) and (wanted is None or s in wanted)
    ]
    return _summary_of(path, chosen, scenario_hash, bad)


# --------------------------------------------------------------------------- executors


def _ignore_sigint() -> None:
    """Worker initialiser: Ctrl-C is the parent's business (it stops the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """Ignore SIGINT while processes are started (they inherit the disposition)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def _mp_context() -> multiprocessing.context.BaseContext:
    """How worker processes start: ``fork`` on Linux when this process runs no other
    thread (fast, and scripts need no ``if __name__ == "__main__"`` guard), else
    ``forkserver`` with this module preloaded (safe with threads), else ``spawn``."""
    methods = multiprocessing.get_all_start_methods()
    if sys.platform.startswith("linux") and threading.active_count() == 1 and "fork" in methods:
        return multiprocessing.get_context("fork")
    if sys.platform != "win32" and "forkserver" in methods:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload([__name__])
        return ctx
    return multiprocessing.get_context("spawn")


def _iter_inprocess(scenario: Scenario, base_dir: str, seeds: list[int]) -> Iterator[_Outcome]:
    for s in seeds:
        yield s, run_one(scenario, s, base_dir), None


def _start_pool(
    scenario: Scenario, base_dir: str, seeds: list[int], workers: int, stack: ExitStack
) -> Iterator[_Outcome]:
    """Start the worker processes and queue every run now (before the progress thread
    exists); ``stack`` stops them: at once on an exception (Ctrl-C), else when done."""
    ex = ProcessPoolExecutor(
        max_workers=workers, mp_context=_mp_context(), initializer=_ignore_sigint
    )

    def stop(exc_type: type[BaseException] | None, *_: object) -> bool:
        if exc_type is not None:
            for p in list((getattr(ex, "_processes", None) or {}).values()):
                p.terminate()
            ex.shutdown(wait=True, cancel_futures=True)
        else:
            ex.shutdown(wait=True)
        return False

    stack.push(stop)
    futures = {ex.submit(run_one, scenario, s, base_dir): s for s in seeds}
    return _iter_futures(futures)


def _iter_futures(futures: dict[Future[dict[str, Any]], int]) -> Iterator[_Outcome]:
    for fut in as_completed(futures):
        seed = futures[fut]
        try:
            rec = fut.result()
        except Exception as e:  # BrokenProcessPool: a worker died (killed, OOM, ...)
            yield seed, None, f"{type(e).__name__}: {e}"
        else:
            yield seed, rec, None


def _dask_client(
    scheduler: str, workers: int, cluster_options: Mapping[str, Any] | None, stack: ExitStack
) -> tuple[Any, int]:
    """A dask client (closed by ``stack``) and the number of workers it has now."""
    from distributed import Client, LocalCluster

    if scheduler in LOCAL_DASK:
        opts: dict[str, Any] = {
            "n_workers": workers,
            "threads_per_worker": 1,  # the simulation holds the GIL: one run per process
            "processes": True,
            "dashboard_address": ":0",  # any free port: never clash with another cluster
            "silence_logs": logging.ERROR,  # not the warnings about runs cancelled by Ctrl-C
        }
        opts.update(cluster_options or {})
        with _sigint_ignored():  # the worker processes inherit it: Ctrl-C is ours alone
            cluster = LocalCluster(**opts)
        stack.enter_context(cluster)
        client = stack.enter_context(Client(cluster))
        return client, workers
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT)
    except OSError as e:
        raise ConnectionError(f"cannot reach the dask scheduler at {scheduler}: {e}") from e
    stack.callback(client.close)
    return client, len(client.scheduler_info().get("workers", {}))


def _iter_dask(
    client: Any, scenario: Scenario, base_dir: str, seeds: list[int]
) -> Iterator[_Outcome]:
    from distributed import as_completed as dask_as_completed

    futures = [client.submit(run_one, scenario, s, base_dir, pure=False) for s in seeds]
    seed_of = {f.key: s for f, s in zip(futures, seeds, strict=True)}
    try:
        for fut in dask_as_completed(futures):
            seed = seed_of[fut.key]
            if fut.status == "finished":
                rec = fut.result()
                fut.release()
                yield seed, rec, None
            else:  # "error" (KilledWorker, ...) or "cancelled"
                exc = fut.exception() if fut.status == "error" else None
                why = f"{type(exc).__name__}: {exc}" if exc is not None else fut.status
                fut.release()
                yield seed, None, why
    except BaseException:  # Ctrl-C, or the consumer stopped: drop the queued runs
        client.cancel(futures)
        raise


def _check_scheduler(scheduler: str | None) -> None:
    if scheduler is not None and scheduler not in LOCAL_DASK and ":" not in scheduler:
        raise ValueError(
            f"scheduler = {scheduler!r}: expected 'local-dask' or a dask scheduler address "
            "such as tcp://host:8786"
        )


def _check_meshes(scenario: Scenario, base_dir: Path) -> None:
    """Fail fast on a mesh file that does not exist (every run would fail on it)."""
    for i, m in enumerate(scenario.obstacles.meshes):
        p = base_dir / m.path
        if not p.is_file():
            raise ScenarioError(
                f"scenario {scenario.name!r}: obstacles.meshes[{i}].path = {m.path!r}: "
                f"no such file ({p})"
            )


# --------------------------------------------------------------------------- the batch


def run_batch(
    scenario: str | Path,
    seeds: Sequence[int],
    out: str | Path,
    workers: int = 2,
    overrides: Mapping[str, Any] | None = None,
    scheduler: str | None = None,
    progress: bool = True,
    *,
    resume: bool = True,
    retry_errors: bool = False,
    cluster_options: Mapping[str, Any] | None = None,
    console: Console | None = None,
) -> BatchSummary:
    """Run ``scenario`` once per seed and append every run to the JSONL file ``out``.

    ``scheduler``: ``None`` (local processes; ``workers=1`` runs in this process),
    ``"local-dask"`` (a dask LocalCluster of ``workers`` processes; ``cluster_options``
    are passed to it) or a dask scheduler address such as ``"tcp://host:8786"``.
    With ``resume`` (default) seeds already in ``out`` for the same scenario hash are
    skipped (with ``retry_errors`` runs recorded with an ``error`` are run again);
    ``resume=False`` starts the file afresh. A bad scenario raises
    :class:`~uuvnet.scenario.ScenarioError` before anything runs. Returns the summary of
    the requested seeds.
    """
    sc, path = load_scenario_with_path(scenario, dict(overrides) if overrides else None)
    base_dir = path.parent
    _check_meshes(sc, base_dir)
    if workers < 1:
        raise ValueError(f"workers = {workers}: must be >= 1")
    _check_scheduler(scheduler)
    wanted = list(dict.fromkeys(int(s) for s in seeds))
    h = config_hash(sc)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not resume and out.exists():
        out.unlink()
    done: set[int] = set()
    if resume:
        for (rh, s), rec in _latest(_read(out)[0]).items():
            if rh == h and not (retry_errors and "error" in rec):
                done.add(s)
    todo = [s for s in wanted if s not in done]
    n_skipped = len(wanted) - len(todo)
    n_workers = max(1, min(workers, len(todo)))

    console = console or Console(stderr=True)
    lost: dict[int, str] = {}
    executed = n_ok = n_raised = 0
    n_used = n_workers
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("ok {task.fields[ok]}  raised {task.fields[raised]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    desc = sc.name + (f" ({n_skipped} already in file)" if n_skipped else "")
    t0 = time.perf_counter()
    with ExitStack() as stack:
        outcomes: Iterator[_Outcome]
        if not todo:
            outcomes = iter(())
        elif scheduler is not None:
            client, n_used = _dask_client(scheduler, workers, cluster_options, stack)
            if n_used == 0:
                console.print(f"dask scheduler {scheduler} has no workers yet: waiting for some")
            outcomes = _iter_dask(client, sc, str(base_dir), todo)
        elif n_workers == 1:
            outcomes = _iter_inprocess(sc, str(base_dir), todo)
        else:
            outcomes = _start_pool(sc, str(base_dir), todo, n_workers, stack)
        writer = _Appender(out)
        stack.callback(writer.close)
        stack.callback(getattr(outcomes, "close", lambda: None))  # runs first (LIFO)
        with Progress(*columns, console=console, disable=not progress) as bar:
            task = bar.add_task(desc, total=len(todo), ok=0, raised=0)
            for seed, rec, why in outcomes:
                if rec is None:
                    lost[seed] = why or "did not complete"
                else:
                    writer.write(rec)
                    executed += 1
                    n_ok += rec.get("success") is True
                    n_raised += "error" in rec
                bar.update(task, advance=1, ok=n_ok, raised=n_raised)
    wall = time.perf_counter() - t0

    summary = summarise(out, scenario_hash=h, seeds=wanted)
    summary.n_requested = len(wanted)
    summary.n_executed = executed
    summary.n_skipped = n_skipped
    summary.n_lost = len(lost)
    summary.lost = lost
    summary.wall_time_s = wall
    summary.workers = n_used
    summary.scheduler = scheduler
    return summary


# --------------------------------------------------------------------------- CLI


def _default_out(scenario: Scenario) -> Path:
    return Path("mc") / f"{scenario.name}-{config_hash(scenario)}.jsonl"


@click.command("mc")
@click.argument("scenario")
@click.option("--runs", "-n", type=click.IntRange(min=1), required=True, help="Number of runs.")
@click.option(
    "--seed-start",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Run i uses seed SEED_START + i.",
)
@click.option(
    "--workers",
    "-w",
    type=click.IntRange(min=1),
    default=2,
    show_default=True,
    help="Worker processes (local pool or dask LocalCluster); 1 runs in this process.",
)
@click.option(
    "--dask",
    "dask_address",
    metavar="ADDRESS|local",
    default=None,
    help="Run on dask: 'local' starts a LocalCluster, tcp://HOST:PORT uses your scheduler.",
)
@click.option(
    "--out",
    "-o",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="JSONL results file [default: mc/NAME-HASH.jsonl].",
)
@click.option(
    "--set",
    "sets",
    multiple=True,
    metavar="KEY=VALUE",
    help="Override a config key, e.g. --set fleet.n_uuvs=10 (value as a TOML literal).",
)
@click.option(
    "--resume/--no-resume",
    default=True,
    show_default=True,
    help="Skip seeds already in the file; --no-resume starts the file afresh.",
)
@click.option("--retry-errors", is_flag=True, help="With --resume, run again runs that raised.")
@click.option("--progress/--no-progress", default=True, show_default=True)
@click.option(
    "--summary-json",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Also write the summary as JSON to this file.",
)
@click.pass_context
def mc_command(
    ctx: click.Context,
    scenario: str,
    runs: int,
    seed_start: int,
    workers: int,
    dask_address: str | None,
    out: Path | None,
    sets: tuple[str, ...],
    resume: bool,
    retry_errors: bool,
    progress: bool,
    summary_json: Path | None,
) -> None:
    """Monte Carlo batch: run SCENARIO with seeds SEED_START .. SEED_START+RUNS-1.

    Every finished run is appended to a JSONL file at once; running the same command
    again resumes (seeds already in the file are skipped).
    """
    console = Console()
    sc: Scenario | None = None
    seeds = range(seed_start, seed_start + runs)
    try:
        overrides = parse_set_options(sets)
        sc, _ = load_scenario_with_path(scenario, overrides)
        out = out or _default_out(sc)
        scheduler = None
        if dask_address is not None:
            scheduler = "local-dask" if dask_address in LOCAL_DASK else dask_address
            try:
                _check_scheduler(scheduler)
            except ValueError:
                raise click.BadParameter(
                    f"{dask_address!r}: give 'local' or a scheduler address such as "
                    "tcp://host:8786",
                    param_hint="'--dask'",
                ) from None
        summary = run_batch(
            scenario,
            seeds,
            out,
            workers=workers,
            overrides=overrides,
            scheduler=scheduler,
            progress=progress,
            resume=resume,
            retry_errors=retry_errors,
            console=Console(stderr=True),
        )
    except ScenarioError as e:
        from uuvnet.cli import format_user_error

        click.echo(format_user_error(e), err=True)
        ctx.exit(2)
    except ConnectionError as e:
        click.echo(f"uuvnet: {e}", err=True)
        ctx.exit(2)
    except KeyboardInterrupt:
        if sc is None or out is None:
            raise
        n = summarise(out, scenario_hash=config_hash(sc), seeds=seeds).n_runs
        click.echo(
            f"\ninterrupted: {n} of {runs} runs are in {out}; run the same command again to resume",
            err=True,
        )
        ctx.exit(130)
    console.print(summary.to_rich())
    if summary_json is not None:
        summary_json.write_text(json.dumps(summary.to_dict(), indent=1) + "\n")
    console.print(f"results: {out} ({summary.n_runs} runs of this batch)")
    if summary.n_lost:
        first = next(iter(summary.lost.values()))
        click.echo(
            f"uuvnet: {summary.n_lost} runs did not complete ({first}); run the same "
            "command again to run them",
            err=True,
        )
        ctx.exit(1)
