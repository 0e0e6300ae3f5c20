"""Monte Carlo batches: many seeds of one scenario, one JSON line per run.

>>> from uuvnet.app.batch import run_batch
>>> summary = run_batch("quick", range(20), "quick.jsonl", workers=2)  # doctest: +SKIP
>>> summary.success_rate, summary.rendezvous_time_s.median  # doctest: +SKIP

Runs execute locally in a :class:`~concurrent.futures.ProcessPoolExecutor` (``workers=1``
runs them in this process), on a dask ``LocalCluster`` (``scheduler="local-dask"``) or on a
running dask cluster (``scheduler="tcp://host:8786"``). Every finished run is appended to
the JSONL file at once (one :meth:`~uuvnet.sim.results.RunResult.to_dict` object per line,
flushed), so an interrupted batch keeps every finished run, and running the same batch
again skips the seeds already in the file for the same ``scenario_hash``. A run that
raises becomes a line with ``success: false``, ``error`` and ``seed``; the batch goes on.
See ``docs/batch.md``.
"""

from __future__ import annotations

import logging
import multiprocessing
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from contextlib import ExitStack, contextmanager
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from uuvnet.app.batch.records import (
    FileLock,
    _Appender,
    _latest,
    _Outcome,
    _read,
    run_one,
)
from uuvnet.app.batch.summary import BatchSummary, summarise
from uuvnet.app.outputs import writable_file
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.app.signals import end_with_parent, sigterm_deferred
from uuvnet.core.config import MAX_SEED, Scenario, config_hash
from uuvnet.sim.deployment import check_packing

#: The most runs one batch or sweep takes (every run is queued at once, as a future in
#: memory, and its results are one JSONL file): larger studies are several batches.
MAX_RUNS = 100_000
#: The most worker processes one batch starts (a LocalCluster starts all it is asked for).
MAX_WORKERS = 1024
#: ``scheduler`` values that start a dask LocalCluster for the batch.
LOCAL_DASK = ("local-dask", "local")
#: Seconds between progress lines when stderr is not a terminal (a log file).
PROGRESS_LOG_EVERY_S = 5.0
#: How long to try to reach a dask scheduler given by address.
DASK_CONNECT_TIMEOUT = "20s"


# --------------------------------------------------------------------------- executors


def _worker_init() -> None:
    """Worker initialiser: Ctrl-C is the parent's business (it stops the workers), SIGTERM
    ends the worker, and the worker ends with its parent (even a SIGKILLed one)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    end_with_parent()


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


def _pool(workers: int, stack: ExitStack) -> ProcessPoolExecutor:
    """A process pool that ``stack`` shuts down: at once on an exception (Ctrl-C, its
    workers terminated), else after the queued runs."""
    ex = ProcessPoolExecutor(
        max_workers=workers, mp_context=_mp_context(), initializer=_worker_init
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
    return ex


def _start_pool(
    scenario: Scenario, base_dir: str, seeds: list[int], workers: int, stack: ExitStack
) -> Iterator[_Outcome]:
    """Start the worker processes and queue every run now (before the progress thread
    exists); ``stack`` stops them: at once on an exception (Ctrl-C), else when done."""
    ex = _pool(workers, stack)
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
            # loopback only, any free port (never clash with another cluster)
            "dashboard_address": "127.0.0.1:0",
            "host": "127.0.0.1",
            # workers say nothing (a run that raises, a worker lost: the batch reports them);
            # ERROR would let through what they log about our own shutdown (heartbeats)
            "silence_logs": logging.CRITICAL,
        }
        opts.update(cluster_options or {})
        # SIGINT ignored: the worker processes inherit it (Ctrl-C is ours alone); SIGTERM
        # waits until the cluster is up and on the stack, so it is closed in order
        silence = _quiet_while_closing(stack)
        with sigterm_deferred():
            with _sigint_ignored():
                cluster = LocalCluster(**opts)
            stack.enter_context(cluster)
            client = stack.enter_context(Client(cluster))
            stack.callback(silence)  # runs first: nothing said while closing
        return client, workers
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT)
    except OSError as e:
        raise ConnectionError(f"cannot reach the dask scheduler at {scheduler}: {e}") from e
    silence = _quiet_while_closing(stack)
    stack.callback(client.close)
    stack.callback(silence)
    return client, len(client.scheduler_info().get("workers", {}))


#: distributed's loggers, silenced while a cluster closes (workers that stop mid-run log
#: ``CommClosedError`` and ``Nanny failed to start`` tracebacks about our own shutdown).
DASK_LOGGERS = ("distributed", "tornado", "asyncio")


def _quiet_while_closing(stack: ExitStack) -> Callable[[], None]:
    """A callback that silences :data:`DASK_LOGGERS` (push it after the client, so it runs
    before the client and cluster close); their levels come back once ``stack`` is done."""
    saved = []
    for name in DASK_LOGGERS:
        logger = logging.getLogger(name)
        saved.append((logger, logger.level, [(h, h.level) for h in logger.handlers]))

    def restore() -> None:
        for logger, level, handlers in saved:
            logger.setLevel(level)
            for h, h_level in handlers:
                h.setLevel(h_level)

    def silence() -> None:
        for logger, _, _ in saved:
            logger.setLevel(logging.CRITICAL + 1)
            for h in logger.handlers:
                h.setLevel(logging.CRITICAL + 1)

    stack.callback(restore)  # pushed first: runs last
    return silence


def _iter_dask(
    client: Any,
    scenario: Scenario,
    base_dir: str,
    seeds: list[int],
    console: Console | None = None,
) -> Iterator[_Outcome]:
    """One scenario's seeds on dask: :func:`_iter_dask_jobs` keyed by seed."""
    jobs = [(scenario, base_dir, s) for s in seeds]
    for i, rec, why in _iter_dask_jobs(client, jobs, console):
        yield seeds[i], rec, why


