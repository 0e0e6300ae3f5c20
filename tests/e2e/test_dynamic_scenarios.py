"""The four dynamic scenarios of model §9 end to end: `uuvnet run` takes them, their
events happen in the run as designed, the results say who broke, and every new key
is refused with a one-line error before the run (with good values as the control)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from uuvnet.app.cli.main import main
from uuvnet.app.scenarios import available_scenarios, load_scenario
from uuvnet.sim.dynamic import segment_sphere_distance
from uuvnet.sim.simulation import Simulation

DYNAMIC = ["moving-obstacle", "hidden-uuv", "root-failure", "random-faults"]


def test_uuvnet_scenarios_lists_the_dynamic_scenarios():
    assert set(DYNAMIC) <= set(available_scenarios())
    res = CliRunner().invoke(main, ["scenarios"])
    assert res.exit_code == 0
    for name in DYNAMIC:
        assert name in res.output


@pytest.mark.parametrize("name", DYNAMIC)
def test_uuvnet_run_takes_each_dynamic_scenario(name, tmp_path):
    out = tmp_path / "r.json"
    t_max = "70" if name == "random-faults" else "36"
    res = CliRunner().invoke(
        main,
        ["run", name, "-q", "--seed", "1", "--set", f"run.t_max_s={t_max}", "--json", str(out)],
    )
    assert res.exit_code in (0, 1), res.output  # 1: no rendezvous by this short t_max
    s = json.loads(out.read_text())
    assert (res.exit_code == 0) is s["success"]
    assert isinstance(s["healthy_connectable"], bool)
    assert 0 <= s["healthy_left_out"] <= s["n_healthy"]
    assert s["scenario"] == name


def _cut_link(sc, seed: int):
    """The run's cut link root - child and the first tick its line of sight is blocked,
    by hand: the sphere's centre within its radius of the deployed segment."""
    spec = sc.obstacles.moving_spheres[0]
    root = sc.fleet.root_id
    sim = Simulation(sc, seed=seed)
    sphere = sim.obstacles.parts[-1]
    c = sphere.centers_at(spec.cross_at_s)[0]
    pos0 = sim.world.positions.copy()
    mids = np.linalg.norm((pos0 + pos0[root]) / 2 - c, axis=1)
    mids[root] = np.inf
    child = int(np.argmin(mids))
    dt = sc.motion.dt_s
    ticks = np.arange(0.0, spec.cross_at_s + dt, dt)
    centres = np.array([sphere.centers_at(t)[0] for t in ticks])
    a = np.repeat(pos0[[root]], len(ticks), axis=0)
    b = np.repeat(pos0[[child]], len(ticks), axis=0)
    blocked = segment_sphere_distance(a, b, centres) < spec.radius_m
    assert blocked[-1], "the sphere's centre crosses the link at cross_at_s"
    return sim, root, child, float(ticks[np.argmax(blocked)]), pos0


def _check_cut(sim, root, child, t_block, pos0, seed):
    res = sim.run()
    assert (child, root) in {tuple(e) for e in res.tree_edges[0]["edges"]}, seed
    k = int(np.argmin(np.abs(res.times - t_block)))
    # both ends stand when their line of sight goes (the fleet may rebuild after that)
    assert np.allclose(res.trajectory[k, [root, child]], pos0[[root, child]]), seed
    # the world's own test agrees at that time, with the deployed ends; clear at t = 0
    world = Simulation(sim.scenario, seed=seed).world
    world.obstacles.advance(t_block)
    assert world.medium.los_blocked(np.array([root]), np.array([child]))[0], seed
    world.obstacles.advance(0.0)
    assert not world.medium.los_blocked(np.array([root]), np.array([child]))[0], seed


def test_moving_obstacle_cuts_a_tree_link_between_standing_uuvs():
    """In the run: the cut link is an edge of the first tree, and both ends stand when
    the sphere blocks their line of sight (clear before)."""
    sc = load_scenario("moving-obstacle", {"run.t_max_s": 15.3})
    _check_cut(*_cut_link(sc, 2), 2)


def test_hidden_uuv_is_outside_the_first_tree():
    sc = load_scenario("hidden-uuv", {"run.t_max_s": 5.0})
    res = Simulation(sc, seed=0).run()
    first = res.tree_edges[0]
    members = {u for e in first["edges"] for u in e}
    assert 0 not in members and len(members) == sc.fleet.n_uuvs - 1


