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
from uuvnet.robot import detector as detector_module
from uuvnet.robot import epochs
from uuvnet.robot.detector import Detector
from uuvnet.robot.membership import Membership
from uuvnet.robot.tree import TreeState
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
    # detected once, from evidence: by a child whose requests it heard at encounter
    # range and never answered, or by its parent's probes (direct, indirect, suspicion)
    # (two children may reach it in the same tick and both name it)
    d = s["detections"][BROKEN]
    assert d["waypoint"] and all(e.data["waypoint"] for e in detected)
    evidence = {(8, "encounter"), (9, "encounter"), (10, "encounter"), (6, "probe")}
    assert {(e.uuv, e.data["how"]) for e in detected} <= evidence
    assert len({e.t for e in detected}) == 1  # the first named it for the others
    assert d["latency_s"] >= sim.scenario.faults.missed_acks * sim.timeouts.encounter_timeout_s
    # the parent dropped u7 from its wait list and told the root (4.3.2)
    assert BROKEN in sim.agents[6].waypoints and BROKEN in sim.agents[11].waypoints
    # a waypoint learnt once is known to the movers that follow: the other children of
    # u7 never rediscover it, and all encountered u6 after its detection
    t_detect = min(e.t for e in detected)
    met_u6 = {e.uuv: e.t for e in kinds(r, "encounter") if e.data["target"] == 6}
    assert all(met_u6[u] > t_detect for u in (8, 9, 10))
    assert s["healthy_left_out"] == 0 and s["false_detections"] == 0


@pytest.mark.parametrize("deepest_first", [True, False])
def test_faulty_uuv_below_a_faulty_uuv_is_completed_without_a_timer(deepest_first, monkeypatch):
    """u7 and its leaf child u8 both static: nobody will ever meet u8, so u6 completes
    its wait list from probes of its deepest pending descendant (direct, then down the
    tree, then the suspicion), no timer, no rebuild (u6, or the root u11 above it, which
    waits for u8 too). Negative control: UUVs that probe only their children and the UUVs
    they hear still wait for u8 at t_max = 150 s, five times what the rule needs (31 s).
    (Only a reading of u8 that noise lifts above P_thres makes u6 probe it then: with the
    one-reading encounter test that happened at 219 s, so t_max is no longer 300 s.)"""
    overrides = {
        "faults.approach": "waypoint",
        "faults.schedule": [{"time_s": 2.0, "kind": "static_beacon", "uuvs": [BROKEN, 8]}],
        "run.t_max_s": 150.0,
    }
    scenario, path = load_scenario_with_path("quick", overrides)
    sim = Simulation(scenario, 1, base_dir=path.parent)
    if not deepest_first:
        monkeypatch.setattr(
            TreeState, "watched", lambda self, pending, loud, *_: pending & (self.children | loud)
        )
    s = sim.run().summary
    if deepest_first:
        assert s["success"] and s["rebuilds"] == 0
        assert set(s["detections"]) == {BROKEN, 8}
        assert s["detections"][8]["by"] in (6, 11) and s["detections"][8]["how"] == "probe"
        assert "waypoint_patience_s" not in type(scenario.faults).model_fields
    else:
        assert not s["success"] and 6 in s["not_arrived"]


@pytest.mark.parametrize("kind", ["dead", "static_beacon"])
def test_discard_approach_rebuilds_without_the_faulty_uuv(kind):
    sim, r = run_fault("discard", kind)
    s = r.summary
    assert s["success"] and s["rebuilds"] >= 1
    assert {e.data["faulty"] for e in kinds(r, "fault_detected")} == {BROKEN}
    # every healthy UUV ended in the same epoch, which knows u7 as faulty
    epochs = {a.epoch for a in sim.agents if a.alive}
    assert len(epochs) == 1
    assert all(a.faulty == frozenset({BROKEN}) for a in sim.agents if a.alive)
    rebuilt = sim.trees[-1]
    assert BROKEN not in {u for edge in rebuilt["edges"] for u in edge}
    assert rebuilt["bfs_hops_match_networkx"]


