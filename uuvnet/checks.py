"""Per-run checks against references: Theorem 1 connectivity and the BFS tree (SPEC 6-7)."""

from __future__ import annotations

import networkx as nx
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from uuvnet.obstacles import ObstacleField
from uuvnet.signal import SignalModel


def link_pairs(
    positions: np.ndarray,
    p0_db: np.ndarray,
    members: np.ndarray,
    obstacles: ObstacleField,
    signal: SignalModel,
    p_link_db: float,
    tree: cKDTree | None = None,
    blocked=None,
) -> np.ndarray:
    """Pairs (E,2) of members with clear line of sight and noise-free power >= p_link both
    ways, each UUV emitting at its own P0. ``blocked(i, j)`` may supply a cached
    line-of-sight test (the world's); by default the obstacles are asked."""
    r = float(signal.range_for_power(p_link_db, float(p0_db.max())))
    r = min(r, float(np.ptp(positions, axis=0).max()) * 2 + 1.0)
    tree = cKDTree(positions) if tree is None else tree
    pairs = tree.query_pairs(r, output_type="ndarray")
    if pairs.size == 0:
        return pairs.reshape(0, 2)
    pairs = pairs[members[pairs[:, 0]] & members[pairs[:, 1]]]
    d = np.linalg.norm(positions[pairs[:, 0]] - positions[pairs[:, 1]], axis=1)
    ok = (signal.mean_power(d, p0_db[pairs[:, 0]]) >= p_link_db) & (
        signal.mean_power(d, p0_db[pairs[:, 1]]) >= p_link_db
    )
    pairs = pairs[ok]
    if pairs.size:
        if blocked is None:
            hit = obstacles.segment_blocked(positions[pairs[:, 0]], positions[pairs[:, 1]])
        else:
            hit = blocked(pairs[:, 0], pairs[:, 1])
        pairs = pairs[~hit]
    return pairs


def connected_to(root: int, n: int, pairs: np.ndarray) -> np.ndarray:
    """Boolean mask (n,) of UUVs in the root's connected component."""
    if pairs.size == 0:
        mask = np.zeros(n, dtype=bool)
        mask[root] = True
        return mask
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(adj, directed=False)
    return labels == labels[root]


def discovered_graph(heard: dict[int, set[int] | dict], members: set[int]) -> nx.Graph:
    """The neighbour graph the UUVs measured: i~j iff each heard the other (section 3.3)."""
    g = nx.Graph()
    g.add_nodes_from(members)
    for i in members:
        for j in heard.get(i, ()):
            if j in members and i in heard.get(j, ()) and i < j:
                g.add_edge(i, j)
    return g


def bfs_check(
    graph: nx.Graph, root: int, hops: dict[int, float], parents: dict[int, int | None]
) -> dict[str, int | bool]:
    """Compare the distributed tree with networkx shortest paths on the same graph."""
    ref = nx.single_source_shortest_path_length(graph, root)
    mismatches = sum(1 for u, h in ref.items() if hops.get(u) != h)
    invalid = 0
    for u, p in parents.items():
        if u == root or u not in ref:
            continue
        if p is None or not graph.has_edge(u, p) or hops.get(p) != hops.get(u, -1) - 1:
            invalid += 1
    return {
        "bfs_hops_match_networkx": mismatches == 0,
        "bfs_hop_mismatches": mismatches,
        "bfs_invalid_parents": invalid,
        "bfs_reachable": len(ref),
    }
