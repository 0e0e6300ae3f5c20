"""One JSON line per run: running one seed, the failure record of a run that raised,
and reading and appending the JSONL results file."""

from __future__ import annotations

import json
import time
import traceback
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from uuvnet.app.outputs import FolderLock, LineAppender, OutputLocked
from uuvnet.core.config import Scenario, config_hash
from uuvnet.core.version import __version__
from uuvnet.sim.simulation import Simulation

#: Lines of the traceback kept in a failure record.
TRACEBACK_LINES = 12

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
    if not path.is_file():  # a device (/dev/zero ...) would be read for ever
        raise ValueError(f"{path}: not a regular file, so not a results file")
    with path.open(encoding="utf-8", errors="replace") as f:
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
    """Appends one JSON object per line, whole lines only (:class:`LineAppender`)."""

    def __init__(self, path: Path, what: str = "results file") -> None:
        self.lines = LineAppender(path, what)

    def write(self, record: dict[str, Any]) -> None:
        self.lines.write_line(json.dumps(record, separators=(",", ":")))

    def close(self) -> None:
        self.lines.close()


#: Another batch is writing this results file (kept under its old name).
BatchLocked = OutputLocked


class FileLock(FolderLock):
    """The lock of a JSONL results file (an ``mc`` file or a sweep's ``runs.jsonl``): two
    batches on one file would run the same runs twice (:class:`~uuvnet.app.outputs.FolderLock`)."""

    def __init__(self, path: Path) -> None:
        super().__init__(path, "uuvnet mc or sweep")


# --------------------------------------------------------------------------- summary
