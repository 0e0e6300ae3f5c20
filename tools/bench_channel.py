"""Throughput of the acoustic channel: broadcasts to K receivers per wall second.

    .venv/bin/python tools/bench_channel.py                    # paper profile, 5 receivers
    .venv/bin/python tools/bench_channel.py --bitrate 5000 --collisions --half-duplex
    .venv/bin/python tools/bench_channel.py --loss 0.3 --no-readers

One sender broadcasts every ``--interval`` simulated seconds to ``--receivers`` listeners at
distinct distances; each listener runs a SimPy process that takes every message from its
inbox (as an agent does) unless ``--no-readers``. For calibration it also times a bare
loop of SimPy timeouts on the same machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.core.config import ChannelConfig
from uuvnet.robot.messages import HopCount


class StarMedium:
    """The sender (id 0) is heard by receivers 1..K at 10, 11, ... m; they hear it only."""

    def __init__(self, k: int) -> None:
        self.ids = np.arange(1, k + 1)
        self.dist = 9.0 + self.ids.astype(float)
        self.empty = (np.empty(0, dtype=int), np.empty(0))

    def power_db(self, sender: int) -> float:
        return 100.0

    def audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        return (self.ids, self.dist) if sender == 0 else self.empty


def bench(
    n_msgs: int,
    k: int,
    cfg: ChannelConfig,
    readers: bool = True,
    interval: float = 0.05,
) -> tuple[float, dict[str, dict[str, int]]]:
    """Wall seconds to send and deliver ``n_msgs`` broadcasts to ``k`` receivers."""
    env = simpy.Environment()
    ch = AcousticChannel(env, cfg, StarMedium(k), np.random.default_rng(0))
    tx = ch.modem(0)
    msg = HopCount(sender=0, epoch=0, p0_db=100.0, hops=1)

    def sender() -> simpy.events.ProcessGenerator:
        for _ in range(n_msgs):
            tx.send(msg)
            yield env.timeout(interval)

    def reader(i: int) -> simpy.events.ProcessGenerator:
        box = ch.modem(i).inbox
        while True:
            yield box.get()

    env.process(sender())
    for i in range(1, k + 1):
        ch.modem(i)
        if readers:
            env.process(reader(i))
    t0 = time.perf_counter()
    env.run()  # until the last delivery
    return time.perf_counter() - t0, ch.stats()


def bare_timeouts(n: int) -> float:
    """Wall seconds for ``n`` timeouts yielded by one process (SimPy's own speed)."""
    env = simpy.Environment()

    def loop() -> simpy.events.ProcessGenerator:
        for _ in range(n):
            yield env.timeout(1.0)

    env.process(loop())
    t0 = time.perf_counter()
    env.run()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--messages", type=int, default=50_000)
    ap.add_argument("--receivers", type=int, default=5)
    ap.add_argument("--bitrate", type=float, default=float("inf"))
    ap.add_argument("--loss", type=float, default=0.0)
    ap.add_argument("--collisions", action="store_true")
    ap.add_argument("--half-duplex", action="store_true")
    ap.add_argument("--no-readers", action="store_true", help="nobody takes from the inboxes")
    ap.add_argument("--interval", type=float, default=0.05, help="simulated s between sends")
    ap.add_argument("--repeat", type=int, default=3, help="best of N")
    a = ap.parse_args()
    cfg = ChannelConfig(
        bitrate_bps=a.bitrate,
        loss_probability=a.loss,
        collisions=a.collisions,
        half_duplex=a.half_duplex,
    )
    best, stats = min(
        (
            bench(a.messages, a.receivers, cfg, not a.no_readers, a.interval)
            for _ in range(a.repeat)
        ),
        key=lambda r: r[0],
    )
    n_del = stats["delivered"]["hop_count"]
    print(
        f"{a.messages} broadcasts to {a.receivers} receivers "
        f"(bitrate={a.bitrate}, loss={a.loss}, collisions={a.collisions}, "
        f"half_duplex={a.half_duplex}, readers={not a.no_readers}): best of {a.repeat}"
    )
    rate, d_rate = a.messages / best, n_del / best
    print(f"  {best:.3f} s wall: {rate:,.0f} messages/s, {d_rate:,.0f} deliveries/s")
    t_bare = min(bare_timeouts(1_000_000) for _ in range(a.repeat))
    print(f"  calibration: bare SimPy timeouts {1_000_000 / t_bare:,.0f}/s on this machine")


if __name__ == "__main__":
    main()
