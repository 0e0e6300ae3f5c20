"""Example script: how the speed of sound changes message timing but not the outcome.

Run:  .venv/bin/python scenarios/examples/sound_speed_sweep.py [--scenario quick] [--seed 0]
"""

from __future__ import annotations

import argparse

import uuvnet


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="quick")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--speeds", default="1500,150,15", help="comma-separated m/s")
    args = ap.parse_args()
    print(f"{'c (m/s)':>8} {'tree built (s)':>15} {'rendezvous (s)':>15} {'messages':>9}")
    for c in (float(v) for v in args.speeds.split(",")):
        r = uuvnet.run(
            args.scenario,
            seed=args.seed,
            overrides={"channel.sound_speed_m_s": c},
            record_trajectory=False,
        )
        built = next(e.t for e in r.events if e.kind == "tree_built")
        sent = sum(r.summary["messages_sent"].values())
        rdv = r.summary["rendezvous_time_s"]
        print(f"{c:8.0f} {built:15.3f} {rdv if rdv is None else round(rdv, 1)!s:>15} {sent:9d}")


if __name__ == "__main__":
    main()
