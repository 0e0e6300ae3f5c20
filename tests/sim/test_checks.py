"""Run checks: the incremental Theorem 1 monitor against a from-scratch reference."""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from scipy.spatial import cKDTree

from uuvnet.core.config import SignalConfig
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel
from uuvnet.sim.checks import Theorem1Monitor, bfs_check, connected_to, link_pairs


def reference_graph(positions, p0, emitting, obstacles, signal, p_link):
    """networkx graph built from every pair of emitters (no k-d tree, no caching)."""
    ids = np.flatnonzero(emitting)
    a, b = np.triu_indices(ids.size, k=1)
    a, b = ids[a], ids[b]
    d = np.linalg.norm(positions[a] - positions[b], axis=1)
    loud = np.minimum(signal.mean_power(d, p0[a]), signal.mean_power(d, p0[b])) >= p_link
    a, b = a[loud], b[loud]
    clear = ~obstacles.segment_blocked(positions[a], positions[b])
    g = nx.Graph()
    g.add_nodes_from(ids.tolist())
    g.add_edges_from(zip(a[clear].tolist(), b[clear].tolist(), strict=True))
    return g


def reference_cut(positions, p0, emitting, moving, root, obstacles, signal, p_link):
    """Movers outside the root's component of the networkx reference graph."""
    g = reference_graph(positions, p0, emitting, obstacles, signal, p_link)
    comp = nx.node_connected_component(g, root) if root in g else {root}
    return sorted(int(u) for u in np.flatnonzero(moving & emitting) if u not in comp)


def partition(groups) -> list[list[int]]:
    return sorted(sorted(int(u) for u in c) for c in groups)


@pytest.mark.parametrize("cluster", [False, True])
@pytest.mark.parametrize("seed", range(6))
def test_theorem1_monitor_matches_networkx(seed, cluster):
    rng = np.random.default_rng(seed)
    n = 60
    signal = SignalModel(SignalConfig())
    obstacles = ObstacleField([SphereSet(rng.uniform(0, 40, (8, 3)), rng.uniform(1, 4, 8))])
    positions = rng.uniform(0, 40, (n, 3))
    if cluster:  # arrivals gathered around the root, as at the end of a run (contracted)
        positions[1:25] = positions[0] + rng.normal(0, 0.4, (24, 3))
    p0 = np.full(n, 100.0)
    p0[rng.choice(n, 5, replace=False)] = 110.0
    emitting = rng.random(n) > 0.1
    emitting[0] = True
    root = 0
    monitor = Theorem1Monitor(obstacles, signal, 79.45)
    for _step in range(5):  # movers change place; standing ones keep theirs
        moving = rng.random(n) < 0.3
        moving[root] = False
        positions[moving] += rng.normal(0, 2, (moving.sum(), 3))
        tree = cKDTree(positions)
        got = monitor.disconnected(positions, p0, emitting, moving, root, tree)
        want = reference_cut(positions, p0, emitting, moving, root, obstacles, signal, 79.45)
        assert sorted(got.tolist()) == want
        # the proof's fast path (each mover linked to a standing target) agrees too
        targets = np.full(n, -1)
        standing = np.flatnonzero(emitting & ~moving)
        for m in np.flatnonzero(moving):
            targets[m] = standing[
                np.argmin(np.linalg.norm(positions[standing] - positions[m], axis=1))
            ]
        fast = monitor.disconnected(positions, p0, emitting, moving, root, tree, targets)
        assert sorted(fast.tolist()) == want
        full = connected_to(root, n, link_pairs(positions, p0, emitting, obstacles, signal, 79.45))
        assert sorted(u for u in np.flatnonzero(moving & emitting) if not full[u]) == want


def test_bfs_check_flags_a_wrong_parent_and_hop():
    g = nx.path_graph(4)  # 0-1-2-3, root 0
    good = bfs_check(g, 0, {0: 0, 1: 1, 2: 2, 3: 3}, {0: None, 1: 0, 2: 1, 3: 2})
    assert good["bfs_hops_match_networkx"] and good["bfs_invalid_parents"] == 0
    bad = bfs_check(g, 0, {0: 0, 1: 1, 2: 2, 3: 4}, {0: None, 1: 0, 2: 0, 3: 2})
    assert bad["bfs_hop_mismatches"] == 1 and bad["bfs_invalid_parents"] == 2


