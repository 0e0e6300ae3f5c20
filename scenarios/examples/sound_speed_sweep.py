"""Example script: a slower speed of sound delays the tree (and so the rendezvous).

Every speed runs on the same seeds (common random numbers: the same worlds), so the
columns differ only by the acoustic delay. Printed per speed: how many runs reached
rendezvous, and the medians over the runs of when the tree was built, of the rendezvous
time and of the messages sent. For sweeps with statistics and plots use
``uuvnet sweep`` and ``uuvnet report`` (docs/batch.md).

Run:  .venv/bin/python scenarios/examples/sound_speed_sweep.py [--scenario quick] [--seeds 10]
"""

from __future__ import annotations

import argparse
import statistics

import uuvnet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="quick")
    ap.add_argument("--seeds", type=int, default=10, help="seeds 0 .. SEEDS-1 at every speed")
    ap.add_argument("--speeds", default="1500,150,15", help="comma-separated m/s")
    args = ap.parse_args()
    print(f"{'c (m/s)':>8} {'success':>8} {'tree built (s)':>15} {'rendezvous (s)':>15} "
          f"{'messages':>9}")  # fmt: skip
    for c in (float(v) for v in args.speeds.split(",")):
        built, rdv, sent, ok = [], [], [], 0
        for seed in range(args.seeds):
            r = uuvnet.run(
                args.scenario,
                seed=seed,
                overrides={"channel.sound_speed_m_s": c},
                record_trajectory=False,
            )
            built.append(next(e.t for e in r.events if e.kind == "tree_built"))
            sent.append(sum(r.summary["messages_sent"].values()))
            if r.summary["success"]:
                ok += 1
                rdv.append(r.summary["rendezvous_time_s"])
        med_rdv = f"{statistics.median(rdv):.1f}" if rdv else "None"
        print(f"{c:8.0f} {f'{ok}/{args.seeds}':>8} {statistics.median(built):15.3f} "
              f"{med_rdv:>15} {statistics.median(sent):9.0f}")  # fmt: skip


if __name__ == "__main__":
    main()
