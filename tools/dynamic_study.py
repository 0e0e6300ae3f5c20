"""Summarise `uuvnet mc` result files of the dynamic scenarios as the table of
docs/findings.md ("Dynamic scenarios of section 4.3").

    .venv/bin/python tools/dynamic_study.py runs/moving-obstacle.jsonl runs/hidden-uuv.jsonl ...

One row per file: runs, successes, median rendezvous time of the successes, runs with
healthy UUVs left out (and how many in all), runs whose healthy fleet was connectable at
full power, and the seeds that failed.
"""

from __future__ import annotations

import json
import statistics
import sys
from pathlib import Path


def row(path: Path) -> str:
    """One markdown table row for the JSONL file at ``path``."""
    recs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    recs.sort(key=lambda r: r["seed"])
    ok = [r for r in recs if r.get("success") is True]
    times = [r["rendezvous_time_s"] for r in ok]
    median = f"{statistics.median(times):.1f} s" if times else "-"
    left = [r.get("healthy_left_out", 0) or 0 for r in recs]
    conn = sum(1 for r in recs if r.get("healthy_connectable") is True)
    failed = [r["seed"] for r in recs if r.get("success") is not True]
    name = recs[0].get("scenario", path.stem) if recs else path.stem
    return (
        f"| {name} | {len(ok)} / {len(recs)} | {median} | {sum(1 for x in left if x)} runs, "
        f"{sum(left)} UUVs | {conn} / {len(recs)} | {', '.join(map(str, failed)) or '-'} |"
    )


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__.strip().splitlines()[2].strip(), file=sys.stderr)
        return 2
    print(
        "| scenario | success | median rendezvous | healthy left out | healthy_connectable "
        "| failed seeds |"
    )
    print("|---|---|---|---|---|---|")
    for arg in argv:
        print(row(Path(arg)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
