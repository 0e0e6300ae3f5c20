"""The dynamic scenarios' world side (model §9): aimed moving spheres, the hidden UUV,
root and random faults, and ``healthy_connectable``, each against a reference nobody
here wrote (a hand computation, trimesh's ray test, networkx) with a negative control."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
import simpy
import trimesh

from uuvnet.app.scenarios import load_scenario
from uuvnet.core.config import Scenario
from uuvnet.physics.links import linked, segment_test
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.sim.checks import healthy_connectable
from uuvnet.sim.world import World
from uuvnet.sim.world_file import deploy_world, resolve_faults

SEEDS = range(5)


def _world(sc: Scenario, dw) -> World:
    """The run's world process on a deployed world (the same obstacles object)."""
    sig = SignalModel(sc.signal)
    th = thresholds(sig, sc.fleet)
    floor = th.p_thres_db - sc.channel.comm_margin_db
    rng = np.random.default_rng(0)
    return World(simpy.Environment(), sc, dw.positions, dw.attitudes, dw.obstacles, sig, floor, rng)


def _hand_distance(a, b, c) -> float:
    """Distance from point c to segment a-b, written out (no library)."""
    ab = [b[k] - a[k] for k in range(3)]
    ac = [c[k] - a[k] for k in range(3)]
    t = sum(x * y for x, y in zip(ab, ac, strict=True)) / sum(x * x for x in ab)
    t = min(1.0, max(0.0, t))
    q = [a[k] + t * ab[k] for k in range(3)]
    return sum((q[k] - c[k]) ** 2 for k in range(3)) ** 0.5


def _trimesh_blocks(a, b, center, radius) -> bool:
    """trimesh's ray test against a fine icosphere: a hit between a and b?"""
    sphere = trimesh.creation.icosphere(subdivisions=4, radius=radius)
    sphere.apply_translation(center)
    d = np.asarray(b) - np.asarray(a)
    length = float(np.linalg.norm(d))
    locs, _, _ = sphere.ray.intersects_location([a], [d / length])
    return bool(len(locs)) and bool((np.linalg.norm(locs - a, axis=1) <= length).any())


def _aimed(dw) -> SphereSet:
    part = dw.obstacles.parts[-1]
    assert isinstance(part, SphereSet) and part.moving
    return part


def _cut_link(sc: Scenario, dw) -> tuple[int, int, SphereSet]:
    """(root, child, sphere): the G0 link of the root whose midpoint the sphere's centre
    is on at ``cross_at_s``."""
    spec = sc.obstacles.moving_spheres[0]
    root, pos = sc.fleet.root_id, dw.positions
    sphere = _aimed(dw)
    c = sphere.centers_at(spec.cross_at_s)[0]
    mids = np.linalg.norm((pos + pos[root]) / 2.0 - c, axis=1)
    mids[root] = np.inf
    child = int(np.argmin(mids))
    assert mids[child] < 1e-9
    return root, child, sphere


@pytest.mark.parametrize("seed", SEEDS)
def test_moving_sphere_cuts_a_true_root_link_at_the_crossing(seed):
    sc = load_scenario("moving-obstacle")
    spec = sc.obstacles.moving_spheres[0]
    dw = deploy_world(sc, seed)
    root, child, sphere = _cut_link(sc, dw)
    world = _world(sc, dw)
    pos, p0 = world.positions, world.p0
    i, j = np.array([root]), np.array([child])
    th = thresholds(world.signal, sc.fleet)
    # a true link at t = 0 (the true-link rule, the world's own line-of-sight test)
    assert linked(world.signal, pos, p0, i, j, th.p_thres_db, world.medium.los_blocked)[0]
    a, b = pos[root].tolist(), pos[child].tolist()
    half = spec.path_m / 2.0 / spec.speed_m_s
    for t, cut in [(0.0, False), (spec.cross_at_s, True), (spec.cross_at_s + half + 1, False)]:
        world.obstacles.advance(t)
        c = sphere.centers[0]
        assert bool(world.medium.los_blocked(i, j)[0]) is cut, t
        assert (_hand_distance(a, b, c.tolist()) <= spec.radius_m) is cut, t
        assert _trimesh_blocks(pos[root], pos[child], c, spec.radius_m) is cut, t
        if t == spec.cross_at_s:
            assert _hand_distance(a, b, c.tolist()) < 1e-9  # on the midpoint
    # the sphere never comes within its radius + margin of the two ends
    for t in np.linspace(0.0, spec.cross_at_s + half, 200):
        c = sphere.centers_at(t)[0]
        d = np.linalg.norm(pos[[root, child]] - c, axis=1)
        assert (d > spec.radius_m + sc.motion.avoidance_margin_m).all()