def _break(sim, uuvs, t):
    def go():
        yield sim.env.timeout(t)
        for u in uuvs:
            sim.faulty[u] = "dead"
            sim.world.break_uuv(u, "dead")
            sim.on_board(u, sim.agents[u].crash)
            sim.channel.disable(u)

    sim.env.process(go())


@pytest.mark.parametrize("merge", [True, False])
def test_two_uuvs_detecting_different_faults_at_once_converge_on_one_tree(merge):
    """u3 and u10 die; u2 and u9 flood stops for them at the same instant. Negative
    control: UUVs that adopt a newer stop as it is, never merging, do not converge."""
    scenario, path = load_scenario_with_path("quick", {"run.t_max_s": 150.0})
    sim = Simulation(scenario, 1, base_dir=path.parent)
    _break(sim, (3, 10), 5.9)
    if not merge:
        for a in sim.agents:
            a._on_stop = lambda msg, a=a: a._adopt(msg) if msg.epoch > a.epoch else None

    def trigger():
        yield sim.env.timeout(6.0)
        sim.on_board(2, lambda: sim.agents[2].initiate_stop("a", faulty=frozenset({10})))
        sim.on_board(9, lambda: sim.agents[9].initiate_stop("b", faulty=frozenset({3})))

    sim.env.process(trigger())
    s = sim.run().summary
    alive = [a for a in sim.agents if a.alive]
    converged = len({a.epoch for a in alive}) == 1 and {a.faulty for a in alive} == {
        frozenset({3, 10})
    }
    if not merge:
        assert not converged
        return
    assert converged
    assert not {3, 10} & set(sim.agents[11].tree.descendants)
    assert s["success"] and s["healthy_left_out"] == 0


def _wrong_stop_of_u10():
    """quick, seed 1: at t = 6 s u2 floods a stop naming the healthy u10 faulty."""
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent)

    def trigger():
        yield sim.env.timeout(6.0)
        sim.on_board(2, lambda: sim.agents[2].initiate_stop("wrong", faulty=frozenset({10})))

    sim.env.process(trigger())
    return sim, sim.run()


def test_falsely_accused_uuv_refutes_and_rejoins():
    """u2 floods a stop naming the healthy u10 faulty: u10 hears it, claims alive at a
    higher incarnation, the merge takes it back and it reaches the root."""
    sim, r = _wrong_stop_of_u10()
    s = r.summary
    assert any(e.kind == "refuted" and e.uuv == 10 for e in r.events)
    assert sim.agents[10].members.incarnation >= 1
    assert all(10 not in a.faulty for a in sim.agents)
    assert s["success"] and s["arrival_time_s"][10] is not None
    assert 10 in {u for edge in sim.trees[-1]["edges"] for u in edge}


def test_without_refutation_the_accused_uuv_stays_out():
    """Negative control: the same accusation with u10 unable to refute (its membership
    accepts claims about itself like any other) leaves it out of the rebuilt tree."""
    scenario, path = load_scenario_with_path("quick", {"run.t_max_s": 60.0})
    sim = Simulation(scenario, 1, base_dir=path.parent)

    class NoRefutation(Membership):
        def apply(self, update, now):
            if update.member != self.me:
                return Membership.apply(self, update, now)
            old = self.view.get(self.me)
            if old is None or update.rank > old.rank:
                self.view[self.me] = update  # accepted, never refuted
                return update
            return None

    u10 = sim.agents[10]  # its parts hold its membership too (robot/detector, journey)
    u10.members = u10.detector.members = u10.travel.members = NoRefutation(me=10)

    def trigger():
        yield sim.env.timeout(6.0)
        sim.on_board(2, lambda: sim.agents[2].initiate_stop("wrong", faulty=frozenset({10})))

    sim.env.process(trigger())
    sim.run()
    assert 10 not in {u for edge in sim.trees[-1]["edges"] for u in edge}


def _ping_share(result) -> float:
    sent = result.summary["messages_sent"]
    return sum(v for k, v in sent.items() if k.startswith("ping")) / sum(sent.values())


