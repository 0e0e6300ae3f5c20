"""Example script: a slow, lossy, half-duplex modem against the ideal one of the paper.

Algorithm 1 retries unanswered hop counts; the run shows the cost in messages and time.
The tree does not always span the fleet: a UUV whose every answer is lost gives up on
its neighbours (quick, seeds 0-99: rendezvous in about 60% of the lossy runs).

Run:  .venv/bin/python scenarios/examples/lossy_modem.py [--scenario quick] [--seeds 3]
"""

from __future__ import annotations

import argparse

import uuvnet

PROFILES = {
    "ideal (paper)": {},
    "5 kbit/s, 10% loss, half-duplex, collisions": {
        "channel.bitrate_bps": 5000.0,
        "channel.loss_probability": 0.1,
        "protocol.repeat_reports": True,  # the agents are told the modem is lossy
        "channel.half_duplex": True,
        "channel.collisions": True,
        "channel.mac_backoff_s": 0.5,
    },
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scenario", default="quick")
    ap.add_argument("--seeds", type=int, default=3)
    args = ap.parse_args()
    for name, overrides in PROFILES.items():
        for seed in range(args.seeds):
            r = uuvnet.run(args.scenario, seed=seed, overrides=overrides, record_trajectory=False)
            s = r.summary
            lost = sum(s["messages_lost"].values()) + sum(s["messages_collided"].values())
            print(
                f"{name:45s} seed {seed}: success={s['success']} "
                f"rendezvous={s['rendezvous_time_s']} sent={sum(s['messages_sent'].values())} "
                f"lost+collided={lost}"
            )


if __name__ == "__main__":
    main()
