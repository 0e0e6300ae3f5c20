"""Python calls per event: a timeout and a message delivery, our SimPy driver against plain SimPy.

    .venv/bin/python tools/event_costs.py

A *timeout*: an activity yields ``Sleep(1.0)`` and is resumed a second later (calls made
from the yield to the resumption, averaged over many). A *delivery*: from the channel's
arrival entry being stepped to the receiving activity resumed with the message. Plain
SimPy's figures are the same two things written as SimPy means them (``yield
env.timeout(1)``; a ``Store`` put from a callback to a process waiting on ``get``). Calls
are counted with ``sys.setprofile`` (Python functions only, generators' resumptions
included), so the figures are exact and the same on every machine. ``tools/bench.py``
prints them; ``tests/sim/test_drivers.py`` holds them to the issue's bounds.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.acoustics.modem import Modem, Outbox
from uuvnet.core.config import ChannelConfig
from uuvnet.robot.messages import HopCount
from uuvnet.robot.requests import RECEIVE, Clock, Effects, Sleep
from uuvnet.sim.shell import Shell

N_EVENTS = 2000


class _Body:
    changed = False


class _Program:
    """The least agent a shell can run: activities and the attributes the shell reads."""

    def __init__(self, activities: list) -> None:
        self.clock = Clock()
        self.effects = Effects()
        self.active = None
        self.body = _Body()
        self.activities = activities


class _Telemetry:
    _queue: list = []


def _shell(env: simpy.Environment, program: _Program, uuv: int = 0) -> Shell:
    shell = Shell(uuv, program, env, env.timeout, lambda: None, Outbox(), _Telemetry())
    shell.start()
    return shell


def _count_calls(run: Callable[[], None]) -> int:
    calls = 0

    def prof(_frame: Any, event: str, _arg: Any) -> None:
        nonlocal calls
        if event == "call":
            calls += 1

    sys.setprofile(prof)
    try:
        run()
    finally:
        sys.setprofile(None)
    return calls


def _window(run: Callable[[], None], start: Callable, end: Any) -> list[int]:
    """Calls from each entry into ``start``'s code (counted) to the next entry into the
    code object ``end`` (counted too)."""
    start_code = start.__code__
    windows: list[int] = []
    open_count: int | None = None

    def prof(frame: Any, event: str, _arg: Any) -> None:
        nonlocal open_count
        if event != "call":
            return
        code = frame.f_code
        if code is start_code:
            open_count = 0
        if open_count is not None:
            open_count += 1
            if code is end:
                windows.append(open_count)
                open_count = None

    sys.setprofile(prof)
    try:
        run()
    finally:
        sys.setprofile(None)
    return windows


def shell_timeout(n: int = N_EVENTS) -> float:
    """Python calls per ``yield Sleep(1.0)`` on the SimPy driver."""
    env = simpy.Environment()

    def sleeper():
        for _ in range(n):
            yield Sleep(1.0)

    _shell(env, _Program([sleeper()]))
    env.run(until=0.5)  # started: now only the sleeps are left
    calls = _count_calls(lambda: env.run(until=n + 0.5))
    return (calls - 2) / (n - 1)  # less env.run's own two calls, the last wake's return


def plain_timeout(n: int = N_EVENTS) -> float:
    """Python calls per ``yield env.timeout(1)`` in plain SimPy."""
    env = simpy.Environment()

    def sleeper():
        for _ in range(n):
            yield env.timeout(1.0)

    env.process(sleeper())
    env.run(until=0.5)
    calls = _count_calls(lambda: env.run(until=n + 0.5))
    return (calls - 2) / (n - 1)


def shell_delivery(n: int = 200) -> float:
    """Python calls from a channel arrival to the receiving activity resumed with it."""
    env = simpy.Environment()
    medium = _Line()
    channel = AcousticChannel(env, ChannelConfig(), medium, np.random.default_rng(0))
    box = Outbox()
    sender = Modem(0, None, box)
    channel.attach(sender, lambda msg: None)

    def receiver():
        while True:
            yield RECEIVE

    gen = receiver()
    shell = _shell(env, _Program([gen]), uuv=1)
    channel.attach(Modem(1, None, Outbox()), shell.deliver)

    def send(_entry: Any) -> None:
        sender.send(HopCount(sender=0, epoch=0, p0_db=100.0))
        channel.drain(box)

    for k in range(n):
        env.timeout(1.0 + k).callbacks.append(send)
    windows = _window(lambda: env.run(until=n + 2.0), AcousticChannel._arrive, gen.gi_code)
    assert len(windows) == n, len(windows)
    return 1 + sum(windows) / n  # and the step that ran the arrival


def plain_delivery(n: int = 200) -> float:
    """The same in plain SimPy: a callback puts into a Store a process waits on."""
    env = simpy.Environment()
    store = simpy.Store(env)

    def receiver():
        while True:
            yield store.get()

    gen = receiver()
    env.process(gen)

    def arrive(_ev: Any) -> None:
        store.put("msg")

    for k in range(n):
        env.timeout(1.0 + k).callbacks.append(arrive)
    windows = _window(lambda: env.run(until=n + 2.0), arrive, gen.gi_code)
    assert len(windows) == n
    return 1 + sum(windows) / n


class _Line:
    """A medium of two UUVs 30 m apart (the channel's delivery path, nothing more)."""

    def audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        return np.array([1 - sender]), np.array([30.0])

    def power_db(self, sender: int) -> float:
        return 100.0


def event_costs() -> dict[str, float]:
    """Python calls per timeout and per delivery: ours and plain SimPy's."""
    return {
        "timeout": shell_timeout(),
        "timeout_plain_simpy": plain_timeout(),
        "delivery": shell_delivery(),
        "delivery_plain_simpy": plain_delivery(),
    }


if __name__ == "__main__":
    for k, v in event_costs().items():
        print(f"{k:22s} {v:.2f} Python calls")
