"""Faults (section 4.3): local detection, the discard and waypoint approaches, stop merge.

The fleet is `quick` seed 1, whose tree has u7 (parent u6) with three leaf children
u8, u9, u10; u7 breaks at t = 2 s, after the tree is built and before it moves.
"""

from __future__ import annotations

import numpy as np
import pytest

import uuvnet
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.core.observe import UUVStatus
from uuvnet.sim.simulation import Simulation

BROKEN = 7


def run_fault(approach: str, kind: str):
    overrides = {
        "faults.approach": approach,
        "faults.schedule": [{"time_s": 2.0, "kind": kind, "uuvs": [BROKEN]}],
    }
    scenario, path = load_scenario_with_path("quick", overrides)
    sim = Simulation(scenario, 1, base_dir=path.parent)
    return sim, sim.run()


def kinds(result, kind):
    return [e for e in result.events if e.kind == kind]


def test_tree_under_test_has_the_expected_shape():
    sim, _ = run_fault("waypoint", "static_beacon")
    first = dict(sim.trees[0]["edges"])
    assert first[BROKEN] == 6 and {first[u] for u in (8, 9, 10)} == {BROKEN}


def test_waypoint_approach_uses_the_static_beacon_and_never_rebuilds():
    sim, r = run_fault("waypoint", "static_beacon")
    s = r.summary
    assert s["success"] and s["rebuilds"] == 0
    assert s["arrival_time_s"][BROKEN] is None
    assert all(s["arrival_time_s"][u] is not None for u in range(12) if u not in (BROKEN, 11))
    detected = kinds(r, "fault_detected")
    assert {e.data["faulty"] for e in detected} == {BROKEN}
    hows = {e.uuv: e.data["how"] for e in detected}
    assert hows[6] == "missed_ping_acks"  # its parent, by pings
    assert {hows[u] for u in (8, 9, 10)} == {"no_encounter_reply"}  # its children
    # the parent dropped u7 from its wait list and told the root (4.3.2)
    assert BROKEN in sim.agents[6].waypoints and BROKEN in sim.agents[11].waypoints
    # the children went on from u7 to u6: they encountered u6 after detecting u7
    met_u6 = {e.uuv: e.t for e in kinds(r, "encounter") if e.data["target"] == 6}
    assert all(met_u6[u] > next(e.t for e in detected if e.uuv == u) for u in (8, 9, 10))


@pytest.mark.parametrize("kind, how", [("dead", "lost_signal"), ("static_beacon", "missed")])
def test_discard_approach_rebuilds_without_the_faulty_uuv(kind, how):
    sim, r = run_fault("discard", kind)
    s = r.summary
    assert s["success"] and s["rebuilds"] >= 1
    assert any(e.data["how"].startswith(how) for e in kinds(r, "fault_detected"))
    # every healthy UUV ended in the same epoch, which knows u7 as faulty
    epochs = {a.epoch for a in sim.agents if a.alive}
    assert len(epochs) == 1 and epochs.pop() == s["rebuilds"]
    assert all(a.faulty == frozenset({BROKEN}) for a in sim.agents if a.alive)
    rebuilt = sim.trees[-1]
    assert BROKEN not in {u for edge in rebuilt["edges"] for u in edge}
    assert rebuilt["bfs_hops_match_networkx"]


def test_concurrent_stops_merge_into_one_epoch():
    """Two UUVs flood stops at once with different news: everyone converges."""
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent)

    def trigger():
        yield sim.env.timeout(6.0)
        sim.agents[2].initiate_stop("a", faulty=frozenset({10}))
        sim.agents[9].initiate_stop("b", faulty=frozenset({3}))

    sim.env.process(trigger())
    sim.run()
    assert len({a.epoch for a in sim.agents}) == 1
    assert {a.faulty for a in sim.agents} == {frozenset({3, 10})}
    root = sim.agents[11]
    assert not {3, 10} & set(root.descendants)


def test_fault_free_runs_ping_but_detect_nothing():
    """Detection runs in every scenario (a fleet cannot know that faults will come): a
    fault-free run pings and finds no fault; with detection off nobody pings."""
    r = uuvnet.run("quick", seed=1)
    assert r.success and r.summary["messages_sent"]["ping"] > 0
    assert not [e for e in r.events if e.kind == "fault_detected"]
    off = uuvnet.run("quick", seed=1, overrides={"faults.detection": False})
    assert off.summary["messages_sent"]["ping"] == 0


def test_broken_uuvs_are_red_in_the_status_after_their_fault():
    _, r = run_fault("waypoint", "static_beacon")
    k = int(np.searchsorted(r.times, 2.0 + 1e-9))
    beacon = int(UUVStatus.BEACON)
    assert (r.status[k:, BROKEN] == beacon).all() and (r.status[: k - 1, BROKEN] != beacon).all()


def test_discard_with_a_split_fleet_raises_power_until_every_healthy_uuv_arrives():
    """paper-discard: 25 of 50 dead at t = 20 s usually split the fleet (model §9); the
    UUVs left out of the rebuilt tree raise their power and everyone rebuilds."""
    r = uuvnet.run("paper-discard", seed=0, record_trajectory=False)
    s = r.summary
    assert s["success"] and s["n_healthy"] == 25
    assert s["n_connected"] == s["n_arrived"] == 25  # the root and all 24 others
    assert s["power_raises"] >= 1 and s["final_p0_db"] > 100.0
    assert s["final_p0_db"] <= 120.0  # power_max_db
    raised = [e for e in r.events if e.kind == "power_raised"]
    stops = [e for e in r.events if e.kind == "stop"]
    assert raised and all(any(st.uuv == e.uuv and st.t == e.t for st in stops) for e in raised)
    # the last tree spans every healthy UUV and none of the dead
    last = r.tree_edges[-1]
    members = {u for edge in last["edges"] for u in edge}
    dead = {int(u) for u in s["faulty"]}
    assert not members & dead and len(members) == 25


def test_paper_waypoint_seed_0_reaches_rendezvous_through_the_static_beacons():
    r = uuvnet.run("paper-waypoint", seed=0, record_trajectory=False)
    s = r.summary
    assert s["success"] and s["rebuilds"] == 0 and s["n_arrived"] == 25
    beacons = {int(u) for u, kind in s["faulty"].items() if kind == "static_beacon"}
    assert len(beacons) == 25
    # the local tests (pings, missing encounter replies) never accuse a healthy UUV; the
    # patience rule may (docs/protocol.md), but here that did not stop the rendezvous
    direct = {
        e.data["faulty"]
        for e in r.events
        if e.kind == "fault_detected" and e.data["how"] != "patience"
    }
    assert direct and direct <= beacons
