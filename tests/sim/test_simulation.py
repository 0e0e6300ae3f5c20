"""End-to-end runs: rendezvous, Theorem 1 accounting, determinism, delays, results JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest

import uuvnet
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.core.observe import TRANSIENT_KINDS, Observer, UUVStatus
from uuvnet.sim.simulation import Simulation

RESULT_KEYS = {
    "success", "rendezvous_time_s", "n_uuvs", "n_healthy", "arrival_time_s", "path_length_m",
    "tree_depth", "rebuilds", "power_raises", "messages_sent", "messages_received",
    "bfs_broadcasts", "theorem1_violations", "obstacle_contacts", "min_uuv_distance_m",
    "seed", "scenario", "scenario_hash", "version", "wall_time_s",
}  # fmt: skip


@pytest.fixture(scope="module")
def quick_runs():
    return {seed: uuvnet.run("quick", seed=seed) for seed in range(6)}


def test_quick_fleet_reaches_rendezvous(quick_runs):
    for seed, r in quick_runs.items():
        s = r.summary
        assert s["success"], seed
        assert s["obstacle_penetrations"] == 0
        assert s["n_healthy"] == s["n_uuvs"] == 12
        root = s["root"]
        # every UUV but the root arrived, and the rendezvous is the last encounter
        arrivals = [t for u, t in s["arrival_time_s"].items() if u != root]
        assert all(t is not None for t in arrivals)
        assert s["rendezvous_time_s"] == pytest.approx(max(arrivals), abs=0.05)
        # every UUV ends within the encounter region of the root (truth)
        final = r.trajectory[-1]
        d = np.linalg.norm(final - final[root], axis=1)
        assert d.max() < 1.0


def test_arrival_order_respects_algorithm_2(quick_runs):
    """A non-leaf moves only after all its descendants encountered it (line 8)."""
    for r in quick_runs.values():
        tree = r.tree_edges[0]
        parent = dict(tree["edges"])
        first_move = {}
        moving = r.status == int(UUVStatus.MOVING)
        for u in range(r.summary["n_uuvs"]):
            ticks = np.flatnonzero(moving[:, u])
            first_move[u] = r.times[ticks[0]] if ticks.size else None
        encounter_t = {}
        for e in r.events:
            if e.kind == "encounter":
                encounter_t[(e.uuv, e.data["target"])] = e.t
        for child, par in parent.items():
            if first_move.get(par) is None:
                continue
            # the child (and so its subtree) met the parent before the parent moved
            assert encounter_t[(child, par)] <= first_move[par] + 1e-9


def test_results_json_has_spec_keys(quick_runs, tmp_path):
    r = quick_runs[0]
    out = tmp_path / "r.json"
    r.to_json(out)
    data = json.loads(out.read_text())
    assert set(data) >= RESULT_KEYS
    assert data["scenario"] == "quick" and data["seed"] == 0
    assert data["messages_sent"]["hop_count"] >= 12
    assert data["messages_received"]["encounter"] >= 11


def test_identical_seeds_identical_results():
    a = uuvnet.run("quick", seed=3)
    b = uuvnet.run("quick", seed=3)
    c = uuvnet.run("quick", seed=4)
    strip = lambda s: {k: v for k, v in s.items() if k != "wall_time_s"}  # noqa: E731
    assert strip(a.summary) == strip(b.summary)
    np.testing.assert_array_equal(a.trajectory, b.trajectory)
    assert not np.array_equal(a.trajectory[0], c.trajectory[0])


def test_slower_sound_changes_timing_not_outcome():
    fast = uuvnet.run("quick", seed=2)
    slow = uuvnet.run("quick", seed=2, overrides={"channel.sound_speed_m_s": 15.0})
    assert fast.success and slow.success
    t_fast = next(e.t for e in fast.events if e.kind == "tree_built")
    t_slow = next(e.t for e in slow.events if e.kind == "tree_built")
    assert t_slow > t_fast + 0.5  # ~10 m hops at 15 m/s: messages take much longer
    assert fast.tree_edges[0]["edges"] == slow.tree_edges[0]["edges"]
    assert fast.summary["tree_depth"] == slow.summary["tree_depth"]


class Counting(Observer):
    def __init__(self):
        self.ticks = 0
        self.kinds = []
        self.setup = None
        self.finished = None

    def on_setup(self, setup):
        self.setup = setup

    def on_tick(self, t, positions, status, moving_sphere_centers):
        self.ticks += 1

    def on_event(self, event):
        self.kinds.append(event.kind)

    def on_finish(self, result):
        self.finished = result


def test_observers_see_every_tick_and_event():
    obs = Counting()
    r = uuvnet.run("quick", seed=1, observers=[obs])
    assert obs.ticks == len(r.times) == r.summary["ticks"]
    # observers see every event; the run keeps all but the transient kinds (core.observe)
    assert [k for k in obs.kinds if k not in TRANSIENT_KINDS] == [e.kind for e in r.events]
    assert set(obs.kinds) >= TRANSIENT_KINDS and not TRANSIENT_KINDS & {e.kind for e in r.events}
    assert {"deployed", "tree_built", "start", "encounter", "arrived", "rendezvous"} <= set(
        obs.kinds
    )
    np.testing.assert_array_equal(obs.setup.initial_positions, r.trajectory[0])  # still at t=dt
    assert obs.finished is r


T1_CAUSES = {"edge_longer_than_range", "target_occluded", "target_disconnected", "no_target"}


def _quick(overrides=None, seed=0, **kw):
    scenario, path = load_scenario_with_path("quick", overrides or {})
    return Simulation(scenario, seed, base_dir=path.parent, **kw)


def test_theorem1_violation_provoked_is_recorded_with_time_and_uuv():
    """Kill every UUV but the root and one mover far from it, while it moves: the mover
    is cut off from the root in the true graph, and the run records exactly that."""
    base = _quick().run()
    assert base.summary["theorem1_violations"] == 0  # negative control: none without cuts
    root = base.summary["root"]
    link_db = base.summary["thresholds"]["p_thres_db"] - 1.0  # run.theorem1_margin_db
    moving = base.status == int(UUVStatus.MOVING)
    dist = np.linalg.norm(base.trajectory - base.trajectory[:, root : root + 1], axis=2)
    # noise-free eq 5 by hand (P0 100 dB, Ep 2, gamma 0.05): below the link level means
    # no link to the root, whatever the line of sight
    hand = 100.0 - 20.0 * np.log10(dist.clip(0.1)) + 0.05 * (dist - 1.0)
    far = moving[:-2] & moving[1:-1] & moving[2:] & (hand[1:-1] < link_db - 1.0)
    k, mover = (int(x) for x in np.argwhere(far)[0])
    dt = base.times[1] - base.times[0]
    t_fault = float(base.times[k]) + dt / 2
    victims = [u for u in range(12) if u not in (root, mover)]
    sim = _quick(
        {
            "faults.schedule": [{"time_s": t_fault, "kind": "dead", "uuvs": victims}],
            "faults.detection": False,
        }
    )
    r = sim.run()
    s = r.summary
    cut = [e for e in r.events if e.kind == "theorem1_violation"]
    assert cut, "no violation recorded"
    first = cut[0]
    assert first.uuv == mover and first.t == pytest.approx(t_fault + dt / 2)
    assert first.data["cause"] in T1_CAUSES
    assert s["theorem1_violations"] >= 1 and s["theorem1_violating_uuvs"] == 1
    assert sum(s["theorem1_causes"].values()) == len(cut)
    # truth at that tick, by hand: the mover is beyond the link level of the only other
    # emitter (the root)
    pos = r.position_at(first.t)
    d = float(np.linalg.norm(pos[mover] - pos[root]))
    assert 100.0 - 20.0 * np.log10(d) + 0.05 * (d - 1.0) < link_db
    # the results JSON lists the violations as events, with time and UUV id
    listed = [e for e in r.to_dict()["events"] if e["kind"] == "theorem1_violation"]
    assert listed and listed[0]["uuv"] == mover and listed[0]["t"] == pytest.approx(first.t)
    assert not s["success"] and s["rendezvous_time_s"] is None


def test_speed_law_clips_act_in_a_run():
    """Eq 17 where it acts: no commanded speed above s_max, no tick longer than
    s_max * dt, and a UUV whose latest reading of its target is above P_e does not
    move at the next tick while that target is still its target (it stands for the
    encounter handshake; a handshake confirmed in that tick hands it the next target)."""
    sim = _quick(seed=1)
    w = sim.world
    s_max, dt = sim.scenario.motion.s_max_m_s, sim.scenario.motion.dt_s
    p_e = sim.thresholds.p_e_db
    speeds, above, targets = [], [], []

    move = w._move

    def moving():  # the speeds this tick moves with, the agents' or their autopilots'
        speeds.append(w.speed.copy())
        move()

    w._move = moving

    def look(_t):  # after the tick's motion and sensing; the agents decide next
        row = [False] * sim.n
        for u, b in enumerate(w.bodies):
            readings = w.autopilot_reading(u)  # the target, sampled by the autopilot
            if readings is None and b.target is not None and w.sensed_tick[u] == w.ticks:
                readings = b.reading(b.target)  # or by the agent itself this tick
            row[u] = readings is not None and float(readings.mean()) > p_e  # eq 6
        above.append(row)
        targets.append([-1 if b.target is None else b.target for b in w.bodies])

    w.tick_hooks.append(look)
    r = sim.run()
    assert r.success
    speeds, above, targets = np.asarray(speeds), np.asarray(above), np.asarray(targets)
    assert speeds.max() <= s_max and speeds.max() == pytest.approx(s_max)  # the cap binds
    step = np.linalg.norm(np.diff(r.trajectory, axis=0), axis=2)  # move of tick k + 1
    assert step.max() <= s_max * dt + 1e-9
    assert step.max() > 0.9 * s_max * dt
    held = above[:-1] & (targets[:-1] == targets[1:])
    assert held.sum() >= 11  # every encounter starts from such a reading
    assert np.all(speeds[1:][held] == 0.0)
    assert np.all(step[held] == 0.0)


def test_the_target_confirms_from_its_own_reading():
    """An encounter needs the target's own reading of the mover above P_e too (model
    §3): the target answers from its first reading after the request, an independent
    noisy draw; below P_e it says "not yet" and the mover asks again, so some handshakes
    take several sensing ticks. A target that confirmed without measuring would answer
    every request after exactly one tick (negative control by hand: all latencies then
    equal dt)."""
    dt = load_scenario_with_path("quick")[0].motion.dt_s
    for seed in (0, 1, 2):
        r = uuvnet.run("quick", seed=seed, record_trajectory=False)
        s = r.summary
        assert r.success
        sent = s["messages_sent"]
        assert sent["encounter_reply"] == sent["encounter"]  # lossless: each one answered
        assert s["encounters_confirmed"] >= 11  # one per non-root UUV at least
        assert s["encounter_latency_max_s"] >= 2 * dt - 1e-6  # a target that waited
        assert s["encounter_latency_median_s"] >= dt - 1e-6


def test_failing_run_is_not_a_success():
    """The root declares rendezvous, but a UUV whose modem is deaf (its beacon still on)
    never got into the tree: no success, no rendezvous time, and that UUV named."""
    ok = _quick(seed=2).run().summary
    assert ok["success"] and ok["not_arrived"] == []  # negative control
    sim = _quick(seed=2)
    deaf = 3
    sim.channel.disable(deaf)
    r = sim.run()
    s = r.summary
    assert any(e.kind == "rendezvous" for e in r.events)  # the root thinks it is done
    assert not s["success"] and s["rendezvous_time_s"] is None
    assert deaf in s["not_arrived"]
    root = s["root"]
    never = sorted(u for u, t in s["arrival_time_s"].items() if t is None and u != root)
    assert s["not_arrived"] == never
    assert s["n_arrived"] == s["n_connected"] - len(never)
    # truth: the named UUVs are not at the root, the others are
    final = r.trajectory[-1]
    d = np.linalg.norm(final - final[root], axis=1)
    assert all(d[u] > 1.0 for u in never)
    assert all(d[u] < 1.0 for u in range(12) if u not in never)
    data = json.loads(r.to_json())
    assert data["success"] is False and data["rendezvous_time_s"] is None


def test_run_cut_short_by_t_max_fails():
    s = uuvnet.run("quick", seed=0, overrides={"run.t_max_s": 20.0}).summary
    assert not s["success"] and s["rendezvous_time_s"] is None
    root = s["root"]
    never = sorted(u for u, t in s["arrival_time_s"].items() if t is None and u != root)
    assert never and s["not_arrived"] == never


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20))
def test_paper_scenario_seeds_0_to_19(seed):
    r = uuvnet.run("paper", seed=seed, record_trajectory=False)
    s = r.summary
    assert s["success"]
    assert s["obstacle_penetrations"] == 0
    assert s["bfs_hops_match_networkx"] and s["bfs_invalid_parents"] == 0
    assert 20 < s["rendezvous_time_s"] < 600  # the paper's order: one run took 148 s


def run_with_rebuild(seed: int, at_s: float, new_root: int | None):
    """A stop flooded mid-run by one UUV: Algorithm 1 re-runs from where the fleet is."""
    scenario, path = load_scenario_with_path("quick")
    sim = Simulation(scenario, seed, base_dir=path.parent)
    initiator = new_root if new_root is not None else 0

    agent = sim.agents[initiator]

    def trigger():
        yield sim.env.timeout(at_s)
        if new_root is None:
            sim.on_board(initiator, lambda: agent.initiate_stop("test"))
            return
        # a new root only where the nominal one is gone (a healthy nominal root stays the
        # root, model §8): u11 breaks and u3, having confirmed it, proposes itself
        old = scenario.fleet.root_id
        sim.faulty[old] = "dead"
        sim.world.break_uuv(old, "dead")
        sim.on_board(old, lambda: sim.agents[old].crash())
        sim.channel.disable(old)
        sim.on_board(
            initiator, lambda: agent.initiate_stop("test", faulty=frozenset({old}), root=new_root)
        )

    sim.env.process(trigger())
    return sim, sim.run()


def test_rebuild_mid_run_with_a_new_root_reaches_it():
    sim, r = run_with_rebuild(seed=1, at_s=12.0, new_root=3)
    s = r.summary
    assert s["success"] and s["rebuilds"] == 1 and s["root"] == 3
    built = [e for e in r.events if e.kind == "tree_built"]
    assert [e.data["root"] for e in built] == [11, 3]
    assert built[1].data["rebuilt"] and built[1].t > 12.0
    assert built[1].data["bfs_hops_match_networkx"]
    stops = [e for e in r.events if e.kind == "stop"]
    assert len(stops) == 1 and stops[0].uuv == 3
    assert all(a.epoch == 1 for a in sim.agents if a.alive)
    final = r.trajectory[-1]
    healthy = [u for u in range(len(final)) if u != 11]  # (u11 broke where it was)
    assert np.linalg.norm(final[healthy] - final[3], axis=1).max() < 1.0  # gathered at u3


def test_rebuild_mid_run_keeps_the_root():
    sim, r = run_with_rebuild(seed=2, at_s=8.0, new_root=None)
    assert r.summary["success"] and r.summary["rebuilds"] == 1 and r.summary["root"] == 11
    moving = r.status == int(UUVStatus.MOVING)
    k_stop = int(np.searchsorted(r.times, 8.0))
    # everyone halts for neighbour discovery right after the stop flood
    assert not moving[k_stop + 1 : k_stop + 4].any()
