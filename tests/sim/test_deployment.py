"""Deployment rules of model §9 and the true neighbour graph, against independent checks."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist, squareform

from uuvnet.app.scenarios import load_scenario, load_scenario_with_path
from uuvnet.physics.obstacles import ObstacleField, SphereSet, build_obstacles
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.sim.deployment import (
    DeploymentError,
    deploy,
    is_connected,
    neighbour_graph,
    neighbour_pairs,
)


def _world(name: str, seed: int, overrides: dict | None = None):
    sc, path = load_scenario_with_path(name, overrides)
    rng = np.random.default_rng(seed)
    obstacles = build_obstacles(sc, rng, path.parent)
    return sc, obstacles, deploy(sc, obstacles, rng)


def _placement_order(sc) -> list[int]:
    root = sc.fleet.root_id
    return [root, *(i for i in range(sc.fleet.n_uuvs) if i != root)]


def _seg_hits_spheres(a, b, centers, radii) -> bool:
    """Independent line-of-sight test: closest point of segment ab to each centre."""
    d = b - a
    dd = float(d @ d)
    for c, r in zip(centers, radii, strict=True):
        t = 0.0 if dd == 0 else min(1.0, max(0.0, float((c - a) @ d) / dd))
        if np.linalg.norm(a + t * d - c) < r:
            return True
    return False


def _check_walk_rules(sc, obstacles, pos):
    f = sc.fleet
    r_s = f.r_s_m
    lo, hi = f.walk_step_min * r_s, f.walk_step_max * r_s
    size = np.asarray(sc.workspace.size_m)
    centers, radii = obstacles.spheres()
    # inside the box
    assert np.all(pos >= 0) and np.all(pos <= size)
    # spacing
    dist = squareform(pdist(pos))
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= f.walk_spacing * r_s - 1e-9
    # clearance from every sphere (independent of obstacles.contains)
    if len(radii):
        gap = np.linalg.norm(pos[:, None] - centers[None], axis=2) - radii[None]
        assert gap.min() >= f.obstacle_clearance_m - 1e-9
    assert not obstacles.contains(pos, margin=f.obstacle_clearance_m).any()
    # each UUV is a step from the previous one (or from an earlier, re-drawn anchor),
    # with line of sight to it
    order = _placement_order(sc)
    from_previous = 0
    for k in range(1, len(order)):
        me = pos[order[k]]
        prev = pos[order[k - 1]]
        d_prev = np.linalg.norm(me - prev)
        if lo - 1e-9 <= d_prev <= hi + 1e-9 and not _seg_hits_spheres(prev, me, centers, radii):
            from_previous += 1
            continue
        anchors = [
            j
            for j in order[:k]
            if lo - 1e-9 <= np.linalg.norm(me - pos[j]) <= hi + 1e-9
            and not _seg_hits_spheres(pos[j], me, centers, radii)
        ]
        assert anchors, f"UUV {order[k]} has no possible anchor"
    return from_previous


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walk_obeys_every_rule_paper(seed):
    sc, obstacles, pos = _world("paper", seed)
    assert pos.shape == (50, 3)
    from_previous = _check_walk_rules(sc, obstacles, pos)
    assert from_previous >= 40  # re-drawn anchors are the exception


def test_walk_obeys_every_rule_dense_obstacles():
    """Many obstacles so rejections and anchor re-draws actually happen."""
    sc, obstacles, pos = _world(
        "quick", 3, {"obstacles.n_spheres": 60, "fleet.n_uuvs": 40, "fleet.max_rejections": 5}
    )
    from_previous = _check_walk_rules(sc, obstacles, pos)
    assert from_previous < 39  # some anchors were re-drawn


def test_walk_los_with_mesh():
    sc, obstacles, pos = _world("mesh-wall", 1)
    order = _placement_order(sc)
    lo, hi = 0.6 * sc.fleet.r_s_m, 0.9 * sc.fleet.r_s_m
    assert not obstacles.contains(pos, margin=sc.fleet.obstacle_clearance_m).any()
    for k in range(1, len(order)):
        me = pos[order[k]]
        ok = [
            j
            for j in order[:k]
            if lo - 1e-9 <= np.linalg.norm(me - pos[j]) <= hi + 1e-9
            and not obstacles.segment_blocked(pos[j][None], me[None])[0]
        ]
        assert ok
    # the wall spans x 29-31, y 0-40: nobody is inside it
    in_wall = (abs(pos[:, 0] - 30) < 1.5) & (pos[:, 1] < 40.5)
    assert not in_wall.any()


def test_reproducible_and_seed_dependent():
    _, _, a = _world("paper", 5)
    _, _, b = _world("paper", 5)
    _, _, c = _world("paper", 6)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_root_is_placed_first_and_relabelled():
    """The same draws with another root id give the same points, relabelled."""
    _, _, default = _world("quick", 4)
    sc3, _, rooted = _world("quick", 4, {"fleet.root": 3})
    assert sc3.fleet.root_id == 3
    np.testing.assert_array_equal(rooted[3], default[11])
    others = [i for i in range(12) if i != 3]
    np.testing.assert_array_equal(rooted[others], default[:11])


@pytest.mark.parametrize("name", ["paper", "ball", "quick", "mesh-wall"])
def test_g0_connected(name):
    for seed in range(3):
        sc, obstacles, pos = _world(name, seed)
        signal = SignalModel(sc.signal)
        th = thresholds(signal, sc.fleet)
        g = neighbour_graph(
            pos, np.full(len(pos), sc.signal.p0_db), obstacles, signal, th.p_thres_db
        )
        assert nx.is_connected(g)


def test_ball_rules():
    sc, obstacles, pos = _world("ball", 2)
    f = sc.fleet
    dist = squareform(pdist(pos))
    np.fill_diagonal(dist, np.inf)
    assert dist.min() >= 2 * f.epsilon_m - 1e-9
    order = _placement_order(sc)
    for k in range(1, len(order)):
        assert dist[order[k], order[:k]].min() <= f.ball_radius * f.r_s_m + 1e-9
    assert not obstacles.contains(pos, margin=f.obstacle_clearance_m).any()


def test_paper_tree_depth_ballpark():
    """model §9: the walk gives trees 'about 18 hops deep' (ball: a few hops)."""
    depths = []
    for seed in range(10):
        sc, obstacles, pos = _world("paper", seed)
        signal = SignalModel(sc.signal)
        th = thresholds(signal, sc.fleet)
        g = neighbour_graph(pos, sc.signal.p0_db, obstacles, signal, th.p_thres_db)
        depths.append(nx.eccentricity(g, sc.fleet.root_id))
    assert 12 <= np.mean(depths) <= 26, depths
    ball = []
    for seed in range(5):
        sc, obstacles, pos = _world("ball", seed)
        signal = SignalModel(sc.signal)
        g = neighbour_graph(pos, 100.0, obstacles, signal, thresholds(signal, sc.fleet).p_thres_db)
        ball.append(nx.eccentricity(g, sc.fleet.root_id))
    assert np.mean(ball) < np.mean(depths) / 2


# --------------------------------------------------------------------------- graph


def _brute_force_edges(pos, p0, centers, radii, signal, p_link):
    """O(N^2) reference: eq 5 each way with the emitter's P0, decreasing branch, LOS."""
    edges = set()
    n = len(pos)
    for i in range(n):
        for j in range(i + 1, n):
            d = float(np.linalg.norm(pos[i] - pos[j]))
            ok = True
            for emitter in (i, j):
                if d > signal.range_for_power(p_link, p0[emitter]):
                    ok = False
                if float(signal.mean_power(d, p0[emitter])) < p_link:
                    ok = False
            if ok and not _seg_hits_spheres(pos[i], pos[j], centers, radii):
                edges.add((i, j))
    return edges