def test_root_failure_breaks_the_root_and_results_say_so():
    sc = load_scenario("root-failure", {"run.t_max_s": 31.0, "fleet.root": 7})
    s = Simulation(sc, seed=0).run().summary
    assert s["faults"] == [{"uuv": 7, "time_s": 30.0, "kind": "dead", "after": "time"}]
    assert s["faulty"] == {7: "dead"}


def test_random_faults_happen_in_travel_and_in_a_rebuild():
    sc = load_scenario("random-faults", {"run.t_max_s": 70.0})
    res = Simulation(sc, seed=0).run()
    s = res.summary
    again = Simulation(sc, seed=0).run().summary
    assert s["faults"] == again["faults"]
    timed = [f for f in s["faults"] if f["after"] == "time"]
    stop = [f for f in s["faults"] if f["after"] == "stop"]
    assert timed and all(15 <= f["time_s"] <= 60 for f in timed)
    assert stop, "seed 0 draws faults after the first stop"
    t_stop = min(e.t for e in res.events if e.kind == "stop")
    assert t_stop > min(f["time_s"] for f in timed)  # the stop answers a travel fault
    assert all(t_stop + 0.5 <= f["time_s"] <= t_stop + 3.0 for f in stop)  # in the rebuild
    assert {f["uuv"] for f in s["faults"]} == set(s["faulty"])


@pytest.mark.parametrize(
    ("name", "sets", "expect"),
    [
        ("root-failure", "faults.schedule.0.count=2", "root = true names the victim"),
        ("root-failure", "faults.schedule.0.uuvs=[3]", "leave out uuvs and count"),
        ("hidden-uuv", "obstacles.moving_spheres.0.uuv=49", "49 is the root"),
        ("hidden-uuv", "obstacles.moving_spheres.0.uuv=50", "UUV ids must be 0..49"),
        ("hidden-uuv", "obstacles.moving_spheres.0.radius_m=4.5", "at most (fleet.r_s_m - 2) / 2"),
        ("hidden-uuv", "obstacles.moving_spheres.0.center_m=[1,2,3]", "center_m must be left out"),
        ("moving-obstacle", 'obstacles.moving_spheres.0.aim="none"', "center_m is required"),
        ("moving-obstacle", "obstacles.moving_spheres.0.speed_m_s=0", "must be > 0"),
        ("moving-obstacle", "obstacles.moving_spheres.0.uuv=3", "only used with aim = 'hide'"),
        ("random-faults", "faults.random.0.fraction=[0.5,0.2]", "the second must be >= the first"),
        ("random-faults", "faults.random.0.fraction=[0.1,1.5]", "must be <= 1"),
        ("random-faults", "faults.random.0.fraction=[0.9,0.99]", "at most 48"),
        ("random-faults", "faults.random.0.window_s=[10,4000]", "must end by run.t_max_s"),
        ("random-faults", 'faults.random.1.after="later"', "'time' or 'stop'"),
        ("random-faults", "faults.random.0.kinds=[]", "at least one of"),
    ],
)
def test_bad_dynamic_keys_fail_before_the_run(name, sets, expect, monkeypatch):
    monkeypatch.setattr(Simulation, "run", lambda self: pytest.fail("the run started"))
    res = CliRunner().invoke(main, ["run", name, "-q", "--set", sets])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output
    assert len(res.output.strip().splitlines()) == 1, res.output
    assert expect in res.output, res.output


def test_good_dynamic_keys_are_accepted():
    """Negative control of the refusals above: edge values that are allowed."""
    sc = load_scenario("hidden-uuv", {"obstacles.moving_spheres.0.radius_m": 4.0, "fleet.root": 3})
    assert sc.obstacles.hidden_uuv == 0
    sc = load_scenario(
        "random-faults",
        {"faults.random.0.fraction": [0.0, 0.4], "faults.random.0.window_s": [0, 3000]},
    )
    assert sc.faults.random[0].fraction == (0.0, 0.4)
    sc = load_scenario("root-failure", {"faults.schedule.0.include_root": True})
    assert sc.faults.schedule[0].root


@pytest.mark.slow
def test_moving_obstacle_cut_holds_in_every_seed_of_the_study():
    """Seeds 0-19 (the study of docs/findings.md): the cut link is a tree edge of the
    first tree, both ends stand when their line of sight is blocked."""
    sc = load_scenario("moving-obstacle", {"run.t_max_s": 15.3})
    for seed in range(20):
        _check_cut(*_cut_link(sc, seed), seed)
