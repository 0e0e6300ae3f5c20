"""One agent program, two drivers: SimPy and asyncio give the same run; real time; costs.

The references are plain SimPy (calls per event, counted with ``sys.setprofile``) and the
SimPy driver itself (the asyncio driver must reproduce its summaries key for key).
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import simpy
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import uuvnet
from uuvnet.acoustics.modem import Outbox
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.core.observe import Observer
from uuvnet.robot.requests import FirstOf, Receive, Signal, Sleep
from uuvnet.sim.asyncio_driver import AsyncAgenda
from uuvnet.sim.shell import Shell
from uuvnet.sim.simulation import Simulation

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tools"))
import event_costs  # noqa: E402

UUVNET = str(Path(sys.executable).with_name("uuvnet"))


def _summary(result) -> dict:
    return {k: v for k, v in result.summary.items() if k != "wall_time_s"}


def _both(name: str, seed: int, overrides: dict | None = None) -> tuple[dict, dict]:
    scenario, path = load_scenario_with_path(name, overrides or {})
    out = []
    for driver in ("simpy", "asyncio"):
        sim = Simulation(
            scenario, seed, base_dir=path.parent, driver=driver, record_trajectory=False
        )
        result = sim.run()
        out.append((_summary(result), [(e.t, e.kind, e.uuv) for e in result.events]))
    (a, ea), (b, eb) = out
    assert ea == eb, f"{name} seed {seed}: the event lists differ"
    return a, b


@pytest.mark.parametrize(
    "seeds",
    [
        range(0, 5),
        range(5, 10),
        # seeds 10-19 with the long studies (-m slow): the suite stays under 10 minutes
        pytest.param(range(10, 15), marks=pytest.mark.slow),
        pytest.param(range(15, 20), marks=pytest.mark.slow),
    ],
)
def test_asyncio_in_virtual_time_gives_the_simpy_summary_on_the_paper(seeds):
    for seed in seeds:
        a, b = _both("paper", seed)
        assert a == b, f"seed {seed}: {[k for k in a if a[k] != b.get(k)]}"
        assert a["success"]


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    n=st.integers(4, 9),
    spheres=st.integers(0, 4),
    loss=st.sampled_from([0.0, 0.1]),
    bitrate=st.sampled_from([float("inf"), 2000.0]),
    faults=st.booleans(),
    seed=st.integers(0, 10_000),
)
def test_asyncio_gives_the_simpy_summary_on_small_random_scenarios(
    n, spheres, loss, bitrate, faults, seed
):
    overrides = {
        "fleet.n_uuvs": n,
        "obstacles.n_spheres": spheres,
        "channel.loss_probability": loss,
        "channel.bitrate_bps": bitrate,
        "channel.collisions": bitrate != float("inf"),
        "run.t_max_s": 60.0,
    }
    if faults:
        overrides["faults.schedule"] = [{"time_s": 5.0, "kind": "dead", "uuvs": [n - 1]}]
    a, b = _both("quick", seed, overrides)
    assert a == b


def test_a_real_time_run_keeps_pace_and_gives_the_same_result():
    """Real time at speed 50: wall time at least simulated time / 50 (the clock really
    waits), and the same summary as in virtual time (the clock changes nothing else)."""
    t0 = time.monotonic()
    real = asyncio.run(uuvnet.arun("quick", seed=1, realtime=True, speed=50.0))
    wall = time.monotonic() - t0
    virtual = asyncio.run(uuvnet.arun("quick", seed=1))
    assert real.success and _summary(real) == _summary(virtual)
    assert wall >= real.summary["sim_time_s"] / 50.0


def test_arun_lives_inside_a_running_loop_beside_other_tasks():
    """Two runs and a ticker share one loop: the runs interleave (every UUV is a task),
    and each result is the SimPy driver's."""

    async def main():
        ticks = 0

        async def ticker():
            nonlocal ticks
            while True:
                ticks += 1
                await asyncio.sleep(0)

        t = asyncio.create_task(ticker())
        a, b = await asyncio.gather(uuvnet.arun("quick", seed=1), uuvnet.arun("quick", seed=2))
        t.cancel()
        return a, b, ticks

    a, b, ticks = asyncio.run(main())
    assert ticks > 100  # the loop stayed free for others
    assert _summary(a) == _summary(uuvnet.run("quick", seed=1))
    assert _summary(b) == _summary(uuvnet.run("quick", seed=2))


def test_run_inside_a_running_loop_says_to_await_arun():
    async def main():
        with pytest.raises(RuntimeError, match="await uuvnet.arun"):
            uuvnet.run("quick", seed=1, driver="asyncio")

    asyncio.run(main())