@pytest.mark.parametrize("rule", ["on", "no evidence", "no need"])
def test_fault_free_runs_probe_only_where_someone_waits(rule, monkeypatch):
    """Detection runs in every scenario (a fleet cannot know that faults will come), but a
    member is probed only when someone depends on it and its last evidence is old: in a
    fault-free run pings and their acks stay under 15 % of the messages, and nothing is
    confirmed. Negative controls: with every member stale (no evidence from messages or
    motion), or with every pending child and heard UUV watched (no need rule), the probes
    come back over the guarantee's 15 %. With detection off nobody pings."""
    if rule == "no evidence":
        monkeypatch.setattr(Membership, "stale", lambda self, member, now, *_: True)
    elif rule == "no need":
        every = lambda self, pending, loud, *_: set(pending & (self.children | loud))  # noqa: E731
        monkeypatch.setattr(TreeState, "watched", every)
    runs = [uuvnet.run("quick", seed=s, record_trajectory=False) for s in (1, 2)]
    shares = [_ping_share(r) for r in runs]
    if rule != "on":
        assert min(shares) > 0.15
        return
    assert max(shares) <= 0.15
    for r in runs:
        s = r.summary
        assert s["success"] and not s["detections"] and s["rebuilds"] == 0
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
    detected = {e.data["faulty"] for e in r.events if e.kind == "fault_detected"}
    assert detected and s["healthy_left_out"] == 0


def _occlude(sim, pair, t0, t1):
    """Plant an occlusion in the world's truth: the line of sight between ``pair`` is
    blocked from t0 to t1 (sensing and messages both read it)."""
    medium = sim.world.medium
    los = medium.los_blocked
    a, b = pair

    def blocked(i, j):
        out = los(i, j)
        if t0 <= sim.env.now < t1:
            i, j = np.asarray(i), np.asarray(j)
            out = out | (((i == a) & (j == b)) | ((i == b) & (j == a)))
        return out

    reach = medium.reach

    def reaches(sender, receiver, p0_db):  # the unicast fast path
        if t0 <= sim.env.now < t1 and {sender, receiver} == {a, b}:
            return None
        return reach(sender, receiver, p0_db)

    medium.los_blocked = blocked
    medium.reach = reaches
    sim.channel._reach = reaches  # the channel's unicast shortcut, bound at construction


@pytest.mark.parametrize("indirect", [3, 0])
def test_a_uuv_occluded_for_several_probe_periods_is_not_declared_faulty(indirect, monkeypatch):
    """u6 and its child u7 lose their line of sight for 12 s (six probe periods) while
    u7 waits for its children: u6's direct probes fail, the indirect probes through a
    neighbour that hears u7 succeed, so nobody is declared faulty; the tree link is lost
    while both stand (Algorithm 2, lines 13-18): u6 stops the fleet and the rebuilt tree
    goes around the occlusion. The negative control (indirect_probes = 0, and the
    accusation not passed on: no path but the direct one) shows the test can fail: u7
    is then declared faulty."""
    if not indirect:
        monkeypatch.setattr(detector_module, "ACCUSATION_HOPS", 0)
    scenario, path = load_scenario_with_path("quick", {"faults.indirect_probes": indirect})
    sim = Simulation(scenario, 1, base_dir=path.parent)
    _occlude(sim, (6, BROKEN), 1.6, 13.6)
    r = sim.run()
    declared = {e.data["faulty"] for e in kinds(r, "fault_detected")}
    if indirect:
        assert not declared and r.success and r.summary["healthy_left_out"] == 0
        assert r.summary["messages_sent"]["ping_req"] > 0  # the indirect path was used
        lost = kinds(r, "link_lost")
        assert [(e.uuv, e.data["peer"]) for e in lost] == [(6, BROKEN)]
        stop = next(e for e in kinds(r, "stop") if e.uuv == 6)
        assert stop.data["reason"] == f"lost_link u{BROKEN}" and stop.t < 13.6
        rebuilt = next(t for t in sim.trees if t["epoch"] >= 1)
        assert (BROKEN, 6) not in {tuple(e) for e in rebuilt["edges"]}
    else:
        assert BROKEN in declared


