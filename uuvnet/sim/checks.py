"""Per-run checks against references: Theorem 1 connectivity and the BFS tree (model §6-7)."""

from __future__ import annotations

from itertools import chain

import networkx as nx
import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from uuvnet.physics.links import BlockedTest, linked, segment_test
from uuvnet.physics.obstacles import ObstacleField
from uuvnet.physics.signal import SignalModel


def link_pairs(
    positions: np.ndarray,
    p0_db: np.ndarray,
    members: np.ndarray,
    obstacles: ObstacleField,
    signal: SignalModel,
    p_link_db: float,
    tree: cKDTree | None = None,
    blocked: BlockedTest | None = None,
) -> np.ndarray:
    """Pairs (E,2) of members that are truly linked (:func:`uuvnet.physics.links.linked`)
    at ``p_link_db``. ``blocked(i, j)`` may supply a cached line-of-sight test (the
    world's); by default the obstacles are asked."""
    r = float(signal.range_for_power(p_link_db, float(p0_db.max())))
    r = min(r, float(np.ptp(positions, axis=0).max()) * 2 + 1.0)
    tree = cKDTree(positions) if tree is None else tree
    pairs = tree.query_pairs(r, output_type="ndarray")
    if pairs.size == 0:
        return pairs.reshape(0, 2)
    pairs = pairs[members[pairs[:, 0]] & members[pairs[:, 1]]]
    blocked = blocked or segment_test(obstacles, positions)
    return pairs[linked(signal, positions, p0_db, pairs[:, 0], pairs[:, 1], p_link_db, blocked)]


def reachable(start: int, a: list[int], b: list[int]) -> set[int]:
    """Nodes reachable from ``start`` over the undirected edges a[k]-b[k] (BFS)."""
    adjacency: dict[int, list[int]] = {}
    for x, y in zip(a, b, strict=True):
        adjacency.setdefault(x, []).append(y)
        adjacency.setdefault(y, []).append(x)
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
    return seen