def test_cancelling_arun_returns_what_ran():
    """A task running a real-time run, cancelled once the run passed 2 s: the result holds
    what ran (interrupted, the trajectory so far), nothing raises."""
    reached = asyncio.Event()

    class After2s(Observer):
        def on_tick(self, t, positions, status, centers) -> None:
            if t >= 2.0:
                reached.set()

    async def main():
        run = uuvnet.arun("quick", seed=1, observers=[After2s()], realtime=True, speed=5.0)
        task = asyncio.create_task(run)
        await reached.wait()
        task.cancel()
        return await task

    r = asyncio.run(main())
    assert r.summary["interrupted"] and not r.success
    assert 2.0 <= r.summary["sim_time_s"] < 10.0
    assert len(r.times) > 0 and r.times[-1] >= 2.0  # the trajectory of what ran is kept


def test_ctrl_c_stops_a_real_time_run_writes_it_and_exits_130(tmp_path):
    out = tmp_path / "r.json"
    proc = subprocess.Popen(
        [UUVNET, "run", "quick", "--speed", "2", "--json", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        line = proc.stderr.readline().decode()  # printed as the real-time run starts
        assert "real time" in line, line
        os.kill(proc.pid, signal.SIGINT)
        rc = proc.wait(timeout=60)
        rest = proc.stderr.read().decode()
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert rc == 130, rest
    summary = json.loads(out.read_text())  # the per-run results (model §10)
    assert summary["interrupted"] and summary["sim_time_s"] < 50.0


def test_realtime_options_that_contradict_each_other_exit_2():
    for argv in (["--driver", "simpy", "--realtime"], ["--realtime", "3", "--speed", "5"]):
        p = subprocess.run([UUVNET, "run", "quick", "-q", *argv], capture_output=True, text=True)
        assert p.returncode == 2 and "Traceback" not in p.stderr
        assert "--realtime" in p.stderr


# ------------------------------------------------------------ the order of one instant


class _Program(event_costs._Program):
    """Three activities and a timer that meet at the same instants: a log of who ran."""

    def __init__(self, log: list) -> None:
        super().__init__([])
        self.log = log
        self.flag = Signal(self.effects)
        self.activities = [self._a(), self._b(), self._c()]

    def _a(self):
        for k in range(3):
            yield Sleep(1.0)
            self.log.append(("a", self.clock.now, k))
            self.effects.after(0.0, lambda k=k: self.log.append(("timer", self.clock.now, k)))
        self.flag.succeed("go")

    def _b(self):
        value = yield self.flag
        self.log.append(("b", self.clock.now, value))
        first, _ = yield FirstOf(Sleep(1.0), Receive(timeout_s=5.0))
        self.log.append(("b", self.clock.now, first))

    def _c(self):
        for k in range(4):
            yield Sleep(1.0)
            self.log.append(("c", self.clock.now, k))


def _log_on(agenda, timeout) -> list:
    log: list = []
    program = _Program(log)
    Shell(0, program, agenda, timeout, lambda: None, Outbox(), event_costs._Telemetry()).start()
    return log


def test_equal_instants_run_in_the_same_order_on_both_agendas():
    env = simpy.Environment()
    a = _log_on(env, env.timeout)
    env.run(until=10)
    agenda = AsyncAgenda()
    b = _log_on(agenda, agenda.view(0).timeout)
    asyncio.run(agenda.run(agenda.event(), realtime=False))
    assert a == b and len(a) == 12
    assert ("b", 3.0, "go") in a and ("b", 4.0, 0) in a  # the sleep won the FirstOf


def test_negative_control_an_agenda_that_runs_an_instant_backwards_differs(monkeypatch):
    env = simpy.Environment()
    a = _log_on(env, env.timeout)
    env.run(until=10)
    agenda = AsyncAgenda()
    seq = iter(range(10**6, 0, -1))  # later entries of one instant first
    monkeypatch.setattr(agenda, "_seq", seq)
    b = _log_on(agenda, agenda.view(0).timeout)
    asyncio.run(agenda.run(agenda.event(), realtime=False))
    assert sorted(a) == sorted(b) and a != b


# ------------------------------------------------------------ per-event cost


def test_a_timeout_costs_at_most_6_python_calls_and_a_delivery_at_most_9():
    assert event_costs.plain_timeout() == pytest.approx(5.0, abs=0.05)  # the reference
    assert event_costs.shell_timeout() <= 6.0
    assert event_costs.shell_delivery() <= 9.0


def test_negative_control_a_wrapper_around_the_wake_is_counted(monkeypatch):
    plain = event_costs.shell_timeout(n=50)
    wake = Shell._wake

    def wrapped(self, entry):
        return wake(self, entry)

    monkeypatch.setattr(Shell, "_wake", wrapped)
    assert event_costs.shell_timeout(n=50) == pytest.approx(plain + 1, abs=0.05)