def test_moving_sphere_aimed_elsewhere_misses_the_link():
    """Negative control: the same link test fails for a sphere off the link, and for a
    sphere that crosses later than the time tested."""
    sc = load_scenario("moving-obstacle")
    spec = sc.obstacles.moving_spheres[0]
    dw = deploy_world(sc, 0)
    root, child, sphere = _cut_link(sc, dw)
    a, b = dw.positions[root], dw.positions[child]
    c = sphere.centers_at(spec.cross_at_s)[0]
    e = (b - a) / np.linalg.norm(b - a)
    off = np.cross(e, [1.0, 0.0, 0.0])
    off = off / np.linalg.norm(off) * (spec.radius_m + 0.5)
    moved = SphereSet([c + off], [spec.radius_m])
    assert not moved.segment_blocked(a[None], b[None])[0]
    assert _hand_distance(a.tolist(), b.tolist(), (c + off).tolist()) > spec.radius_m
    assert not _trimesh_blocks(a, b, c + off, spec.radius_m)
    late = load_scenario("moving-obstacle", {"obstacles.moving_spheres.0.cross_at_s": 100})
    dw2 = deploy_world(late, 0)
    world = _world(late, dw2)
    world.obstacles.advance(spec.cross_at_s)
    assert not world.medium.los_blocked(np.array([root]), np.array([child]))[0]


def test_moving_sphere_start_stop_motion():
    s = SphereSet([[0.0, 0.0, 0.0]], [1.0], velocities=[[2.0, 0.0, 0.0]], start_s=[5], stop_s=[7])
    for t, x in [(0.0, 0.0), (5.0, 0.0), (6.0, 2.0), (7.0, 4.0), (100.0, 4.0)]:
        s.advance(t)
        assert s.centers[0, 0] == pytest.approx(x), t
    with pytest.raises(ValueError, match="stop after it starts"):
        SphereSet([[0, 0, 0]], [1.0], velocities=[[1, 0, 0]], start_s=[2], stop_s=[1])


def _g0(sc: Scenario, positions, obstacles, p0_db: float) -> nx.Graph:
    """G0 by the true-link rule, every pair tested (no spatial index), as networkx."""
    sig = SignalModel(sc.signal)
    th = thresholds(sig, sc.fleet)
    n = len(positions)
    i, j = np.triu_indices(n, 1)
    ok = linked(
        sig, positions, np.full(n, p0_db), i, j, th.p_thres_db, segment_test(obstacles, positions)
    )
    g = nx.Graph()
    g.add_nodes_from(range(n))
    g.add_edges_from(zip(i[ok].tolist(), j[ok].tolist(), strict=True))
    return g


@pytest.mark.parametrize("seed", SEEDS)
def test_hidden_uuv_has_no_link_at_start_and_one_after_the_reveal(seed):
    sc = load_scenario("hidden-uuv")
    spec = sc.obstacles.moving_spheres[0]
    h, p0 = spec.uuv, sc.signal.p0_db
    dw = deploy_world(sc, seed)
    world = _world(sc, dw)
    g0 = _g0(sc, dw.positions, dw.obstacles, p0)
    assert g0.degree(h) == 0  # outside G0
    assert nx.is_connected(g0.subgraph(set(g0) - {h}))  # the others are connected
    # nobody hears it at the channel's detection floor, and it hears nobody
    heard_by, _ = world.medium.audience(h, p0)
    assert heard_by.size == 0
    assert all(h not in world.medium.audience(u, p0)[0] for u in range(world.n) if u != h)
    dw.obstacles.advance(spec.reveal_at_s + spec.path_m / spec.speed_m_s)
    after = _g0(sc, dw.positions, dw.obstacles, p0)
    assert after.degree(h) >= 1 and nx.is_connected(after)


