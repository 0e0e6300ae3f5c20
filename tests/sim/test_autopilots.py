"""The fleet-wide autopilot pass (uuvnet.sim.autopilots) in the world: wake reasons by hand,
and runs identical to the per-tick loop."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from test_world import make_world

import uuvnet.sim.autopilots
import uuvnet.sim.simulation
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.physics.frames import sensor_offsets
from uuvnet.robot.agent import UUVAgent
from uuvnet.robot.autopilot import AutopilotLaw
from uuvnet.robot.journey import Journey
from uuvnet.robot.requests import AUTOPILOT
from uuvnet.sim.autopilots import Autopilots
from uuvnet.sim.shell import Shell
from uuvnet.sim.simulation import Simulation


def _law(memory: int = 4) -> AutopilotLaw:
    return AutopilotLaw.from_offsets(sensor_offsets(1.0), beta=10.0, s_max=2.0, memory=memory)


def _wakes(world, uuv: int) -> list:
    return [w for u, w in world.woken if u == uuv and w is not None]


def _until_woken(world, uuv: int = 0, ticks: int = 200):
    """Tick until the autopilot of ``uuv`` wakes it: (ticks taken, its Wake)."""
    world.woken.clear()
    for k in range(1, ticks + 1):
        world.tick()
        got = _wakes(world, uuv)
        if got:
            assert len(got) == 1
            return k, got[0]
    raise AssertionError("the autopilot never woke")


def test_reached_wakes_above_p_e_after_closing_in():
    """A follower 10 m from a still emitter closes in and wakes when its mean reading
    exceeds P_e (88 dB, about 4 m), halted, with that tick's readings and its last
    ``memory`` moves, each down the gradient (+x)."""
    pos = np.array([[40.0, 50.0, 50.0], [50.0, 50.0, 50.0]])
    env, world, signal = make_world(pos, sigma=0.5)
    assert world.bodies[0].autopilot(1, 88.0, _law(memory=3)) is AUTOPILOT
    ticks, wake = _until_woken(world)
    assert wake.reason == "reached" and float(wake.readings.mean()) > 88.0
    assert wake.ticks == ticks - 1 >= 8 and len(wake.moves) == 3  # the last three moves
    gap = float(np.linalg.norm(world.positions[1] - world.positions[0]))
    assert 2.0 < gap < 6.0 and signal.mean_power(gap, 100.0) > 86.0
    for direction, speed in wake.moves:
        assert direction[0] > 0.9 and 0.0 < speed <= 2.0
    assert world.speed[0] == 0.0 and world.bodies[0].speed == 0.0
    assert not world.bodies[0].engaged
    before = world.positions[0].copy()
    world.tick()
    np.testing.assert_array_equal(world.positions[0], before)  # it stays halted


def test_lost_wakes_when_the_target_is_occluded():
    """Behind a sphere the target is not detected (model §2): lost at the first tick,
    with no readings and no moves."""
    pos = np.array([[30.0, 50.0, 50.0], [70.0, 50.0, 50.0]])
    env, world, signal = make_world(pos, spheres=[((50.0, 50.0, 50.0), 8.0)])
    world.bodies[0].autopilot(1, 200.0, _law())
    ticks, wake = _until_woken(world)
    assert ticks == 1
    assert wake.reason == "lost" and wake.readings is None
    assert wake.moves == () and wake.ticks == 0


def test_budget_wakes_after_that_many_moves_and_a_command_takes_over():
    pos = np.array([[40.0, 50.0, 50.0], [50.0, 50.0, 50.0]])
    env, world, signal = make_world(pos, sigma=0.5)
    world.bodies[0].autopilot(1, 200.0, _law(memory=8), budget=3)
    ticks, wake = _until_woken(world)
    assert ticks == 4  # three moves, woken at the fourth sample
    assert wake.reason == "budget" and wake.ticks == 3 and len(wake.moves) == 3
    assert wake.readings is not None
    np.testing.assert_allclose(world.path_length[0], 3 * 2.0 * world.dt, rtol=1e-9)  # s_max
    # withdrawn before it wakes: the command wins and the autopilot never wakes it
    world.bodies[0].autopilot(1, 200.0, _law())
    world.bodies[0].command((0.0, 1.0, 0.0), 1.0)
    start = world.positions[0].copy()
    world.woken.clear()
    for _ in range(5):
        world.tick()
    assert not _wakes(world, 0)
    np.testing.assert_allclose(world.positions[0] - start, [0.0, 5 * world.dt, 0.0], atol=1e-9)


class PerTickJourney(Journey):
    """The reference: the journey resumes every tick and follows the gradient itself
    (``Steering.steer``, the scalar ``GradientEstimator.step`` path), sensing the same
    emitter the autopilot samples, as before the autopilot existed."""

    def _follow(self, target: int, moves):
        detected = False
        while True:
            yield self.body.sense((target,))
            readings = self.body.latest.get(target)
            if readings is None:
                return None, detected
            detected = True
            st = self.steering.steer(readings, self.p_e_for(target))  # eqs 6, 10-17
            if st.above:
                self.body.halt()  # as the autopilot does when it wakes
                return readings, detected
            self.body.command(st.direction, st.speed)
            moves.record(st.direction, st.speed)


class PerTickAgent(UUVAgent):
    """A UUV whose journey is the per-tick reference (:class:`PerTickJourney`)."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.travel = PerTickJourney(self, self.detector)  # before any activity starts


