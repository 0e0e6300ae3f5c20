"""Fault-tolerance study (docs/findings.md): success and rendezvous time over many seeds.

    .venv/bin/python tools/study_faults.py --seeds 100 --out /tmp/study

Runs paper, paper-discard, paper-waypoint and paper on a lossy channel with
``uuvnet.app.batch.run_batch`` on 2 workers and prints one line per scenario: success,
median rendezvous time, healthy UUVs left out, suspicions raised and refuted, detection
latency (a fault to its first detection: over every detected fault, and per run the
fault-to-first-detection of any; median and p90) and the message budget (messages per
run, the share of pings, ping-acks and ping-reqs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from statistics import median, quantiles

from uuvnet.app.batch import read_records, run_batch

LOSSY = {"channel.loss_probability": 0.1, "channel.collisions": True, "channel.half_duplex": True,
         "channel.bitrate_bps": 2000.0, "channel.mac_backoff_s": 0.5,
         "protocol.repeat_reports": True}  # fmt: skip
# (the last is the fleet's own setting, as an operator would give a fleet on such a modem)
STUDIES = {
    "paper": ("paper", {}),
    "paper-discard": ("paper-discard", {}),
    "paper-waypoint": ("paper-waypoint", {}),
    "paper-lossy": ("paper", LOSSY),
}


def _p50_p90(values: list[float]) -> list[float] | None:
    if not values:
        return None
    if len(values) == 1:
        return [round(values[0], 1)] * 2
    return [round(median(values), 1), round(quantiles(values, n=10)[-1], 1)]


def detection_latency(recs: list[dict]) -> dict:
    """Fault-to-detection latency of the true faults: per fault, and per run the first."""
    per_fault, first = [], []
    for r in recs:
        lat = [d["latency_s"] for d in (r.get("detections") or {}).values()
               if d.get("latency_s") is not None and d.get("healthy") is False]  # fmt: skip
        per_fault += lat
        if lat:
            first.append(min(lat))
    return {"latency_per_fault_p50_p90_s": _p50_p90(per_fault),
            "latency_first_p50_p90_s": _p50_p90(first)}  # fmt: skip


def message_budget(recs: list[dict]) -> dict:
    """Messages sent per run (median) and the share of membership probes among them."""
    totals, pings = [], 0
    for r in recs:
        sent = r.get("messages_sent") or {}
        totals.append(sum(sent.values()))
        pings += sum(v for k, v in sent.items() if k.startswith("ping"))
    return {"messages_median": median(totals) if totals else None,
            "ping_share": round(pings / sum(totals), 3) if sum(totals) else None}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seeds", type=int, default=30)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("study"))
    ap.add_argument("--only", nargs="*", default=list(STUDIES))
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    seeds = range(args.first, args.first + args.seeds)
    for name in args.only:
        scenario, overrides = STUDIES[name]
        out = args.out / f"{name}.jsonl"
        run_batch(scenario, seeds, out, workers=2, overrides=overrides, progress=False)
        recs = [r for r in read_records(out) if r.get("seed") in seeds]
        ok = [r for r in recs if r.get("success")]
        times = [r["rendezvous_time_s"] for r in ok]
        left = sum(r.get("healthy_left_out", 0) or 0 for r in recs)
        q = quantiles(times, n=10) if len(times) > 1 else [None] * 9
        print(json.dumps({
            "study": name, "runs": len(recs), "success": len(ok),
            "median_rendezvous_s": round(median(times), 1) if times else None,
            "p10_p90_s": [round(q[0], 1), round(q[-1], 1)] if times[1:] else None,
            "healthy_left_out": left,
            "errors": sum(1 for r in recs if "error" in r),
            "false_detections": sum(r.get("false_detections", 0) or 0 for r in recs),
            "suspicions_raised": sum(r.get("suspicions_raised", 0) or 0 for r in recs),
            "suspicions_refuted": sum(r.get("suspicions_refuted", 0) or 0 for r in recs),
            "rebuilds_median": median(r.get("rebuilds", 0) or 0 for r in recs) if recs else None,
            **detection_latency(recs), **message_budget(recs),
        }))  # fmt: skip


if __name__ == "__main__":
    main()