def test_hidden_uuv_without_its_sphere_is_linked():
    """Negative control: the same world without the hiding sphere gives UUV 0 a link at
    t = 0, so the no-link test above would fail."""
    sc = load_scenario("hidden-uuv")
    dw = deploy_world(sc, 0)
    bare = ObstacleField(dw.obstacles.parts[:-1])
    assert _g0(sc, dw.positions, bare, sc.signal.p0_db).degree(0) >= 1


def test_hidden_uuv_is_placed_last_so_g0_of_the_others_is_connected():
    """Without the hide sphere the deployment order is the usual one (root first)."""
    sc = load_scenario("hidden-uuv")
    plain = load_scenario("paper")
    dw, dp = deploy_world(sc, 3), deploy_world(plain, 3)
    root = sc.fleet.root_id
    assert np.array_equal(dw.positions[root], dp.positions[root])
    assert not np.array_equal(dw.positions[0], dp.positions[0])


def test_root_fault_names_the_root_by_role():
    for root in (None, 3):
        sc = load_scenario("root-failure", {} if root is None else {"fleet.root": root})
        (fault,) = resolve_faults(sc, sc.fleet.n_uuvs, np.random.default_rng(0))
        assert fault.uuv == sc.fleet.root_id and fault.time_s == 30.0 and fault.kind == "dead"


@pytest.mark.parametrize("seed", range(10))
def test_random_faults_are_drawn_from_the_seed(seed):
    sc = load_scenario("random-faults")
    n, root = sc.fleet.n_uuvs, sc.fleet.root_id
    dw = deploy_world(sc, seed)
    faults = dw.faults
    assert faults == deploy_world(sc, seed).faults  # deterministic
    assert faults != deploy_world(sc, seed + 100).faults
    timed = [f for f in faults if f.after == "time"]
    stop = [f for f in faults if f.after == "stop"]
    assert 0.1 * n - 0.5 <= len(timed) <= 0.4 * n + 0.5
    assert len(stop) <= 0.1 * n + 0.5
    assert 0.1 * n - 0.5 <= len(faults) <= 0.5 * n + 0.5
    assert len({f.uuv for f in faults}) == len(faults) and root not in {f.uuv for f in faults}
    assert all(15.0 <= f.time_s <= 60.0 for f in timed)
    assert all(0.5 <= f.time_s <= 3.0 for f in stop)
    assert {f.kind for f in faults} <= {"dead", "static_beacon"}


def test_random_faults_kinds_and_root_negative_control():
    sc = load_scenario(
        "random-faults",
        {
            "faults.random.0.kinds": ["dead"],
            "faults.random.0.include_root": True,
            "faults.random.0.fraction": [0.9, 0.9],
            "faults.random.1.fraction": [0.0, 0.0],
        },
    )
    kinds, victims = set(), set()
    for seed in range(5):
        faults = resolve_faults(sc, 50, np.random.default_rng(seed))
        kinds |= {f.kind for f in faults}
        victims |= {f.uuv for f in faults}
        assert len(faults) == 45
    assert kinds == {"dead"} and sc.fleet.root_id in victims


def _connectable_reference(positions, healthy, obstacles, signal, p_link, p_max) -> bool:
    """networkx over every healthy pair: power at d by eq 5 both ways and a clear line."""
    ids = np.flatnonzero(healthy)
    g = nx.Graph()
    g.add_nodes_from(ids.tolist())
    for a in ids:
        for b in ids:
            if a < b:
                d = float(np.linalg.norm(positions[a] - positions[b]))
                loud = d <= signal.range_for_power(p_link, p_max)
                loud = loud and signal.mean_power(d, p_max) >= p_link
                if loud and not obstacles.segment_blocked(positions[[a]], positions[[b]])[0]:
                    g.add_edge(int(a), int(b))
    return nx.is_connected(g)


