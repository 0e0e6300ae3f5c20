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


def reference_cut(positions, p0, emitting, moving, root, obstacles, signal, p_link):
    """networkx on a graph built pair by pair (no k-d tree, no caching)."""
    g = nx.Graph()
    ids = np.flatnonzero(emitting)
    g.add_nodes_from(ids.tolist())
    for a in ids:
        for b in ids:
            if a < b:
                d = np.linalg.norm(positions[a] - positions[b])
                if min(signal.mean_power(d, p0[a]), signal.mean_power(d, p0[b])) < p_link:
                    continue
                if not obstacles.segment_blocked(positions[a][None], positions[b][None])[0]:
                    g.add_edge(int(a), int(b))
    comp = nx.node_connected_component(g, root) if root in g else {root}
    return sorted(int(u) for u in np.flatnonzero(moving & emitting) if u not in comp)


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