def churn(seed, steps=40):
    """A run-like sequence: a few standing UUVs start moving, a few movers stop, a power
    changes now and then, a UUV falls silent; returns the monitor and, per step, its
    answer and the networkx reference."""
    rng = np.random.default_rng(seed)
    n = 70
    signal = SignalModel(SignalConfig())
    obstacles = ObstacleField([SphereSet(rng.uniform(0, 60, (10, 3)), rng.uniform(1, 5, 10))])
    monitor = Theorem1Monitor(obstacles, signal, 79.45)
    out = []
    positions = rng.uniform(0, 60, (n, 3))
    positions[1:12] = positions[0] + rng.normal(0, 0.5, (11, 3))  # arrivals at the root
    p0 = np.full(n, 100.0)
    emitting = np.ones(n, dtype=bool)
    moving = rng.random(n) < 0.2
    moving[0] = False
    for _ in range(steps):
        standing = np.flatnonzero(~moving)
        standing = standing[standing >= 12]  # the root's cluster stays put
        start = rng.choice(standing, size=min(2, standing.size), replace=False)
        stop = np.flatnonzero(moving)
        stop = rng.choice(stop, size=min(2, stop.size), replace=False) if stop.size else stop
        moving[start] = True
        moving[stop] = False
        if rng.random() < 0.2:  # a standing UUV raises its power
            p0[rng.choice(np.flatnonzero(~moving[12:])) + 12] = 110.0
        if rng.random() < 0.1:  # one stops emitting (a fault)
            emitting[rng.choice(np.arange(12, n))] = False
        positions[moving] += rng.normal(0, 3, (int(moving.sum()), 3))
        tree = cKDTree(positions)
        got = monitor.disconnected(positions, p0, emitting, moving, 0, tree)
        want = reference_cut(positions, p0, emitting, moving, 0, obstacles, signal, 79.45)
        out.append((sorted(got.tolist()), want))
    return monitor, out


@pytest.mark.parametrize("seed", range(4))
def test_incremental_monitor_matches_networkx_under_churn(seed):
    monitor, steps = churn(seed)
    assert all(got == want for got, want in steps)
    assert any(want for _, want in steps)  # some mover was cut off: the test has teeth
    # the standing graph was updated in place, not rebuilt each step
    assert monitor.updates >= 30 and monitor.recomputes <= 6
    assert monitor.splits > 0  # deletions that split a component were exercised


def test_churn_negative_control_a_monitor_that_never_splits_is_caught(monkeypatch):
    """Planted fault: deleting a bridge never splits its component; the comparison with
    networkx must notice on some seed."""
    from uuvnet.sim import components

    monkeypatch.setattr(components.DynamicComponents, "_split", lambda self, lab, seeds: None)
    wrong = sum(got != want for seed in range(4) for got, want in churn(seed)[1])
    assert wrong > 0


@pytest.mark.parametrize("seed", range(5))
def test_dynamic_components_match_networkx(seed):
    """Random node insertions and deletions on a sparse random graph (many bridges)."""
    from uuvnet.sim.components import DynamicComponents

    rng = np.random.default_rng(seed)
    n = 120
    full = nx.gnm_random_graph(n, 130, seed=seed)
    present = set(rng.choice(n, 60, replace=False).tolist())
    sub = full.subgraph(present)
    nodes = np.array(sorted(present))
    edges = np.array(list(sub.edges()), dtype=np.int64).reshape(-1, 2)
    g = DynamicComponents.from_edges(n, nodes, edges[:, 0], edges[:, 1])
    for _ in range(60):
        gone = rng.choice(sorted(present), size=3, replace=False).tolist()
        g.remove_nodes(gone)
        present -= set(gone)
        for u in rng.choice(sorted(set(range(n)) - present), size=3, replace=False).tolist():
            g.add_node(u)
            present.add(u)
            for v in full.neighbors(u):
                if v in present:
                    g.add_edge(u, v)
        ref = nx.connected_components(full.subgraph(present))
        want = sorted(sorted(c) for c in ref)
        labels = {}
        for u in present:
            labels.setdefault(int(g.label[u]), []).append(u)
        assert sorted(sorted(c) for c in labels.values()) == want
        assert all(g.label[u] == -1 for u in set(range(n)) - present)
    assert g.splits > 0