@pytest.mark.parametrize("seed", [0, 1])
def test_neighbour_graph_matches_brute_force(seed):
    sc, obstacles, pos = _world("quick", seed, {"fleet.n_uuvs": 30})
    signal = SignalModel(sc.signal)
    rng = np.random.default_rng(seed + 100)
    p0 = rng.choice([100.0, 110.0], size=len(pos))
    centers, radii = obstacles.spheres()
    for p_link in (80.45, 77.45, 90.0):
        ref = _brute_force_edges(pos, p0, centers, radii, signal, p_link)
        pairs = neighbour_pairs(pos, p0, obstacles, signal, p_link)
        assert {tuple(map(int, e)) for e in pairs} == ref
        g = neighbour_graph(pos, p0, obstacles, signal, p_link)
        assert {tuple(sorted(e)) for e in g.edges} == ref
        assert g.number_of_nodes() == len(pos)


def test_neighbour_graph_mesh_matches_per_segment_checks():
    sc, obstacles, pos = _world("mesh-wall", 0)
    signal = SignalModel(sc.signal)
    p_link = thresholds(signal, sc.fleet).p_thres_db
    r = signal.range_for_power(p_link)
    ref = set()
    for i in range(len(pos)):
        for j in range(i + 1, len(pos)):
            d = np.linalg.norm(pos[i] - pos[j])
            if d <= r and not obstacles.segment_blocked(pos[i][None], pos[j][None])[0]:
                ref.add((i, j))
    got = {tuple(map(int, e)) for e in neighbour_pairs(pos, 100.0, obstacles, signal, p_link)}
    assert got == ref


