"""Per-run checks against references: Theorem 1 connectivity and the BFS tree (SPEC 6-7)."""

from __future__ import annotations

from itertools import chain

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
    if len(pairs) <= 4096:  # small graphs: a plain BFS beats building a sparse matrix
        adjacency: dict[int, list[int]] = {}
        for a, b in pairs.tolist():
            adjacency.setdefault(a, []).append(b)
            adjacency.setdefault(b, []).append(a)
        mask = np.zeros(n, dtype=bool)
        mask[root] = True
        frontier = [root]
        while frontier:
            nxt = []
            for u in frontier:
                for v in adjacency.get(u, ()):
                    if not mask[v]:
                        mask[v] = True
                        nxt.append(v)
            frontier = nxt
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


class Theorem1Monitor:
    """Theorem 1 per tick, incrementally: which moving UUVs are cut off from the root?

    Links among standing UUVs do not change while they stand, so their connected
    components are computed once per change of the standing set (or of any power); each
    tick then only tests the links of the movers, and joins movers and components in a
    small graph. Same answer as :func:`connected_to` on :func:`link_pairs` of everyone.
    """

    def __init__(
        self, obstacles: ObstacleField, signal: SignalModel, p_link_db: float, blocked=None
    ) -> None:
        self.obstacles = obstacles
        self.signal = signal
        self.p_link_db = p_link_db
        self.blocked = blocked
        self._key: tuple | None = None
        self._labels = np.zeros(0, dtype=np.int64)
        self.recomputes = 0

    def _standing_components(self, positions, p0, standing, tree) -> np.ndarray:
        key = (standing.tobytes(), p0.tobytes())
        if key != self._key:
            n = len(positions)
            pairs = link_pairs(
                positions, p0, standing, self.obstacles, self.signal, self.p_link_db,
                tree, self.blocked,
            )  # fmt: skip
            if pairs.size:
                adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
                _, labels = connected_components(adj, directed=False)
            else:
                labels = np.arange(n)
            self._labels = labels
            self._key = key
            self.recomputes += 1
        return self._labels

    def _blocked(self, positions, i, j):
        if self.blocked is None:
            return self.obstacles.segment_blocked(positions[i], positions[j])
        return self.blocked(i, j)

    def _all_linked_to_targets(self, positions, p0, standing, labels, root, movers, tgt):
        if (tgt < 0).any() or not standing[tgt].all() or not standing[root]:
            return False
        if (labels[tgt] != labels[root]).any():
            return False
        d = np.linalg.norm(positions[movers] - positions[tgt], axis=1)
        ok = (self.signal.mean_power(d, p0[movers]) >= self.p_link_db) & (
            self.signal.mean_power(d, p0[tgt]) >= self.p_link_db
        )
        return bool(ok.all()) and not self._blocked(positions, movers, tgt).any()

    def disconnected(
        self,
        positions: np.ndarray,
        p0: np.ndarray,
        emitting: np.ndarray,
        moving: np.ndarray,
        root: int,
        tree: cKDTree,
        targets: np.ndarray | None = None,
    ) -> np.ndarray:
        """Ids of moving UUVs not connected to ``root`` in the true neighbour graph.

        ``targets`` (each mover's current path node, -1 for none) enables the fast path
        of Theorem 1's own proof: a mover linked to a standing target in the root's
        component is connected; only when some mover is not is the full test made.
        """
        movers = np.flatnonzero(moving & emitting)
        if movers.size == 0:
            return movers
        standing = emitting & ~moving
        labels = self._standing_components(positions, p0, standing, tree)
        n = len(positions)
        if targets is not None and self._all_linked_to_targets(
            positions, p0, standing, labels, root, movers, targets[movers]
        ):
            return movers[:0]
        r = float(self.signal.range_for_power(self.p_link_db, float(p0.max())))
        lists = tree.query_ball_point(positions[movers], r)
        m_idx = np.repeat(movers, [len(x) for x in lists])
        other = np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=len(m_idx))
        keep = (other != m_idx) & emitting[other]
        m_idx, other = m_idx[keep], other[keep]
        if m_idx.size:
            d = np.linalg.norm(positions[m_idx] - positions[other], axis=1)
            ok = (self.signal.mean_power(d, p0[m_idx]) >= self.p_link_db) & (
                self.signal.mean_power(d, p0[other]) >= self.p_link_db
            )
            m_idx, other = m_idx[ok], other[ok]
        # a mover needs one clear link per neighbouring component: test the nearest
        # candidate of each (mover, component) first, the others only where it is blocked
        a_node = n + m_idx
        b_node = np.where(moving[other], n + other, labels[other])
        group = a_node * (2 * n) + b_node
        d = np.linalg.norm(positions[m_idx] - positions[other], axis=1)
        order = np.lexsort((d, group))
        m_idx, other, group = m_idx[order], other[order], group[order]
        a_node, b_node = a_node[order], b_node[order]
        first = np.ones(len(group), dtype=bool)
        first[1:] = group[1:] != group[:-1]
        clear = np.zeros(len(group), dtype=bool)
        if first.any():
            clear[first] = ~self._blocked(positions, m_idx[first], other[first])
        linked_groups = group[clear]
        rest = ~first & ~np.isin(group, linked_groups)
        if rest.any():
            clear[rest] = ~self._blocked(positions, m_idx[rest], other[rest])
        span = 2 * n
        edges = np.unique(a_node[clear] * span + b_node[clear])
        adjacency: dict[int, set[int]] = {}
        for na, nb in zip((edges // span).tolist(), (edges % span).tolist(), strict=True):
            adjacency.setdefault(na, set()).add(nb)
            adjacency.setdefault(nb, set()).add(na)
        start = n + root if moving[root] else int(labels[root])
        seen = {start}
        frontier = [start]
        while frontier:
            nxt = []
            for u in frontier:
                for v in adjacency.get(u, ()):
                    if v not in seen:
                        seen.add(v)
                        nxt.append(v)
            frontier = nxt
        return np.array([u for u in movers.tolist() if n + u not in seen], dtype=np.int64)