def moving_churn(seed, steps=30):
    """Standing UUVs while spheres sweep through: links open and close with no UUV
    changing. Returns the monitor and, per step, its cut-off movers and its partition of
    the standing UUVs, each with the networkx reference."""
    rng = np.random.default_rng(100 + seed)
    n = 150
    signal = SignalModel(SignalConfig())
    sweep = SphereSet(rng.uniform(0, 60, (2, 3)), rng.uniform(2, 4, 2), rng.normal(0, 1.5, (2, 3)))
    obstacles = ObstacleField([SphereSet(rng.uniform(0, 60, (6, 3)), rng.uniform(1, 3, 6)), sweep])
    monitor = Theorem1Monitor(obstacles, signal, 79.45)
    positions = rng.uniform(0, 60, (n, 3))
    p0 = np.full(n, 100.0)
    emitting = np.ones(n, dtype=bool)
    moving = np.zeros(n, dtype=bool)
    moving[rng.choice(np.arange(1, n), 6, replace=False)] = True
    out = []
    for k in range(steps):
        obstacles.advance(float(k))
        positions[moving] += rng.normal(0, 1, (int(moving.sum()), 3))
        tree = cKDTree(positions)
        got = monitor.disconnected(positions, p0, emitting, moving, 0, tree)
        want = reference_cut(positions, p0, emitting, moving, 0, obstacles, signal, 79.45)
        labels = monitor.graph.label
        mine: dict[int, list[int]] = {}
        for u in np.flatnonzero(~moving).tolist():
            mine.setdefault(int(labels[u]), []).append(u)
        ref = reference_graph(positions, p0, emitting & ~moving, obstacles, signal, 79.45)
        out.append(
            (
                (sorted(got.tolist()), partition(mine.values())),
                (want, partition(nx.connected_components(ref))),
            )
        )
    return monitor, out


@pytest.mark.parametrize("seed", [1, 2, 4])
def test_monitor_follows_moving_spheres_exactly(seed):
    monitor, steps = moving_churn(seed)
    assert all(got == want for got, want in steps)
    assert len({tuple(want[0]) for _, want in steps}) > 1  # the sweep changed who is cut off
    assert monitor.updates > 5  # updated in place around the spheres, not only rebuilt


def test_moving_spheres_negative_control_ignoring_the_sweep_is_caught(monkeypatch):
    """Planted fault: the UUVs near a moving sphere are not refreshed."""
    monkeypatch.setattr(
        Theorem1Monitor,
        "_near_spheres",
        lambda self, positions, p0, tree, spheres: np.zeros(len(positions), dtype=bool),
    )
    wrong = sum(got != want for seed in [1, 2, 4] for got, want in moving_churn(seed)[1])
    assert wrong > 0


@pytest.mark.parametrize("seed", range(6))
def test_connected_at_raised_power_equals_every_pair_tested(seed):
    """The root's component at raised powers (only links with an end outside the
    current component tested) equals networkx on every pair at the raised powers; the
    current component alone (no raising) is smaller in most worlds (the raise matters)."""
    from uuvnet.sim.checks import connected_at_raised_power

    rng = np.random.default_rng(seed)
    n, box = 70, 45.0  # every distance below the 173.7 m turning point
    positions = rng.uniform(0, box, (n, 3))
    obstacles = ObstacleField([SphereSet(rng.uniform(5, 40, (6, 3)), rng.uniform(2, 5, 6))])
    signal = SignalModel(SignalConfig())
    p0 = rng.choice([93.0, 95.0, 97.0], n)
    raised = np.maximum(p0, 101.0)
    members = rng.random(n) > 0.1
    root = int(np.flatnonzero(members)[0])
    got = connected_at_raised_power(root, positions, p0, raised, members, obstacles, signal, 79.45)
    g = reference_graph(positions, raised, members, obstacles, signal, 79.45)
    want = np.zeros(n, dtype=bool)
    want[list(nx.node_connected_component(g, root))] = True
    np.testing.assert_array_equal(got, want)
    current = nx.node_connected_component(
        reference_graph(positions, p0, members, obstacles, signal, 79.45), root
    )
    assert len(current) < want.sum() / 4  # mostly joined through outside-outside links
    with pytest.raises(ValueError):
        connected_at_raised_power(root, positions, raised, p0, members, obstacles, signal, 79.45)