def test_neighbour_pairs_both_directions_and_occlusion():
    sc = load_scenario("paper")
    signal = SignalModel(sc.signal)
    p_link = thresholds(signal, sc.fleet).p_thres_db  # 80.45 dB, 10 m at 100 dB
    r110 = signal.range_for_power(p_link, 110.0)  # about 36.9 m
    assert 30 < r110 < 40
    pos = np.array([[0, 0, 0], [9, 0, 0], [30, 0, 0], [60, 0, 0], [90, 0, 0.0]])
    p0 = np.array([100.0, 110.0, 110.0, 110.0, 110.0])
    empty = ObstacleField([])
    pairs = {tuple(e) for e in neighbour_pairs(pos, p0, empty, signal, p_link).tolist()}
    # 0-1: 9 m, 0's 100 dB reaches 1 -> edge; 1-2: 21 m both at 110 dB -> edge;
    # 0-2: 30 m, 0's 100 dB does not reach -> none (one way is not enough)
    assert pairs == {(0, 1), (1, 2), (2, 3), (3, 4)}
    wall = ObstacleField([SphereSet([[45.0, 0.0, 0.0]], [2.0])])
    pairs = {tuple(e) for e in neighbour_pairs(pos, p0, wall, signal, p_link).tolist()}
    assert pairs == {(0, 1), (1, 2), (3, 4)}
    # 120 dB never falls below P_thres (range inf): everyone in line of sight
    assert len(neighbour_pairs(pos, 120.0, empty, signal, p_link)) == 10
    assert is_connected(5, neighbour_pairs(pos, p0, empty, signal, p_link))
    assert not is_connected(5, neighbour_pairs(pos, p0, wall, signal, p_link))


# --------------------------------------------------------------------------- errors


def test_box_full_of_obstacles_raises_clear_error():
    sc, path = load_scenario_with_path(
        "quick",
        {"obstacles.n_spheres": 400, "obstacles.radius_min_m": 15, "obstacles.radius_max_m": 20},
    )
    rng = np.random.default_rng(0)
    obstacles = build_obstacles(sc, rng, path.parent)
    with pytest.raises(DeploymentError) as info:
        deploy(sc, obstacles, rng)
    msg = str(info.value)
    assert "'quick'" in msg and "walk deployment" in msg
    assert "0.5 m from every obstacle" in msg
    assert "obstacles.n_spheres" in msg and "workspace.size_m" in msg


def test_fleet_too_big_for_box_raises_clear_error():
    sc, path = load_scenario_with_path(
        "quick",
        {
            "workspace.size_m": [15.0, 15.0, 15.0],
            "obstacles.n_spheres": 0,
            "fleet.n_uuvs": 100,  # under the volume bound (122), over what the walk places
            "fleet.max_deploy_attempts": 2,
        },
    )
    rng = np.random.default_rng(0)
    with pytest.raises(DeploymentError) as info:
        deploy(sc, build_obstacles(sc, rng, path.parent), rng)
    msg = str(info.value)
    assert "cannot deploy 100 UUVs" in msg and "2 attempts" in msg
    assert "fleet.n_uuvs" in msg and "workspace.size_m" in msg


def test_disconnected_g0_is_redrawn_then_raises(monkeypatch):
    """G0 is connected by construction; force a disconnected check to see the redraws."""
    import uuvnet.sim.deployment as dep

    calls = []

    def no_edges(positions, *args, **kwargs):
        calls.append(len(positions))
        return np.empty((0, 2), dtype=np.intp)

    monkeypatch.setattr(dep, "neighbour_pairs", no_edges)
    sc, path = load_scenario_with_path("quick", {"fleet.max_deploy_attempts": 3})
    rng = np.random.default_rng(0)
    with pytest.raises(DeploymentError) as info:
        deploy(sc, build_obstacles(sc, rng, path.parent), rng)
    assert calls == [12, 12, 12]
    msg = str(info.value)
    assert "3 gave a disconnected G0" in msg and "P_thres = 80.45 dB" in msg


# --------------------------------------------------------------------------- scale


