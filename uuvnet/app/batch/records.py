"""One JSON line per run: running one seed, the failure record of a run that raised,
and reading and appending the JSONL results file."""

from __future__ import annotations

import json
import os
import time
import traceback
from collections.abc import Iterable
from pathlib import Path
from typing import Any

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
    """Appends one JSON object per line, flushed and fsynced after every record."""

    def __init__(self, path: Path) -> None:
        repair_torn_tail(path)
        self.f = path.open("a", encoding="utf-8")

    def write(self, record: dict[str, Any]) -> None:
        self.f.write(json.dumps(record, separators=(",", ":")) + "\n")
        self.f.flush()
        os.fsync(self.f.fileno())

    def close(self) -> None:
        self.f.close()


def repair_torn_tail(path: Path) -> int:
    """Cut a last line without its newline (a write cut by a crash) off the file, so that
    every line is a whole record again (``jq`` reads the file); returns the bytes cut."""
    if not path.is_file() or path.stat().st_size == 0:
        return 0
    with path.open("r+b") as f:
        size = f.seek(0, os.SEEK_END)
        f.seek(size - 1)
        if f.read(1) == b"\n":
            return 0
        keep, pos = 0, size
        while pos > 0 and not keep:  # find the last newline, reading backwards
            step = min(65536, pos)
            pos -= step
            f.seek(pos)
            i = f.read(step).rfind(b"\n")
            if i >= 0:
                keep = pos + i + 1
        f.truncate(keep)
        os.fsync(f.fileno())
        return size - keep


class BatchLocked(RuntimeError):
    """Another batch is writing this results file."""


class FileLock:
    """An exclusive ``flock`` on the results file while a batch runs: two batches on one
    file would run the same seeds twice. No-op where ``fcntl`` is missing (Windows)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.f: Any = None

    def __enter__(self) -> FileLock:
        try:
            import fcntl
        except ImportError:
            return self
        self.f = self.path.open("a")
        try:
            fcntl.flock(self.f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if not isinstance(e, BlockingIOError):  # no locks on this file system: go on
                return self
            self.f.close()
            self.f = None
            raise BatchLocked(
                f"{self.path}: another uuvnet mc is writing this file; wait for it to end, "
                "or give another --out"
            ) from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self.f is not None:
            self.f.close()  # closing the file releases the lock
            self.f = None


# --------------------------------------------------------------------------- summary