def _run(name: str, seed: int, agent_cls, monkeypatch, overrides=None, wakes=False):
    """One run with ``agent_cls`` as every UUV's software; with the number of agent steps
    (and, with ``wakes``, the autopilot wake reasons)."""
    scenario, path = load_scenario_with_path(name, overrides or {})
    steps = [0]
    reasons: Counter[str] = Counter()
    with monkeypatch.context() as m:
        tick = Autopilots.tick

        def counted(self, *args):
            out = tick(self, *args)
            reasons.update(w.reason for _, w in out)
            return out

        m.setattr(Autopilots, "tick", counted)
        m.setattr(uuvnet.sim.simulation, "UUVAgent", agent_cls)
        wake = Shell._wake

        def counted_wake(self, entry):  # one agent step (a resumed activity)
            steps[0] += 1
            wake(self, entry)

        m.setattr(Shell, "_wake", counted_wake)
        sim = Simulation(scenario, seed, base_dir=path.parent)
        result = sim.run()
    assert all(type(a) is agent_cls for a in sim.agents)
    want = PerTickJourney if issubclass(agent_cls, PerTickAgent) else Journey
    assert all(type(a.travel) is want for a in sim.agents)
    return (result, steps[0], reasons) if wakes else (result, steps[0])


@pytest.mark.parametrize(
    ("name", "seed", "overrides"),
    [
        ("quick", 0, None),
        ("quick", 3, None),
        ("paper", 0, None),
        ("quick", 1, {"obstacles.n_spheres": 12}),
        # a dead target: lost wakes, backtracking, listening, detection and a rebuild
        ("quick", 1, {"faults.schedule": [{"time_s": 2.0, "kind": "dead", "uuvs": [7]}]}),
        ("paper-discard", 0, None),
        ("paper-waypoint", 0, None),  # waypoints: unanswered requests, static beacons
    ],
)
def test_same_trajectory_as_the_per_tick_loop(name, seed, overrides, monkeypatch):
    """Engaged autopilots reproduce the per-tick journey exactly: same positions at every
    tick, same events at the same times, while the agents are stepped far less often."""
    ref, ref_steps = _run(name, seed, PerTickAgent, monkeypatch, overrides)
    new, new_steps, reasons = _run(name, seed, UUVAgent, monkeypatch, overrides, wakes=True)
    assert reasons["reached"] >= 10
    if name == "paper-discard" or (overrides and "faults.schedule" in overrides):
        assert reasons["lost"] >= 1  # the comparison covers the lost-signal branch
    assert ref.summary["success"] and new.summary["success"]
    np.testing.assert_array_equal(new.trajectory, ref.trajectory)
    np.testing.assert_array_equal(new.status, ref.status)
    assert [(e.t, e.kind, e.uuv) for e in new.events] == [(e.t, e.kind, e.uuv) for e in ref.events]
    assert new.summary["rendezvous_time_s"] == ref.summary["rendezvous_time_s"]
    assert new_steps < 0.9 * ref_steps  # asleep while moving