@pytest.mark.parametrize("n", [12, 80])
@pytest.mark.parametrize("seed", range(8))
def test_healthy_connectable_matches_networkx(seed, n):
    """The frontier search against networkx on every pair, connected fleets and split
    ones, sparse and cluttered (12 and 80 UUVs)."""
    sc = load_scenario("paper")
    sig = SignalModel(sc.signal)
    p_link = thresholds(sig, sc.fleet).p_thres_db
    rng = np.random.default_rng(seed)
    spread = [20.0, 60.0, 150.0, 250.0][seed % 4]
    pos = rng.uniform(0, spread, size=(n, 3))
    k = n // 2
    obstacles = ObstacleField([SphereSet(rng.uniform(0, spread, (k, 3)), rng.uniform(2, 8, k))])
    healthy = rng.uniform(size=n) > 0.3
    for p_max in (100.0, 120.0):
        ref = _connectable_reference(pos, healthy, obstacles, sig, p_link, p_max)
        assert healthy_connectable(pos, healthy, obstacles, sig, p_link, p_max) == ref


def test_healthy_connectable_controls():
    """UUVs 30 m apart in a row: linked at 110 dB, not at 100 dB; a sphere on a line cuts
    the pair at any power; a broken UUV in the middle does not bridge the two ends."""
    sc = load_scenario("paper")
    sig = SignalModel(sc.signal)
    p_link = thresholds(sig, sc.fleet).p_thres_db
    assert 30.0 < sig.range_for_power(p_link, 110.0) < 60.0  # the premise of the controls
    pos = np.array([[10.0, 10, 10], [40.0, 10, 10], [70.0, 10, 10]])
    none = ObstacleField([])
    every = np.ones(3, dtype=bool)
    assert healthy_connectable(pos, every, none, sig, p_link, 110.0)
    assert not healthy_connectable(pos, every, none, sig, p_link, 100.0)
    wall = ObstacleField([SphereSet([[25.0, 10, 10]], [3.0])])
    assert not healthy_connectable(pos, every, wall, sig, p_link, 110.0)
    ends = np.array([True, False, True])
    assert not healthy_connectable(pos, ends, none, sig, p_link, 110.0)
    assert healthy_connectable(pos, ends, none, sig, p_link, 120.0)


def test_world_files_keep_stop_faults_and_reaim_spheres(tmp_path):
    """A world file keeps faults timed from a stop (``after``); an aimed sphere is aimed
    again from the file's positions and seed, to the same place; a hide scenario, whose
    sphere was placed with the deployment, is refused by name."""
    from uuvnet.sim.world_file import WorldFileError, read_world, write_world

    sc = load_scenario("random-faults")
    dw = deploy_world(sc, 2)
    back = read_world(write_world(tmp_path / "rf.json", dw), sc)
    assert back.faults == dw.faults and any(f.after == "stop" for f in back.faults)
    sc = load_scenario("moving-obstacle")
    dw = deploy_world(sc, 2)
    back = read_world(write_world(tmp_path / "mo.json", dw), sc)
    for t in (0.0, 15.0, 30.0):
        assert np.allclose(_aimed(back).centers_at(t), _aimed(dw).centers_at(t))
    sc = load_scenario("hidden-uuv")
    path = write_world(tmp_path / "hu.json", deploy_world(sc, 2))
    with pytest.raises(WorldFileError, match="run it from a seed"):
        read_world(path, sc)


@pytest.mark.parametrize("seed", range(6))
def test_exclusive_descendants_match_networkx_shortest_paths(seed):
    """v is an exclusive descendant of the root's neighbour c iff every shortest path
    from v to the root (networkx) passes through c."""
    from uuvnet.sim.dynamic import exclusive_descendants

    g = nx.connected_watts_strogatz_graph(30, 4, 0.3, seed=seed)
    pairs = np.array(sorted(tuple(sorted(e)) for e in g.edges()), dtype=np.intp)
    root = 0
    got = exclusive_descendants(30, pairs, root)
    assert set(got) == set(g[root])
    for c, below in got.items():
        ref = {
            v
            for v in g
            if v not in (root, c)
            and v not in g[root]
            and all(c in path for path in nx.all_shortest_paths(g, v, root))
        }
        assert below == ref


def test_exclusive_descendants_diamond_negative_control():
    """Two equal shortest paths: the node below the diamond belongs to neither side."""
    from uuvnet.sim.dynamic import exclusive_descendants

    pairs = np.array([[0, 1], [0, 2], [1, 3], [2, 3], [3, 4], [1, 5]], dtype=np.intp)
    got = exclusive_descendants(6, pairs, 0)
    assert got == {1: {5}, 2: set()}