class _WorkerWatch:
    """Says so when a dask cluster has no worker left (the runs would wait silently for
    one), and again when workers are back."""

    def __init__(self, client: Any, console: Console | None, period_s: float = 2.0) -> None:
        self.client, self.console, self.period_s = client, console, period_s
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._watch, name="uuvnet-dask-watch", daemon=True)
        self.thread.start()

    def _watch(self) -> None:
        empty = False
        while not self.stopped.wait(self.period_s):
            try:
                n = len(self.client.nthreads())
            except Exception:  # the scheduler itself is gone: as_completed will say so
                continue
            if (n == 0) != empty:
                empty = n == 0
                text = (
                    "dask: no worker left in the cluster: the remaining runs wait until "
                    "workers join (start some, or press Ctrl-C: finished runs are kept)"
                    if empty
                    else f"dask: {n} workers again"
                )
                (self.console or Console(stderr=True)).print(text)

    def stop(self) -> None:
        self.stopped.set()


def _check_scheduler(scheduler: str | None) -> None:
    if scheduler is not None and scheduler not in LOCAL_DASK and ":" not in scheduler:
        raise ValueError(
            f"scheduler = {scheduler!r}: expected 'local-dask' or a dask scheduler address "
            "such as tcp://host:8786"
        )


# --------------------------------------------------------------------------- the batch


class _ProgressLog:
    """Progress for a log file (stderr not a terminal, where the bar shows only its last
    state): one line every ``every_s`` seconds, and a last one at the end."""

    def __init__(self, console: Console, desc: str, total: int, every_s: float = 5.0) -> None:
        self.console, self.desc, self.total, self.every_s = console, desc, total, every_s
        self.counts = (0, 0, 0)
        self.t0 = time.monotonic()
        self.stopped = threading.Event()
        self.thread = threading.Thread(target=self._loop, name="uuvnet-progress", daemon=True)
        self.thread.start()

    def line(self) -> str:
        done, ok, raised = self.counts
        return (
            f"{self.desc}: {done}/{self.total} runs, ok {ok}, raised {raised}, "
            f"{time.monotonic() - self.t0:.0f} s"
        )

    def _loop(self) -> None:
        while not self.stopped.wait(self.every_s):
            self.console.print(self.line(), highlight=False)

    def stop(self) -> None:
        self.stopped.set()
        self.thread.join()
        self.console.print(self.line(), highlight=False)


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
    allow_import: bool = False,
) -> BatchSummary:
    """Run ``scenario`` once per seed and append every run to the JSONL file ``out``.

    ``scheduler``: ``None`` (local processes; ``workers=1`` runs in this process),
    ``"local-dask"`` (a dask LocalCluster of ``workers`` processes; ``cluster_options``
    are passed to it) or a dask scheduler address such as ``"tcp://host:8786"``.
    With ``resume`` (default) seeds already in ``out`` for the same scenario hash are
    skipped (with ``retry_errors`` runs recorded with an ``error`` are run again);
    ``resume=False`` starts the file afresh. A bad scenario raises
    :class:`~uuvnet.app.scenarios.ScenarioError` before anything runs; ``allow_import``
    honours channel import paths (they run code). Returns the summary of the requested
    seeds.
    """
    check_seeds(len(seeds), min(seeds, default=0), max(seeds, default=0), "seeds")
    ov = dict(overrides) if overrides else None
    sc, path = load_scenario_with_path(scenario, ov, allow_import)
    base_dir = path.parent
    check_packing(sc)  # a fleet that fits no box fails every seed: say so once, now
    if not 1 <= workers <= MAX_WORKERS:
        raise ValueError(f"workers = {workers}: must be in [1, {MAX_WORKERS}]")
    _check_scheduler(scheduler)
    wanted = list(dict.fromkeys(int(s) for s in seeds))
    out = writable_file(out, "results file")
    with FileLock(out):
        return _run_locked(
            sc, base_dir, wanted, out, workers, scheduler, progress, resume, retry_errors,
            cluster_options, console,
        )  # fmt: skip


