"""Per-cell summary of a sweep's runs.jsonl for the acoustic-delay study (issue 17):
success, healthy UUVs left out, median rendezvous, false detections and stops per run,
encounter ticks, wall time.

    .venv/bin/python tools/study_cells.py runs/studies/bernoulli [--figure out.png]

``--figure``: success and median rendezvous time per cell, the default protocol against
the paper's, side by side (the report's own figures label cells by their whole protocol
table, which does not fit).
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
            "ticks_median": round(statistics.median(ticks), 1) if ticks else None,
            "tree_ready_median_s": round(statistics.median(ready), 1) if ready else None,
            "wall_s": round(sum(r.get("wall_time_s") or 0 for r in rs), 1),
        })  # fmt: skip
    return rows


def figure(rows: list[dict], out: Path, title: str) -> None:
    """Two panels: runs that reach rendezvous, and the median rendezvous time of those."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted({r["cell"].rsplit(" protocol=", 1)[0] for r in rows}, key=_order)
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    width = 0.38
    for k, proto in enumerate(("default", "paper")):
        by = {r["cell"].rsplit(" protocol=", 1)[0]: r for r in rows if r["cell"].endswith(proto)}
        xs = [i + (k - 0.5) * width for i in range(len(labels))]
        ok = [by[c]["success"] / by[c]["runs"] if c in by else 0 for c in labels]
        med = [by[c]["median_s"] or 0 if c in by else 0 for c in labels]
        name = "default protocol" if proto == "default" else "paper's protocol"
        axes[0].bar(xs, ok, width, label=name)
        axes[1].bar(xs, med, width, label=name)
    ylabels = ("runs at rendezvous (share)", "median rendezvous time [s]")
    for ax, ylabel in zip(axes, ylabels, strict=True):
        ax.set_xticks(range(len(labels)), labels, rotation=15)
        ax.set_ylabel(ylabel)
        ax.grid(axis="y", alpha=0.3)
    axes[0].set_ylim(0, 1.05)
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)


def _order(label: str):
    head = label.split("=", 1)[-1]
    try:
        return (0, float(head), label)
    except ValueError:
        return (1, 0.0, label)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("folder", type=Path)
    ap.add_argument("--figure", type=Path, help="write the success / median figure here")
    ap.add_argument("--title", default="")
    args = ap.parse_args()
    rows = summarise(args.folder)
    if args.figure is not None:
        figure(rows, args.figure, args.title or args.folder.name)
    keys = list(rows[0])
    print("| " + " | ".join(keys) + " |")
    print("|" + "---|" * len(keys))
    for r in rows:
        print("| " + " | ".join("-" if r[k] is None else str(r[k]) for k in keys) + " |")


if __name__ == "__main__":
    main()
