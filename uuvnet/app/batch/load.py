"""Results as pandas DataFrames: one row per run from a run's JSON, an ``mc`` JSONL file
or a sweep folder (the swept keys as columns), and the event list of those runs.

>>> import uuvnet
>>> runs = uuvnet.load("runs/sound")  # doctest: +SKIP
>>> runs.groupby("channel.sound_speed_m_s")["success"].mean()  # doctest: +SKIP

The rows are :func:`~uuvnet.app.batch.table.record_row` of each record, the columns of a
sweep's ``results.parquet`` (docs/batch.md). pandas is imported here, when a DataFrame is
asked for, never by a plain ``uuvnet run``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from uuvnet.app.batch.records import _read
from uuvnet.app.batch.table import record_row, rows_to_table

if TYPE_CHECKING:
    import pandas as pd

__all__ = ["load", "load_events", "records_of"]

#: The files of a sweep folder (uuvnet.app.batch.sweep).
_SWEEP_TABLE, _SWEEP_RUNS = "results.parquet", "runs.jsonl"


def _kind(path: Path) -> str:
    """What ``path`` holds: ``"sweep"`` (a folder), ``"parquet"``, ``"jsonl"`` or ``"json"``;
    a ValueError or FileNotFoundError (one line) for anything else."""
    if path.is_dir():
        if (path / _SWEEP_TABLE).is_file() or (path / _SWEEP_RUNS).is_file():
            return "sweep"
        raise FileNotFoundError(f"{path}: no {_SWEEP_TABLE} or {_SWEEP_RUNS} in this folder")
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if not path.is_file():
        raise ValueError(f"{path}: not a regular file, so not a results file")
    kind = path.suffix.lstrip(".").lower()
    if kind not in ("parquet", "jsonl", "json"):
        raise ValueError(
            f"{path}: expected a run's .json, an mc .jsonl file, a .parquet table or a sweep folder"
        )
    return kind


def _latest(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The last record per (scenario hash, swept values, seed), in file order of that
    last record: a retried run replaces the first, as in reports and summaries."""
    out: dict[tuple[Any, str, int], dict[str, Any]] = {}
    for r in records:
        key = (r.get("scenario_hash"), json.dumps(r.get("params") or {}, sort_keys=True))
        out.pop((*key, int(r["seed"])), None)
        out[(*key, int(r["seed"]))] = r
    return list(out.values())


def _run_json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a run's JSON ({e})") from None
    if not isinstance(doc, dict) or "seed" not in doc or "success" not in doc:
        raise ValueError(f"{path}: not a run's JSON (uuvnet run --json): no seed or success")
    return doc


def records_of(source: str | Path) -> list[dict[str, Any]]:
    """The run records of a run's JSON (one), an ``mc`` JSONL file or a sweep folder's
    ``runs.jsonl`` (the last record per run)."""
    path = Path(source)
    kind = _kind(path)
    if kind == "json":
        return [_run_json(path)]
    if kind == "sweep":
        path = path / _SWEEP_RUNS
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (the runs' records)")
    elif kind == "parquet":
        raise ValueError(f"{path}: a table holds no event lists; give the run's records")
    return _latest(_read(path)[0])


def load(source: str | Path) -> pd.DataFrame:
    """One row per run, as a DataFrame: a run's JSON (``uuvnet run --json``; one row), an
    ``mc`` JSONL file, a ``.parquet`` table, or a sweep folder (its ``results.parquet``,
    else its ``runs.jsonl``), the swept keys as columns named by their dotted keys."""
    path = Path(source)
    kind = _kind(path)
    if kind == "sweep" and (path / _SWEEP_TABLE).is_file():
        path, kind = path / _SWEEP_TABLE, "parquet"
    if kind == "parquet":
        import pyarrow.parquet as pq

        return pq.read_table(path).to_pandas()
    records = records_of(path)
    params = list(dict.fromkeys(k for r in records for k in r.get("params") or {}))
    table = rows_to_table([record_row(r) for r in records], params)
    frame = table.to_pandas()
    frame.attrs["params"] = params
    return frame


def _events(records: list[dict[str, Any]]) -> Iterator[dict[str, Any]]:
    for r in records:
        ids = {"seed": r.get("seed"), "scenario_hash": r.get("scenario_hash")}
        ids.update(r.get("params") or {})
        for e in r.get("events") or []:
            yield {**ids, **e}


def load_events(source: str | Path) -> pd.DataFrame:
    """The runs' events as a DataFrame, one row per event: ``seed``, ``scenario_hash``
    and the swept keys of its run, then ``t``, ``kind``, ``uuv`` and the event's data (a
    column per key; values an event lacks are missing)."""
    import pandas as pd

    rows = list(_events(records_of(source)))
    frame = pd.DataFrame(rows)
    if frame.empty:
        frame = pd.DataFrame(columns=["seed", "scenario_hash", "t", "kind", "uuv"])
    return frame
