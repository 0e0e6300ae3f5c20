"""One row per run: the scalar results of a JSONL record, and a pyarrow table of many.

A record (:meth:`~uuvnet.sim.results.RunResult.to_dict`) holds scalars and per-UUV or
per-kind maps; a row keeps its scalars, expands every ``messages_*`` map into one column
per message kind plus the total, and derives a few counts (``n_faulty``, the arrived
fraction of healthy UUVs). Swept parameters become columns named by their dotted key.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import pyarrow as pa

#: Schema metadata key listing the swept parameter columns (a JSON list).
PARAMS_META = b"uuvnet_params"
#: Record keys that are not run results (or too big for a table).
_SKIPPED = {"events", "trees", "traceback", "times", "trajectory", "status", "setup", "params"}
#: Per-kind message counters, expanded into ``<name>_<kind>`` and a total ``<name>``.
MESSAGE_MAPS = ("messages_sent", "messages_received", "messages_lost", "messages_collided")


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, bool | int | float | str)


def param_value(v: Any) -> Any:
    """A swept value as a table cell: scalars as they are, arrays and tables as JSON."""
    return v if _scalar(v) else json.dumps(v, sort_keys=True)


def record_row(record: Mapping[str, Any], params: Mapping[str, Any] | None = None) -> dict:
    """The table row of one run record; ``params`` (dotted key -> value) become columns."""
    row: dict[str, Any] = {}
    for k, v in (params if params is not None else record.get("params") or {}).items():
        row[k] = param_value(v)
    for k, v in record.items():
        if k in _SKIPPED:
            continue
        if k in MESSAGE_MAPS and isinstance(v, dict):
            row[k] = int(sum(v.values()))
            for kind, n in v.items():
                row[f"{k}_{kind}"] = int(n)
        elif k == "encounter_distance_m" and isinstance(v, dict):
            for stat, x in v.items():
                row[f"encounter_distance_{stat}_m"] = x
        elif k == "thresholds" and isinstance(v, dict):
            row.update({kk: x for kk, x in v.items() if _scalar(x)})
        elif k == "faulty" and isinstance(v, dict):
            row["n_faulty"] = len(v)
        elif _scalar(v):
            row[k] = v
    healthy, arrived = row.get("n_healthy"), row.get("n_arrived")
    row["arrived_fraction"] = arrived / healthy if healthy and arrived is not None else None
    row.setdefault("error", None)
    return row


def _column(values: list[Any]) -> pa.Array:
    """One column; values of mixed kinds (numbers and text) become text."""
    ints = [v for v in values if v is not None]
    if ints and all(isinstance(v, int) and not isinstance(v, bool) for v in ints):
        return pa.array(values, type=pa.int64())
    try:
        arr = pa.array(values)
    except (pa.ArrowInvalid, pa.ArrowTypeError):
        return pa.array([None if v is None else str(v) for v in values], type=pa.string())
    if pa.types.is_floating(arr.type):  # NaN as null; inf stays (a swept bitrate_bps = inf)
        arr = pa.array(
            [None if v is None or math.isnan(v) else float(v) for v in values],
            type=pa.float64(),
        )
    return arr


def rows_to_table(rows: Sequence[Mapping[str, Any]], params: Iterable[str] = ()) -> pa.Table:
    """The pyarrow table of ``rows`` (missing cells null), parameter columns first; their
    names are stored in the schema metadata under :data:`PARAMS_META`."""
    params = list(params)
    names = list(params)
    seen = set(names)
    for r in rows:
        for k in r:
            if k not in seen:
                seen.add(k)
                names.append(k)
    cols = {k: _column([r.get(k) for r in rows]) for k in names}
    table = pa.table(cols)
    return table.replace_schema_metadata({PARAMS_META: json.dumps(params).encode()})


def table_params(table: pa.Table) -> list[str]:
    """The swept parameter columns of a table written by :func:`rows_to_table`."""
    meta = table.schema.metadata or {}
    return list(json.loads(meta.get(PARAMS_META, b"[]")))
