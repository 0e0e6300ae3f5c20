"""Dynamic events of section 4.3 on small hand-built worlds (Algorithm 2, lines 13-18;
model §8): a hidden UUV that becomes audible, a broken root. The lost tree link is in
tests/sim/test_faults.py (the occlusion test)."""

from __future__ import annotations

import numpy as np
import pytest

from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.robot.membership import Membership
from uuvnet.robot.requests import Sleep
from uuvnet.sim.simulation import Simulation

HIDDEN = 8


def _hide(sim, u, until):
    """Plant a hiding place in the world's truth: every line of sight to u is blocked
    until ``until`` (sensing and messages both read it)."""
    m = sim.world.medium
    los, reach = m.los_blocked, m.reach

    def blocked(i, j):
        out = los(i, j)
        if sim.env.now < until:
            out = out | (np.asarray(i) == u) | (np.asarray(j) == u)
        return out

    def reaches(s, r, p0_db):
        return None if sim.env.now < until and u in (s, r) else reach(s, r, p0_db)

    m.los_blocked, m.reach = blocked, reaches
    sim.channel._reach = reaches  # the channel's unicast shortcut, bound at construction


@pytest.mark.parametrize("listen", [True, False])
def test_a_hidden_uuv_that_becomes_audible_is_taken_in(listen):
    """u8 is hidden at the start: it hears nobody and listens while it waits for the
    deepest first tree the fleet could build (model §8). Audible at t = 8 s, before that
    wait ends: it hears UUVs above P_thres it did not hear before and floods a stop at
    nominal power; the rebuild takes it in and it arrives, with no power raise.
    Negative control: a u8 that does not listen is taken in only later, by its power
    raise (the whole fleet then rebuilds at 110 dB)."""
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent)
    _hide(sim, HIDDEN, 8.0)
    if not listen:

        def deaf():
            yield Sleep(0.0)

        sim.agents[HIDDEN].detector._listen_outside = deaf
    r = sim.run()
    s = r.summary
    raised = [e for e in r.events if e.kind == "power_raised" and e.uuv == HIDDEN]
    seen = [e for e in r.events if e.kind == "newly_visible"]
    if listen:
        assert [e.uuv for e in seen] == [HIDDEN] and seen[0].t >= 8.0 and seen[0].data["heard"]
        stop = next(e for e in r.events if e.kind == "stop" and e.t == seen[0].t)
        assert stop.uuv == HIDDEN and stop.data["reason"] == "newly_visible"
        assert s["success"] and s["arrival_time_s"][HIDDEN] is not None
        assert HIDDEN in {u for edge in sim.trees[-1]["edges"] for u in edge}
        assert not [e for e in r.events if e.kind == "fault_detected"]
        assert not raised  # audible before its wait ended: nominal power throughout
    else:
        assert not seen and raised and raised[0].t > 8.0 + 2 * scenario.faults.ping_interval_s


def test_a_uuv_outside_the_tree_at_full_power_listens():
    """The other way in: a UUV that stays unheard raises its power to the maximum (each
    raise floods a stop nobody hears), then stays outside the tree and listens."""
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent)
    _hide(sim, HIDDEN, 1e9)
    r = sim.run()
    raised = [e.data["p0_db"] for e in r.events if e.kind == "power_raised" and e.uuv == HIDDEN]
    assert raised == [110.0, 120.0] == [110.0, scenario.faults.power_max_db]
    assert sim.agents[HIDDEN].detector.outside is not None  # listening, at full power
    assert r.summary["healthy_left_out"] == 1 and r.summary["arrival_time_s"][HIDDEN] is None


@pytest.mark.parametrize(("approach", "kind"), [("discard", "dead"), ("waypoint", "static_beacon")])
def test_a_broken_root_is_replaced_and_the_rest_gather(approach, kind):
    """The root (u11) breaks at t = 3 s, in either approach: a UUV that detects it floods
    a stop naming itself root (the lowest id wins when several do), every healthy UUV
    gathers at the new root. With detection off (the control) nobody notices."""
    fault = [{"time_s": 3.0, "kind": kind, "uuvs": [11]}]
    for detection in (True, False):
        overrides = {"faults.approach": approach, "faults.schedule": fault,
                     "faults.detection": detection, "run.t_max_s": 300.0}  # fmt: skip
        scenario, path = load_scenario_with_path("quick", overrides)
        sim = Simulation(scenario, 1, base_dir=path.parent)
        r = sim.run()
        s = r.summary
        if not detection:
            assert not s["success"]
            continue
        detected = [e for e in r.events if e.kind == "fault_detected"]
        assert {e.data["faulty"] for e in detected} == {11}
        new_roots = {a.root for a in sim.agents if a.alive and a.id != 11}
        assert len(new_roots) == 1 and 11 not in new_roots
        first = min(detected, key=lambda e: e.t)
        assert new_roots == {first.uuv} or min(e.uuv for e in detected) in new_roots
        assert s["success"] and s["root"] in new_roots and s["healthy_left_out"] == 0
        assert s["n_arrived"] == 11