@pytest.mark.parametrize("refute", [True, False])
def test_a_healthy_uuv_named_a_waypoint_refutes_and_is_taken_back(refute):
    """u9 (healthy) names its healthy parent u7 a waypoint as if u7 had not answered:
    u7 hears the announcement, claims alive at a higher incarnation, and every UUV drops
    the claim; u7's descendants are waited for and it reaches the root. Negative control:
    a u7 that cannot refute stays a waypoint for the UUVs that heard the claim."""
    overrides = {"faults.approach": "waypoint"}
    scenario, path = load_scenario_with_path("quick", overrides)
    sim = Simulation(scenario, 1, base_dir=path.parent)
    if not refute:

        class NoRefutation(Membership):
            def apply(self, update, now):
                return None if update.member == self.me else Membership.apply(self, update, now)

        u7 = sim.agents[BROKEN]  # its parts hold its membership too (robot/detector, journey)
        u7.members = u7.detector.members = u7.travel.members = NoRefutation(me=BROKEN)

    def trigger():
        yield sim.env.timeout(2.5)
        detected = sim.agents[9].detector.fault_detected
        sim.on_board(9, lambda: detected(BROKEN, "encounter", beacon=True))

    sim.env.process(trigger())
    r = sim.run()
    holders = [a.id for a in sim.agents if BROKEN in a.waypoints]
    if refute:
        assert any(e.kind == "refuted" and e.uuv == BROKEN for e in r.events)
        assert holders == [] and r.success
        assert r.summary["arrival_time_s"][BROKEN] is not None
    else:
        assert 9 in holders


def test_the_encounter_threshold_follows_the_emitters_power():
    """Section 4.3: a receiver scales P_e by the emitter's power (carried by its messages),
    so that encounters stay at epsilon while the neighbour range grows. Unit check on one
    agent: 10 dB louder, a 10 dB higher threshold; an emitter never heard, the nominal."""
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent, record_trajectory=False)
    a = sim.agents[3]
    p_e = a.params.p_e_db
    a.p0_of[5] = a.params.p0_db + 10.0
    assert a.p_e_for(5) == pytest.approx(p_e + 10.0)
    assert a.p_e_for(7) == pytest.approx(p_e)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_encounters_after_a_power_raise_stay_at_epsilon(sign, monkeypatch):
    """paper-discard seed 0 raises the fleet's power to 110 dB after the faults split it.
    Every encounter after the raise still happens within epsilon (1 m) of the target,
    as before it. Negative control: with the power offset's sign flipped (mover and target
    share the mistake, so no other test notices), the movers stop some 10 m short."""
    from uuvnet.robot import agent as agent_module

    if sign < 0:

        def flipped(self, emitter):
            p = self.params
            return p.p_e_db - (self.p0_of.get(emitter, p.p0_db) - p.p0_db)

        monkeypatch.setattr(agent_module.UUVAgent, "p_e_for", flipped)
    scenario, path = load_scenario_with_path("paper-discard", {"run.t_max_s": 400.0})
    r = Simulation(scenario, 0, base_dir=path.parent, record_trajectory=False).run()
    raised = min(e.t for e in r.events if e.kind == "power_raised")
    after = [
        e.data["distance_m"]
        for e in r.events
        if e.kind == "encounter" and e.t > raised + 5.0 and not e.data.get("waypoint")
    ]
    assert len(after) >= 10
    epsilon = scenario.fleet.epsilon_m
    if sign > 0:
        assert float(np.median(after)) < epsilon
    else:
        assert float(np.median(after)) > 3 * epsilon