def test_5000_uuvs_deploy_obeys_the_rules():
    """Benchmark size (its speed is measured in tools/bench.py, not here): the paper's
    sphere density (100 per 200^3) in a 928 m box."""
    sc, path = load_scenario_with_path(
        "paper",
        {
            "fleet.n_uuvs": 5000,
            "workspace.size_m": [928.0, 928.0, 928.0],
            "obstacles.n_spheres": 10_000,
        },
    )
    rng = np.random.default_rng(0)
    obstacles = build_obstacles(sc, rng, path.parent)
    pos = deploy(sc, obstacles, rng)
    d, _ = cKDTree(pos).query(pos, k=2)
    assert d[:, 1].min() >= 0.5 * sc.fleet.r_s_m - 1e-9
    assert not obstacles.contains(pos, margin=0.5).any()
    signal = SignalModel(sc.signal)
    pairs = neighbour_pairs(pos, 100.0, obstacles, signal, thresholds(signal, sc.fleet).p_thres_db)
    assert is_connected(5000, pairs)


def test_packing_bound_matches_hand_calculation():
    """A 60 m box at 5 m spacing: balls of radius 2.5 m in the 65 m grown box."""
    from uuvnet.sim.deployment import packing_bound

    assert packing_bound([60.0, 60.0, 60.0], 5.0) == pytest.approx(65.0**3 / (np.pi / 6 * 125))
    assert packing_bound([60.0, 60.0, 60.0], 0.0) == np.inf
    # a cubic lattice at the spacing is a valid placement: the bound must not be below it
    assert packing_bound([60.0, 60.0, 60.0], 5.0) >= 13**3


def test_fleet_beyond_the_packing_bound_fails_at_once(monkeypatch):
    """100,000 UUVs in the 60 m box: refused before any placement is tried."""
    import uuvnet.sim.deployment as dep

    sc, path = load_scenario_with_path("quick", {"fleet.n_uuvs": 100_000})
    rng = np.random.default_rng(0)
    obstacles = build_obstacles(sc, rng, path.parent)
    monkeypatch.setattr(dep, "_walk", lambda *a: pytest.fail("placement was tried"))
    with pytest.raises(DeploymentError, match=r"at most 4195 points .* lower fleet.n_uuvs"):
        deploy(sc, obstacles, rng)
    # negative control: at the bound's order of a feasible fleet, placement runs
    ok, _ = load_scenario_with_path("quick", {"fleet.n_uuvs": 12})
    with pytest.raises(BaseException, match="placement was tried"):
        deploy(ok, obstacles, rng)


def test_crowded_box_gives_up_after_a_few_failed_attempts(monkeypatch):
    """Placement failing attempt after attempt stops early instead of 100 redraws."""
    import uuvnet.sim.deployment as dep

    calls = []

    def crowded(*args):
        calls.append(1)
        raise dep._Failed("UUV 7 of 12 could not be placed")

    monkeypatch.setattr(dep, "_walk", crowded)
    sc, path = load_scenario_with_path("quick")
    rng = np.random.default_rng(0)
    with pytest.raises(DeploymentError, match="3 attempts in a row could not place"):
        deploy(sc, build_obstacles(sc, rng, path.parent), rng)
    assert len(calls) == dep.PLACEMENT_FAILURES_IN_A_ROW < sc.fleet.max_deploy_attempts


def test_free_point_bound_against_sampling():
    """The bound of the chance that a point is free is above the free fraction of a drawn
    sphere field measured by sampling it (Monte Carlo with the field's contains())."""
    from uuvnet.sim.deployment import free_point_chance_bound

    sc, path = load_scenario_with_path("quick", {"obstacles.n_spheres": 400})
    rng = np.random.default_rng(1)
    field = build_obstacles(sc, rng, path.parent)
    pts = rng.uniform(0, 1, size=(20_000, 3)) * np.asarray(sc.workspace.size_m)
    free = 1.0 - np.asarray(field.contains(pts), dtype=float).mean()
    bound = free_point_chance_bound(sc)
    assert 0.0 < free <= bound < 1.0
    # hand calculation, radius fixed at 5 m in a 60 m box: (1 - pi/6 * 125 / 216000)^n
    fixed, _ = load_scenario_with_path(
        "quick", {"obstacles.radius_min_m": 5.0, "obstacles.radius_max_m": 5.0}
    )
    expect = (1 - np.pi / 6 * 125 / 216_000) ** 8
    assert free_point_chance_bound(fixed) == pytest.approx(expect)


def test_box_full_of_spheres_fails_at_once(monkeypatch):
    import uuvnet.sim.deployment as dep

    sc, path = load_scenario_with_path("quick", {"obstacles.n_spheres": 100_000})
    monkeypatch.setattr(dep, "_walk", lambda *a: pytest.fail("placement was tried"))
    with pytest.raises(DeploymentError, match="fill the 60x60x60 m box"):
        deploy(sc, build_obstacles(sc, np.random.default_rng(0), path.parent), None)
    # negative control: the paper's density is far from the refusal
    ok, _ = load_scenario_with_path("paper")
    assert dep.free_point_chance_bound(ok) > 0.9