def test_negative_control_a_different_law_changes_the_trajectory(monkeypatch):
    """The comparison above can fail: a reference whose law differs in one gain (beta
    +1 %) gives another trajectory."""

    class Slower(PerTickAgent):
        def __init__(self, *a, **kw):
            super().__init__(*a, **kw)
            self.steering.gradient.beta *= 1.01

    ref, _ = _run("quick", 0, Slower, monkeypatch)
    new, _ = _run("quick", 0, UUVAgent, monkeypatch)
    assert ref.trajectory.shape != new.trajectory.shape or not np.array_equal(
        ref.trajectory, new.trajectory
    )


def _slot_run(monkeypatch, slots: int, shared: bool = False):
    """The dead-target quick run (lost wakes and backtracking) with ``slots`` move-log
    slots at the start; ``shared``: a planted fault, every UUV logs into slot 0."""
    monkeypatch.setattr(uuvnet.sim.autopilots, "INITIAL_LOG_SLOTS", slots)
    if shared:
        monkeypatch.setattr(
            Autopilots,
            "_take_slot",
            lambda self, uuv: self.slot.__setitem__(uuv, 0),
        )
        monkeypatch.setattr(Autopilots, "_release_slot", lambda self, uuv: None)
    sc, path = load_scenario_with_path(
        "quick", {"faults.schedule": [{"time_s": 2.0, "kind": "dead", "uuvs": [7]}]}
    )
    sim = Simulation(sc, seed=1, base_dir=path.parent)
    engaged: list[int] = []
    sim.world.tick_hooks.append(lambda t: engaged.append(int(sim.world._autopilots.on.sum())))
    result = sim.run()
    return result, sim.world._autopilots, max(engaged)


def test_move_log_slots_are_held_only_while_engaged(monkeypatch):
    """One starting slot (the pool doubles and slots are reused) gives exactly the run
    of one slot per UUV; the pool ends no larger than needed and every slot is free."""
    ref, ref_aps, _ = _slot_run(monkeypatch, 10**6)
    new, aps, most = _slot_run(monkeypatch, 1)
    np.testing.assert_array_equal(new.trajectory, ref.trajectory)
    assert [(e.t, e.kind, e.uuv) for e in new.events] == [(e.t, e.kind, e.uuv) for e in ref.events]
    assert len(ref_aps.log_dir) == ref.summary["n_uuvs"]
    assert most <= len(aps.log_dir) <= 2 * (most + 1)  # grown as far as engagements asked
    assert sorted(aps._free + aps.slot[aps.slot >= 0].tolist()) == list(range(len(aps.log_dir)))
    assert (aps.slot[~aps.on] == -1).all()  # no slot kept by a UUV that is not engaged


def test_move_log_slot_comparison_catches_shared_slots(monkeypatch):
    """Negative control: UUVs writing their moves into one shared slot backtrack along
    each other's moves, and the run differs."""
    ref, *_ = _slot_run(monkeypatch, 10**6)
    bad, *_ = _slot_run(monkeypatch, 1, shared=True)
    assert not np.array_equal(bad.trajectory, ref.trajectory) or [
        (e.t, e.kind, e.uuv) for e in bad.events
    ] != [(e.t, e.kind, e.uuv) for e in ref.events]