def _isolated_uuv_world(tmp_path):
    """Three UUVs in open water (`quick`, no spheres): the root u2, u1 8 m from it (a
    neighbour: r_s = 10 m) and u0 22 m above it, which hears nobody at nominal power.
    u0 waits its isolation delay (model §8), raises its P0 to 110 dB (36.9 m of
    neighbour range) and floods a stop; the fleet rebuilds at 110 dB and both travel."""
    import json

    from uuvnet.sim.world_file import read_world

    doc = {
        "schema_version": 1,
        "scenario": "isolated",
        "scenario_hash": "",
        "seed": None,
        "p0_db": 100.0,
        "root": 2,
        "positions": [[30.0, 30.0, 52.0], [38.0, 30.0, 30.0], [30.0, 30.0, 30.0]],
        "rotations": [np.eye(3).tolist()] * 3,
    }
    file = tmp_path / "isolated.json"
    file.write_text(json.dumps(doc))
    overrides = {"fleet.n_uuvs": 3, "obstacles.n_spheres": 0, "run.t_max_s": 120.0}
    scenario, path = load_scenario_with_path("quick", overrides)
    return scenario, path, read_world(file, scenario)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_an_isolated_uuvs_power_raise_keeps_encounters_in_the_nominal_range(
    sign, monkeypatch, tmp_path
):
    """``UUVAgent.p_e_for`` end to end on a small fleet: after u0's raise to 110 dB every
    encounter stays within the nominal encounter range. By hand (eq 5, paper profile,
    sensors 1 m from the centre): with the centre 2 m from the emitter the six-sensor mean
    is at most (Pbar(1) + Pbar(3) + 4 Pbar(sqrt 5)) / 6 = (100 + 90.56 + 4 * 93.07) / 6 =
    93.81 dB at nominal power, 6.2 dB (15 standard deviations of a six-reading mean, sigma
    = 1 dB) below P_e = 100 dB, and less further out; at 110 dB readings and threshold
    both rise by 10 dB (P_e + P0_j - P0), so no encounter happens beyond 2 m. Negative
    control: with the offset's sign flipped (mover and target share the mistake: the run
    still succeeds) the threshold is 90 dB, which a 110 dB emitter reaches near 10 m
    (Pbar(10 m) = 80.45 dB at nominal power), and u0 stops there. Checked also by planting
    the flip in agent.py: the sign = 1 case then fails."""
    from uuvnet.robot import agent as agent_module

    if sign < 0:

        def flipped(self, emitter):
            p = self.params
            return p.p_e_db - (self.p0_of.get(emitter, p.p0_db) - p.p0_db)

        monkeypatch.setattr(agent_module.UUVAgent, "p_e_for", flipped)
    scenario, path, world = _isolated_uuv_world(tmp_path)
    r = Simulation(scenario, 0, base_dir=path.parent, world=world, record_trajectory=False).run()
    s = r.summary
    assert s["success"] and s["final_p0_db"] == pytest.approx(110.0)
    raised = min(e.t for e in r.events if e.kind == "power_raised")
    after = {
        e.uuv: e.data["distance_m"] for e in r.events if e.kind == "encounter" and e.t > raised
    }
    assert set(after) == {0, 1}  # both met the root after the raise
    if sign > 0:
        assert max(after.values()) < 2.0
    else:
        assert after[0] > 5.0


@pytest.mark.parametrize("told", [True, False])
def test_a_suspect_is_told_and_refutes_before_the_timeout(told, monkeypatch):
    """u7 suspects the healthy u3 at t = 2 s (as after an unanswered encounter request),
    with no message of its own due to u3: the accusation travels to u3 (a ping, the
    helpers' pings, an announcement passed on), u3 refutes at a higher incarnation and
    the refutation comes back before the suspicion's timeout: nobody is declared
    faulty. Negative control: a detector that does not tell the suspect (the suspicion
    rides only on whatever messages happen to go out) confirms u3."""
    if not told:
        monkeypatch.setattr(Detector, "_accuse", lambda self, member, tries, since: None)
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent)
    timeout = sim.agents[7].members.suspicion_timeout(3)

    def trigger():
        yield sim.env.timeout(2.0)
        sim.on_board(7, lambda: sim.agents[7].detector.raise_suspicion(3, "encounter"))

    sim.env.process(trigger())
    r = sim.run()
    refuted = [e.t for e in kinds(r, "refuted") if e.uuv == 3]
    cleared = [e.t for e in kinds(r, "suspicion_refuted") if e.uuv == 7 and e.data["member"] == 3]
    declared = {e.data["faulty"] for e in kinds(r, "fault_detected")}
    if not told:
        assert 3 in declared and r.summary["false_detections"] >= 1
        return
    assert refuted and cleared and refuted[0] < cleared[0] < 2.0 + timeout
    assert not declared and r.summary["false_detections"] == 0 and r.summary["rebuilds"] == 0
    assert r.success


