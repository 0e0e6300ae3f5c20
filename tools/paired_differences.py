"""Paired differences of a sweep against one baseline cell (common seeds).

A sweep runs the same seeds in every cell, so a cell's run and the baseline's run with the
same seed share the deployment and the obstacles: their difference is the swept values'
effect on that world. Prints a markdown table: per cell, the seeds successful in both,
the median paired difference of the rendezvous time and of the tree-ready time, and how
many seeds were slower than the baseline.

    python tools/paired_differences.py runs/studies/sound --baseline channel.propagation=none
"""

from __future__ import annotations

import argparse
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from uuvnet.app.batch.table import table_params


def _value(text: str):
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, int | float):
        return math.isclose(a, float(b)) or (math.isinf(a) and a == b)
    return a == b or (isinstance(a, str) and a == json.dumps(b, sort_keys=True))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweep", type=Path, help="a sweep folder (results.parquet)")
    ap.add_argument("--baseline", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    table = pq.read_table(args.sweep / "results.parquet")
    params = table_params(table)
    rows = table.to_pylist()
    base = {k: _value(v) for k, v in (b.split("=", 1) for b in args.baseline)}
    cells: dict[int, list[dict]] = {}
    for r in rows:
        cells.setdefault(r["cell"], []).append(r)
    base_cell = next(
        c for c, rs in sorted(cells.items()) if all(_same(rs[0][k], v) for k, v in base.items())
    )
    by_seed = {r["seed"]: r for r in cells[base_cell]}
    print(f"Baseline: cell {base_cell} ({', '.join(f'{k} = {v}' for k, v in base.items())})")
    print()
    head = [*params, "seeds ok in both", "rendezvous diff median [s]", "slower seeds",
            "tree-ready diff median [s]"]  # fmt: skip
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for _, rs in sorted(cells.items()):
        d_rdv, d_tree = [], []
        for r in rs:
            b = by_seed.get(r["seed"])
            if b is None:
                continue
            if r["success"] and b["success"]:
                d_rdv.append(r["rendezvous_time_s"] - b["rendezvous_time_s"])
            if r.get("tree_ready_s") is not None and b.get("tree_ready_s") is not None:
                d_tree.append(r["tree_ready_s"] - b["tree_ready_s"])
        d = np.asarray(d_rdv)
        rdv = f"{np.median(d):+.1f}" if d.size else "-"
        slower = f"{int((d > 1e-9).sum())}/{d.size}" if d.size else "-"
        tree = f"{np.median(d_tree):+.3g}" if d_tree else "-"
        print("| " + " | ".join([*(str(rs[0][k]) for k in params), str(d.size), rdv, slower,
                                 tree]) + " |")  # fmt: skip


if __name__ == "__main__":
    main()