def connected_to(root: int, n: int, pairs: np.ndarray) -> np.ndarray:
    """Boolean mask (n,) of UUVs in the root's connected component."""
    if pairs.size == 0:
        mask = np.zeros(n, dtype=bool)
        mask[root] = True
        return mask
    if len(pairs) <= 4096:  # small graphs: a plain BFS beats building a sparse matrix
        mask = np.zeros(n, dtype=bool)
        mask[list(reachable(root, pairs[:, 0].tolist(), pairs[:, 1].tolist()))] = True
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

    * Links among standing UUVs do not change while they stand, so their connected
      components are computed once per change of the standing set (or of any power).
      The UUVs gathered at the root are contracted first: every standing UUV inside the
      root's obstacle-free ball and within link range is linked to the root, so the
      dense cluster of arrivals costs no pair tests.
    * Each tick, a mover linked to a standing target in the root's component is connected
      (the argument of Theorem 1's proof); only when some mover is not are all the
      movers' links tested, against the components and each other.

    Exact: the same answer as :func:`connected_to` on :func:`link_pairs` of everyone
    (``tests/sim/test_checks.py`` compares them with networkx).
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

    def _range(self, p0_db: float) -> float:
        return float(self.signal.range_for_power(self.p_link_db, p0_db))

    def _linked(self, positions, p0, i, j) -> np.ndarray:
        """The true link rule for index arrays i, j (:func:`uuvnet.physics.links.linked`)."""
        blocked = self.blocked or segment_test(self.obstacles, positions)
        return linked(self.signal, positions, p0, i, j, self.p_link_db, blocked)

    def _standing_components(self, positions, p0, standing, root) -> np.ndarray:
        key = (standing.tobytes(), p0.tobytes(), root)
        if key == self._key:
            return self._labels
        n = len(positions)
        labels = np.arange(n)
        ids = np.flatnonzero(standing)
        if standing[root] and ids.size > 1:
            # the root's cluster: inside its free ball and within range, linked for sure
            clearance = float(self.obstacles.signed_distance(positions[root][None])[0])
            rho = min(max(clearance, 0.0), self._range(float(p0[ids].min())))
            d_root = np.linalg.norm(positions[ids] - positions[root], axis=1)
            core = ids[d_root <= rho]
            rest = ids[d_root > rho]
        else:
            core, rest = ids[:0], ids
        r = self._range(float(p0.max()))
        pairs = [np.zeros((0, 2), dtype=np.int64)]
        if rest.size > 1:
            local = cKDTree(positions[rest]).query_pairs(r, output_type="ndarray")
            if local.size:
                cand = rest[local]
                pairs.append(cand[self._linked(positions, p0, cand[:, 0], cand[:, 1])])
        if core.size and rest.size:  # links from the rest to the root's cluster
            lists = cKDTree(positions[core]).query_ball_point(positions[rest], r)
            a = np.repeat(rest, [len(x) for x in lists])
            b = core[np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=len(a))]
            if a.size:
                ok = self._nearest_first(positions, p0, a, b, a)
                pairs.append(np.stack([a[ok], np.full(int(ok.sum()), root)], axis=1))
        edges = np.concatenate(pairs)
        if core.size:
            edges = np.concatenate([edges, np.stack([core, np.full(core.size, root)], axis=1)])
        if edges.size:
            adj = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
            _, labels = connected_components(adj, directed=False)
        self._labels, self._key = labels, key
        self.recomputes += 1
        return labels

    def _nearest_first(self, positions, p0, a, b, group) -> np.ndarray:
        """Links a-b tested nearest first within each group, the others of a group only
        while none of it is linked; returns the mask of linked pairs found."""
        d = np.linalg.norm(positions[a] - positions[b], axis=1)
        order = np.lexsort((d, group))
        inv = np.empty_like(order)
        inv[order] = np.arange(len(order))
        a_s, b_s, g_s = a[order], b[order], group[order]
        first = np.ones(len(g_s), dtype=bool)
        first[1:] = g_s[1:] != g_s[:-1]
        ok = np.zeros(len(g_s), dtype=bool)
        ok[first] = self._linked(positions, p0, a_s[first], b_s[first])
        more = ~first & ~np.isin(g_s, g_s[ok])
        if more.any():
            ok[more] = self._linked(positions, p0, a_s[more], b_s[more])
        return ok[inv]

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
        of Theorem 1's proof: a mover linked to a standing target in the root's component
        is connected.
        """
        movers = np.flatnonzero(moving & emitting)
        if movers.size == 0:
            return movers
        standing = emitting & ~moving
        labels = self._standing_components(positions, p0, standing, root)
        n = len(positions)
        root_node = int(labels[root]) if standing[root] else n + root
        via_target = np.zeros(n, dtype=bool)  # movers connected through their target
        if targets is not None:
            tgt = targets[movers]
            cand = (tgt >= 0) & standing[np.maximum(tgt, 0)]
            cand &= labels[np.maximum(tgt, 0)] == root_node
            if cand.any():
                m = movers[cand]
                via_target[m[self._linked(positions, p0, m, targets[m])]] = True
        todo = movers[~via_target[movers]]
        if todo.size == 0:
            return todo
        # some mover is not linked to its target: test every mover's links (a connected
        # mover can still bridge another component to the root's)
        r = self._range(float(p0.max()))
        lists = tree.query_ball_point(positions[movers], r)
        m_idx = np.repeat(movers, [len(x) for x in lists])
        other = np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=len(m_idx))
        keep = (other != m_idx) & emitting[other]
        m_idx, other = m_idx[keep], other[keep]
        # nodes: a standing UUV is its component, a mover is n + its id
        a_node = n + m_idx
        b_node = np.where(moving[other], n + other, labels[other])
        ok = self._nearest_first(positions, p0, m_idx, other, a_node * (2 * n) + b_node)
        known = np.flatnonzero(via_target)
        pairs_a = np.concatenate([a_node[ok], n + known])
        pairs_b = np.concatenate([b_node[ok], np.full(known.size, root_node)])
        seen = reachable(root_node, pairs_a.tolist(), pairs_b.tolist())
        return np.array([u for u in todo.tolist() if n + u not in seen], dtype=np.int64)