@pytest.mark.parametrize("rule", ["take back", "merge"])
def test_a_stop_whose_only_reason_was_a_refuted_member_starts_no_further_epoch(rule, monkeypatch):
    """u2 floods a stop naming the healthy u10 faulty; u10 refutes as the stop reaches it.
    The refutation takes u10 back in the stop's own epoch (its alive claim replaces the
    fault in the stop the UUVs forward): one stop, one rebuild, u10 in the tree.
    Negative control: the old rule (a refutation merges into a new epoch) floods a
    second stop and rebuilds twice."""
    if rule == "merge":
        monkeypatch.setattr(epochs, "takes_back_only", lambda after, tree: False)
    sim, r = _wrong_stop_of_u10()
    stops = kinds(r, "stop")
    assert any(e.kind == "refuted" and e.uuv == 10 for e in r.events)
    assert r.success and r.summary["arrival_time_s"][10] is not None
    assert 10 in {u for edge in sim.trees[-1]["edges"] for u in edge}
    if rule == "merge":
        assert len(stops) >= 2 and max(a.epoch for a in sim.agents) >= 2
        return
    assert [e.data["reason"] for e in stops] == ["wrong"]
    assert {a.epoch for a in sim.agents} == {1} and r.summary["rebuilds"] == 1
    assert all(10 not in a.faulty for a in sim.agents)


@pytest.mark.parametrize("rule", ["nominal", "old"])
def test_a_root_falsely_confirmed_stays_the_root_once_it_refutes(rule, monkeypatch):
    """u2 confirms the healthy root u11 faulty and proposes itself (Detector.fault_detected
    does so for a faulty root); u11 refutes, and the fleet goes back to u11 (known a
    priori as the root) rather than to the proposal. Negative control: the old rule
    (the lowest proposed healthy root) ends on u2."""
    if rule == "old":

        def old(proposed, faulty, me, nominal=None):
            roots = [r for r in proposed if r not in faulty]
            return min(roots) if roots else me

        monkeypatch.setattr(epochs, "healthy_root", old)
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, 1, base_dir=path.parent)
    a2 = sim.agents[2]

    def trigger():
        yield sim.env.timeout(6.0)
        sim.on_board(2, lambda: a2.initiate_stop("wrong", faulty=frozenset({11}), root=2))

    sim.env.process(trigger())
    r = sim.run()
    assert any(e.kind == "refuted" and e.uuv == 11 for e in r.events)
    roots = {a.root for a in sim.agents}
    if rule == "old":
        assert roots == {2}
        return
    assert roots == {11} and sim.trees[-1]["root"] == 11 and r.success


class _Sent:
    """A modem that records what its agent sends (time, message)."""

    def __init__(self, modem, clock, log):
        self._modem, self._clock, self._log = modem, clock, log

    def send(self, msg):
        self._log.append((self._clock.now, msg))
        return self._modem.send(msg)

    def __getattr__(self, name):
        return getattr(self._modem, name)


@pytest.mark.parametrize("rule", ["scaled", "fixed"])
def test_evidence_thresholds_scale_with_the_loss_each_uuv_observes(rule, monkeypatch):
    """Discard approach, u7 a static beacon at t = 2 s: its children's encounter requests
    go unanswered. Every UUV starts with the record of a lossy channel (160 exchanges, 40
    unanswered: q = 0.2, LossMeter.need(2) = 5, need(1) = 5): a mover suspects u7 only
    after 5 unanswered requests in a row (2 on a clean record), and the suspicion gives
    u7 5 refutation windows (5 x 4 s) before the confirmation. Negative control: a
    fixed threshold (need = the base) suspects after 2, and confirms after 4 s."""
    from uuvnet.robot.loss import LossMeter

    if rule == "fixed":
        monkeypatch.setattr(LossMeter, "need", lambda self, base, alpha=0.0: base)
    overrides = {"faults.schedule": [{"time_s": 2.0, "kind": "static_beacon", "uuvs": [BROKEN]}]}
    scenario, path = load_scenario_with_path("quick", overrides)
    sim = Simulation(scenario, 1, base_dir=path.parent)
    log: list = []
    for a in sim.agents:
        a.loss.asked, a.loss.missed = 160, 40  # (the build's own exchanges barely move it)
        a.modem = _Sent(a.modem, a.clock, log)
    r = sim.run()
    suspected = [e for e in kinds(r, "suspected") if e.data["member"] == BROKEN]
    first = min(suspected, key=lambda e: e.t)
    assert first.data["how"] == "encounter"
    asked = [m for t, m in log if m.kind == "encounter" and m.sender == first.uuv
             and m.to == BROKEN and t < first.t]  # fmt: skip
    confirmed = min(e.t for e in kinds(r, "fault_detected") if e.data["faulty"] == BROKEN)
    need, windows = (5, 5) if rule == "scaled" else (2, 1)
    assert len(asked) == need
    assert confirmed >= first.t + windows * 4.0 - 1e-6
    assert r.success


