"""Check that a change leaves run outcomes identical (for performance work).

    .venv/bin/python tools/same_outcomes.py write /tmp/before.json   # on the old code
    .venv/bin/python tools/same_outcomes.py check /tmp/before.json   # on the new code

Runs ``paper`` seeds 0-9 and ``paper-discard`` seeds 0-4 (``--runs`` to choose) and keeps,
per run, the summary (wall time and version left out), every event, and hashes of the
trajectory and status arrays; ``check`` names each run and part that differs and exits 1.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from typing import Any

import numpy as np

from uuvnet.app.scenarios import load_scenario
from uuvnet.sim.results import _jsonable
from uuvnet.sim.simulation import Simulation

DEFAULT_RUNS = [f"paper:{s}" for s in range(10)] + [f"paper-discard:{s}" for s in range(5)]
VOLATILE = ("wall_time_s", "version")


def fingerprint(name: str, seed: int) -> dict[str, Any]:
    """The outcome of one run as plain JSON (arrays as SHA-256 hashes)."""
    result = Simulation(load_scenario(name), seed=seed).run()
    summary = {k: v for k, v in result.summary.items() if k not in VOLATILE}
    events = [(e.t, e.kind, e.uuv, e.data) for e in result.events]

    def digest(a: np.ndarray) -> str:
        return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()

    out = {
        "summary": summary,
        "events": events,
        "trajectory": digest(result.trajectory),
        "status": digest(result.status),
    }
    return json.loads(json.dumps(_jsonable(out)))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("mode", choices=("write", "check"))
    ap.add_argument("file")
    ap.add_argument("--runs", default=",".join(DEFAULT_RUNS), help="name:seed,...")
    args = ap.parse_args(argv)
    runs = [r.rpartition(":") for r in args.runs.split(",")]
    now = {f"{n}:{s}": fingerprint(n, int(s)) for n, _, s in runs}
    if args.mode == "write":
        with open(args.file, "w") as f:
            json.dump(now, f)
        print(f"wrote {len(now)} runs to {args.file}")
        return 0
    with open(args.file) as f:
        before = json.load(f)
    bad = 0
    for key, value in now.items():
        if key not in before:
            print(f"{key}: not in {args.file}")
            bad += 1
            continue
        parts = [p for p in value if value[p] != before[key].get(p)]
        if parts:
            print(f"{key}: differs in {', '.join(parts)}")
            bad += 1
    print("identical" if not bad else f"{bad} of {len(now)} runs differ")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
