"""Per-cell summary of a sweep's runs.jsonl for the acoustic-delay study (issue 17):
success, healthy UUVs left out, median rendezvous, false detections and stops per run,
encounter ticks, wall time.

    .venv/bin/python tools/study_cells.py runs/studies/bernoulli [--markdown]
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path


def _cell_name(cell: dict) -> str:
    parts = []
    for k, v in cell.items():
        if isinstance(v, dict):
            if "acknowledge" in v:
                parts.append("protocol=" + ("default" if v["acknowledge"] else "paper"))
                continue
            v = ",".join(f"{a}={b}" for a, b in v.items())
        parts.append(f"{k.split('.')[-1]}={v}")
    return " ".join(parts)


def summarise(folder: Path) -> list[dict]:
    cells: dict[str, list[dict]] = {}
    for line in (folder / "runs.jsonl").read_text().splitlines():
        r = json.loads(line)
        cells.setdefault(_cell_name(r.get("params", {})), []).append(r)
    rows = []
    for name, rs in cells.items():
        ok = [r for r in rs if r.get("success")]
        rt = [r["rendezvous_time_s"] for r in ok]
        ticks = [r["encounter_ticks_median"] for r in rs if r.get("encounter_ticks_median")]
        stops = [r.get("messages_sent", {}).get("stop", 0) for r in rs]
        ready = [r["tree_ready_s"] for r in rs if r.get("tree_ready_s")]
        false = sum(r.get("false_detections") or 0 for r in rs)
        rows.append({
            "cell": name,
            "runs": len(rs),
            "success": len(ok),
            "left_out_runs": sum(1 for r in rs if (r.get("healthy_left_out") or 0) > 0),
            "median_s": round(statistics.median(rt), 1) if rt else None,
            "false_det_per_run": round(false / len(rs), 2),
            "stops_median": statistics.median(stops) if stops else None,
            "ticks_median": statistics.median(ticks) if ticks else None,
            "tree_ready_median_s": round(statistics.median(ready), 1) if ready else None,
            "wall_s": round(sum(r.get("wall_time_s") or 0 for r in rs), 1),
        })  # fmt: skip
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    args = ap.parse_args()
    rows = summarise(args.folder)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join("-" if r[k] is None else str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main()