@pytest.mark.parametrize("rule", ["lost link", "for ever"])
def test_a_child_reached_only_the_long_way_round_is_a_lost_link(rule, monkeypatch):
    """u6 and its child u7 lose their line of sight for 12 s, with no helper for the
    indirect probes (indirect_probes = 0): each suspicion of u7 reaches it only the long
    way round (the accusation passed on), u7 refutes, nobody is declared faulty; at
    missed_acks such suspicions in a row u6 takes their link as lost and rebuilds.
    Negative control: without that rule u6 suspects u7, and u7 refutes, until the
    occlusion ends (no rebuild while it lasts)."""
    if rule == "for ever":
        monkeypatch.setattr(Detector, "_refuted_unreached", lambda self, member, how: None)
    scenario, path = load_scenario_with_path("quick", {"faults.indirect_probes": 0})
    sim = Simulation(scenario, 1, base_dir=path.parent)
    _occlude(sim, (6, BROKEN), 1.6, 13.6)
    r = sim.run()
    assert not kinds(r, "fault_detected") and r.success
    refuted = [e.t for e in kinds(r, "refuted") if e.uuv == BROKEN]
    lost = [(e.uuv, e.data["peer"], e.t) for e in kinds(r, "link_lost")]
    if rule == "for ever":
        assert len(refuted) >= 2 and not [t for *_, t in lost if t < 13.6]
        return
    assert len(refuted) == scenario.faults.missed_acks
    assert [(u, p) for u, p, _ in lost] == [(6, BROKEN)] and lost[0][2] < 13.6


def _announced_in_a_crowd(copies: int, monkeypatch) -> int:
    """quick, ball deployment (every UUV hears every other): u0 accuses u5 (passed on 4
    hops), u5 refutes; the announcements sent, with PASS_ON_COPIES = ``copies``."""
    from uuvnet.robot import detector as detector_module
    from uuvnet.robot.membership import Status, Update

    monkeypatch.setattr(detector_module, "PASS_ON_COPIES", copies)
    overrides = {"fleet.deployment": "ball", "run.t_max_s": 40.0}
    scenario, path = load_scenario_with_path("quick", overrides)
    sim = Simulation(scenario, 1, base_dir=path.parent)
    accused = Update(5, 0, Status.SUSPECT)

    def trigger():
        yield sim.env.timeout(5.0)
        sim.on_board(0, lambda: sim.agents[0].detector.announce((accused,), hops=4))

    sim.env.process(trigger())
    r = sim.run()
    assert any(e.kind == "refuted" and e.uuv == 5 for e in r.events)
    return r.summary["messages_sent"]["announce"]


def test_an_accusation_passed_on_in_a_crowd_stops_after_a_few_copies(monkeypatch):
    """A UUV passes an accusation (or a refutation) on after a random wait, only if fewer
    than PASS_ON_COPIES copies reached it meanwhile (the counter-based scheme against
    broadcast storms; in a 1000-UUV run every UUV around the root forwarding each one
    made 1.5 million receptions). In a crowd of 12 that hears itself whole, fewer copies
    go out than with no limit (the negative control), where each of the 11 others
    forwards the accusation."""
    unlimited = _announced_in_a_crowd(10**6, monkeypatch)
    limited = _announced_in_a_crowd(3, monkeypatch)
    assert unlimited >= 11 + 1  # the accusation, each other UUV's forward, the refutation
    assert limited <= 0.75 * unlimited