@pytest.mark.parametrize("probe", [True, False])
def test_a_child_that_breaks_before_its_report_does_not_hold_the_tree(probe):
    """u7 accepts u6 as its parent, then dies at the instant it would send its subtree
    report: u6's convergecast would wait for that report for good (and the root's start
    flood with it). u6 probes its unreported children while the tree is built, confirms
    u7 and the fleet rebuilds without it. Negative control: a u6 that never probes."""
    scenario, path = load_scenario_with_path("quick", {"run.t_max_s": 120.0})
    sim = Simulation(scenario, 1, base_dir=path.parent)
    broken = sim.agents[7]

    def die(*_args, **_kw):
        sim.faulty[7] = "dead"
        sim.world.break_uuv(7, "dead")
        broken.crash()
        sim.channel.disable(7)

    broken._send_report = die
    if not probe:

        class NeverProbes(Membership):
            def probing(self, member):
                return True  # as if a probe were always out: none is started

        u6 = sim.agents[6]  # its parts hold its membership too (robot/detector, journey)
        u6.members = u6.detector.members = u6.travel.members = NeverProbes(me=6)
    r = sim.run()
    s = r.summary
    if probe:
        assert s["success"] and s["healthy_left_out"] == 0
        assert [(e.uuv, e.data["faulty"]) for e in r.events if e.kind == "fault_detected"][0] == (
            6,
            7,
        )
        assert sim.trees[0]["epoch"] >= 1  # the first tree that stood was the rebuilt one
    else:
        assert not s["success"] and not sim.trees


def _run_scenario(name: str, seed: int, t_max_s: float, disable: str | None):
    """One run of a shipped scenario; ``disable`` names a detector rule switched off in
    every agent (the negative control: it then does nothing and answers False)."""
    sc, path = load_scenario_with_path(name, {"run.t_max_s": t_max_s})
    sim = Simulation(sc, seed=seed, base_dir=path.parent, record_trajectory=False)
    if disable is not None:
        for a in sim.agents:
            setattr(a.detector, disable, lambda *args: False)
    return sim.run()


@pytest.mark.parametrize("recheck", [True, False])
def test_a_split_fleet_heals_when_the_sides_hear_each_other(recheck):
    """moving-obstacle, seed 46: the sphere cuts the root u49 from its child u0; u49
    confirms u0 faulty while u3 (on u0's side) confirms u49 faulty, and two trees stand
    in one epoch (no UUV hears both stops). Once the sphere has passed, a UUV that hears
    a member it holds faulty pings it, the member refutes, and a stop takes it back
    (the refutation travels back, the stop that named it is flooded again with its
    alive claim, and the two trees' stops merge): one tree, every UUV arrives. Negative
    control: without the recheck the two trees never meet."""
    r = _run_scenario("moving-obstacle", 46, 400.0, None if recheck else "_recheck_faulty")
    split = [e for e in r.events if e.kind == "stop" and e.data["epoch"] == 1]
    assert {e.uuv for e in split} >= {3, 49}  # the two concurrent detections
    healed = [e for e in r.events if e.kind == "stop" and e.data["epoch"] >= 2]
    if recheck:
        assert healed and r.summary["success"] and r.summary["healthy_left_out"] == 0
    else:
        assert not healed and not r.summary["success"] and r.summary["healthy_left_out"] > 0


@pytest.mark.parametrize("merge", [True, False])
def test_two_roots_in_one_epoch_merge_into_one_tree(merge):
    """quick, seed 1: the root u11 dies at t = 3 s and both of its children, u2 and u6,
    detect it in the same instant, each flooding a stop that proposes itself: two trees
    would stand in one epoch. A hop count from the other root's tree is the evidence: a
    stop merges them under the lower root. Negative control: ignoring it leaves two
    rendezvous points and the fleet split."""
    sc, path = load_scenario_with_path("quick", {"run.t_max_s": 200.0})
    sim = Simulation(sc, seed=1, base_dir=path.parent, record_trajectory=False)
    if not merge:
        for a in sim.agents:
            a._two_roots = lambda *args: False

    def both_detect():
        yield sim.env.timeout(3.0)
        sim.faulty[11] = "dead"
        sim.world.break_uuv(11, "dead")
        sim.on_board(11, lambda: sim.agents[11].crash())
        sim.channel.disable(11)
        dead = frozenset({11})  # each confirmed it (Detector.fault_detected), then stops
        sim.on_board(2, lambda: sim.agents[2].initiate_stop("probe of u11", dead, root=2))
        sim.on_board(6, lambda: sim.agents[6].initiate_stop("probe of u11", dead, root=6))

    sim.env.process(both_detect())
    r = sim.run()
    proposals = {e.uuv for e in r.events if e.kind == "stop" and e.data["epoch"] == 1}
    assert proposals >= {2, 6}
    roots = {e.uuv for e in r.events if e.kind == "rendezvous"}
    merges = [e for e in r.events if e.kind == "stop" and e.data["reason"] == "two roots"]
    if merge:
        assert merges and r.summary["success"] and r.summary["healthy_left_out"] == 0
        assert roots == {2}
    else:
        # two trees, one epoch: each root's tree reaches UUVs of the other, which it
        # never gets reports of (the root waits on a tree it knows partial), or two
        # rendezvous points; never one fleet
        assert not merges and not r.summary["success"] and roots <= {2, 6}
