"""One clock, several event queues: the scheduler against a single SimPy environment."""

from __future__ import annotations

import numpy as np
import simpy

from uuvnet.sim.scheduler import Scheduler


def firing_times(delays: np.ndarray, env_of: np.ndarray, k: int) -> tuple[list, list]:
    """Fire every timeout in ``k`` local environments and in one plain environment."""
    sched = Scheduler()
    envs = [sched.truth] + [sched.environment() for _ in range(k - 1)]
    ours: list[tuple[float, float]] = []
    for d, e in zip(delays.tolist(), env_of.tolist(), strict=True):
        env = envs[e]
        env.timeout(d).callbacks.append(
            lambda _ev, env=env: ours.append((env.now, sched.clock.now))
        )
    sched.run(until=100.0)
    plain = simpy.Environment()
    ref: list[float] = []
    for d in delays.tolist():
        plain.timeout(d).callbacks.append(lambda _ev: ref.append(plain.now))
    plain.run(until=100.0)
    return ours, ref


def test_events_of_several_environments_fire_in_global_time_order():
    rng = np.random.default_rng(4)
    delays = np.round(rng.uniform(0, 50, 300), 1)  # rounded: many equal times
    ours, ref = firing_times(delays, rng.integers(0, 5, 300), 5)
    assert [t for t, _ in ours] == ref  # the same time sequence as one SimPy env
    assert all(t == clock for t, clock in ours)  # every env reads the one clock


def test_processes_in_different_environments_interleave_on_one_clock():
    sched = Scheduler()
    a, b = sched.environment(), sched.environment()
    log: list[tuple[str, float]] = []

    def ticker(env, name, dt):
        while True:
            yield env.timeout(dt)
            log.append((name, env.now))

    a.process(ticker(a, "a", 0.3))
    b.process(ticker(b, "b", 0.5))
    sched.run(until=1.6)
    assert log == sorted(log, key=lambda x: x[1])
    assert [t for n, t in log if n == "a"] == [0.3, 0.6, 0.8999999999999999, 1.2, 1.5]
    assert [t for n, t in log if n == "b"] == [0.5, 1.0, 1.5]
    assert sched.clock.now == 1.6 and a.now == b.now == 1.6


def test_an_event_fired_from_another_environment_runs_when_woken():
    for woken in (True, False):  # False: the negative control
        sched = Scheduler()
        agent = sched.environment()
        signal = agent.event()
        resumed: list[float] = []

        def waiter(signal=signal, agent=agent, resumed=resumed):
            yield signal
            resumed.append(agent.now)

        agent.process(waiter())

        def fire(_ev, signal=signal, sched=sched, woken=woken):
            signal.succeed()
            if woken:
                sched.wake(1)

        sched.truth.timeout(1.0).callbacks.append(fire)
        sched.run(until=5.0)
        assert resumed == ([1.0] if woken else [])


def test_after_step_hook_runs_after_each_step_of_its_environment():
    sched = Scheduler()
    seen: list[float] = []
    env = sched.environment(lambda: seen.append(sched.clock.now))
    for d in (0.5, 0.5, 2.0):
        env.timeout(d)
    sched.truth.timeout(1.0)
    sched.run(until=3.0)
    assert seen == [0.5, 0.5, 2.0]  # once per own step; never for truth's step at 1.0


def _wake_order(use_waker: bool, offset_error: int = 0) -> list[tuple[float, str]]:
    """Truth fires events in three agent environments at shared instants and wakes
    them, through ``wake`` or through ``waker(1)``; the order the agents resume in."""
    sched = Scheduler()
    agents = [sched.environment() for _ in range(3)]
    wake = sched.waker(1 + offset_error) if use_waker else (lambda i: sched.wake(i + 1))
    log: list[tuple[float, str]] = []
    signals = [[env.event() for _ in range(4)] for env in agents]

    def waiter(env, mine, name):
        for ev in mine:
            yield ev
            log.append((env.now, name))

    for i, env in enumerate(agents):
        env.process(waiter(env, signals[i], f"u{i}"))

    def fire(k):
        for i in (2, 0, 1) if k % 2 else (1, 2, 0):
            signals[i][k].succeed()
            wake(i)

    for k in range(4):
        sched.truth.timeout(1.0 + k).callbacks.append(lambda _ev, k=k: fire(k))
    sched.run(until=10.0)
    return log


def test_waker_wakes_exactly_as_wake():
    ours = _wake_order(True)
    assert ours == _wake_order(False)
    assert len(ours) == 12 and [n for _, n in ours[:3]] == ["u1", "u2", "u0"]
    # negative control: a waker with the wrong offset leaves an agent asleep
    wrong = _wake_order(True, offset_error=-1)
    assert wrong != ours