def check_seeds(n_runs: int, first: int, last: int, what: str = "--runs") -> None:
    """Refuse, before anything is listed or run, more than :data:`MAX_RUNS` runs or a
    seed outside [0, 2^63 - 1] (:data:`~uuvnet.core.config.MAX_SEED`); ``ValueError``
    with one line naming the limit."""
    if n_runs > MAX_RUNS:
        raise ValueError(f"{what}: {n_runs:,} runs: at most {MAX_RUNS:,} in one batch")
    if first < 0 or last > MAX_SEED:
        raise ValueError(
            f"{what}: seeds {first} to {last}: seeds must be in [0, 2^63 - 1 = {MAX_SEED}]"
        )


def _run_locked(
    sc: Scenario,
    base_dir: Path,
    wanted: list[int],
    out: Path,
    workers: int,
    scheduler: str | None,
    progress: bool,
    resume: bool,
    retry_errors: bool,
    cluster_options: Mapping[str, Any] | None,
    console: Console | None,
) -> BatchSummary:
    """The batch, while this process holds the results file's lock."""
    h = config_hash(sc)
    if not resume:
        out.open("w").close()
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
            outcomes = _iter_dask(client, sc, str(base_dir), todo, console)
        elif n_workers == 1:
            outcomes = _iter_inprocess(sc, str(base_dir), todo)
        else:
            outcomes = _start_pool(sc, str(base_dir), todo, n_workers, stack)
        writer = _Appender(out)
        stack.callback(writer.close)
        stack.callback(getattr(outcomes, "close", lambda: None))  # runs first (LIFO)
        live = progress and console.is_terminal
        log = (
            _ProgressLog(console, desc, len(todo), PROGRESS_LOG_EVERY_S)
            if progress and not live and todo
            else None
        )
        if log is not None:
            stack.callback(log.stop)
        with Progress(*columns, console=console, disable=not live) as bar:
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
                if log is not None:
                    log.counts = (executed + len(lost), n_ok, n_raised)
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


# --------------------------------------------------------------------------- many scenarios

#: One run of a sweep: (scenario, directory its mesh paths are relative to, seed).
Job = tuple[Scenario, str, int]


def _submit_jobs(submit: Any, jobs: Sequence[Job]) -> dict[Future[dict[str, Any]], int]:
    return {submit(run_one, sc, seed, base): i for i, (sc, base, seed) in enumerate(jobs)}


def _iter_dask_jobs(
    client: Any, jobs: Sequence[Job], console: Console | None = None
) -> Iterator[_Outcome]:
    """Jobs on dask, outcomes ``(job index, record or None, why not)`` as they finish;
    a watchdog says so when no worker is left."""
    from distributed import as_completed as dask_as_completed

    futures = [client.submit(run_one, sc, s, b, pure=False) for sc, b, s in jobs]
    index_of = {f.key: i for i, f in enumerate(futures)}
    watchdog = _WorkerWatch(client, console)
    try:
        for fut in dask_as_completed(futures):
            i = index_of[fut.key]
            if fut.status == "finished":
                rec = fut.result()
                fut.release()
                yield i, rec, None
            else:  # "error" (KilledWorker, ...) or "cancelled"
                exc = fut.exception() if fut.status == "error" else None
                why = f"{type(exc).__name__}: {exc}" if exc is not None else fut.status
                fut.release()
                yield i, None, why
    except BaseException:  # Ctrl-C, or the consumer stopped: drop the queued runs
        client.cancel(futures)
        raise
    finally:
        watchdog.stop()


def start_jobs(
    jobs: Sequence[Job],
    workers: int,
    scheduler: str | None,
    stack: ExitStack,
    cluster_options: Mapping[str, Any] | None = None,
) -> tuple[Iterator[_Outcome], int]:
    """Run jobs of several scenarios on one pool (in-process with ``workers=1``, local
    processes, or dask as in :func:`run_batch`); ``stack`` stops the workers.

    Returns the outcomes ``(job index, record or None, why not)`` in completion order and
    the number of workers used.
    """
    _check_scheduler(scheduler)
    if not jobs:
        return iter(()), 0
    if scheduler is not None:
        client, n_used = _dask_client(scheduler, workers, cluster_options, stack)
        return _iter_dask_jobs(client, jobs), n_used
    n = max(1, min(workers, len(jobs)))
    if n == 1:
        return ((i, run_one(sc, s, b), None) for i, (sc, b, s) in enumerate(jobs)), 1
    ex = _pool(n, stack)
    return _iter_futures(_submit_jobs(ex.submit, jobs)), n
