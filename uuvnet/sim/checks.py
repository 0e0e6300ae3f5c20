"""Per-run checks against references: Theorem 1 connectivity and the BFS tree (model §6-7)."""

from __future__ import annotations

from itertools import chain
from typing import TYPE_CHECKING

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from uuvnet.physics.links import BlockedTest, linked, segment_test
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel
from uuvnet.sim.components import DynamicComponents

if TYPE_CHECKING:
    import networkx as nx


def search_radius(
    signal: SignalModel, p_link_db: float, p0_max_db: float, positions: np.ndarray
) -> float:
    """How far a link can reach: the loudest emitter's range at ``p_link_db``, capped just
    beyond the extent of ``positions`` (no pair is farther apart)."""
    r = float(signal.range_for_power(p_link_db, float(p0_max_db)))
    return min(r, float(np.ptp(positions, axis=0).max()) * 2 + 1.0)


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
    r = search_radius(signal, p_link_db, float(p0_db.max()), positions)
    tree = cKDTree(positions) if tree is None else tree
    pairs = tree.query_pairs(r, output_type="ndarray")
    if pairs.size == 0:
        return pairs.reshape(0, 2)
    pairs = pairs[members[pairs[:, 0]] & members[pairs[:, 1]]]
    blocked = blocked or segment_test(obstacles, positions)
    return pairs[linked(signal, positions, p0_db, pairs[:, 0], pairs[:, 1], p_link_db, blocked)]


#: pairs whose lines of sight are tested between two relabellings of the components
CONNECT_CHUNK = 4096


def healthy_connectable(
    positions: np.ndarray,
    healthy: np.ndarray,
    obstacles: ObstacleField,
    signal: SignalModel,
    p_link_db: float,
    power_max_db: float,
) -> bool:
    """Can the healthy UUVs at ``positions`` form one connected graph when every one emits
    at full power ``power_max_db`` (true-link rule at ``p_link_db``, model §3, 8)? Healthy
    UUVs left out are a failure of the protocol only when this holds.

    Kruskal's order without the weights: candidate pairs in shells of growing distance,
    nearest first, and a line of sight is tested only for a pair that would join two
    components not joined yet. At full power one UUV hears most of the fleet, so testing
    every pair in range asks N^2 / 2 lines of sight; this asks about N for a connected
    fleet (the same answer: tests/sim/test_dynamic.py checks it against networkx)."""
    members = np.asarray(healthy, dtype=bool)
    ids = np.flatnonzero(members)
    n = ids.size
    if n <= 1:
        return True
    pos = positions[ids]
    p0 = np.full(len(positions), float(power_max_db))
    r_max = search_radius(signal, p_link_db, power_max_db, pos)
    tree = cKDTree(pos)
    blocked = segment_test(obstacles, positions)
    nearest = tree.query(pos, k=2)[0][:, 1]
    r = min(r_max, max(float(np.median(nearest)) * 4.0, 1e-6))
    labels = np.arange(n)
    edges: list[np.ndarray] = []
    inner = -1.0
    while True:
        pairs = tree.query_pairs(r, output_type="ndarray")
        if pairs.size:
            d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
            shell = d > inner
            pairs, d = pairs[shell], d[shell]
            pairs = pairs[np.argsort(d, kind="stable")]
        for k in range(0, len(pairs), CONNECT_CHUNK):
            chunk = pairs[k : k + CONNECT_CHUNK]
            chunk = chunk[labels[chunk[:, 0]] != labels[chunk[:, 1]]]
            if chunk.size == 0:
                continue
            a, b = ids[chunk[:, 0]], ids[chunk[:, 1]]
            ok = linked(signal, positions, p0, a, b, p_link_db, blocked)
            if ok.any():
                edges.append(chunk[ok])
                e = np.concatenate(edges)
                adj = coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
                count, labels = connected_components(adj, directed=False)
                if count == 1:
                    return True
        if r >= r_max:
            return False
        inner, r = r, min(2.0 * r, r_max)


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


def connected_at_raised_power(
    root: int,
    positions: np.ndarray,
    p0_db: np.ndarray,
    raised_db: np.ndarray,
    members: np.ndarray,
    obstacles: ObstacleField,
    signal: SignalModel,
    p_link_db: float,
    blocked: BlockedTest | None = None,
) -> np.ndarray:
    """Mask of members connected to ``root`` by true links at the powers ``raised_db``
    (>= ``p0_db`` everywhere), found without testing every pair in the raised range.

    Every link at ``p0_db`` is one at ``raised_db`` (a louder emitter is heard farther,
    the line of sight is the same), so the root's component at ``p0_db`` stays in it;
    only links with an end outside that component can add members, and only those are
    tested at the raised range. Exact: the same mask as :func:`connected_to` on
    :func:`link_pairs` at ``raised_db`` (tests/sim/test_checks.py).
    """
    if np.any(raised_db < p0_db):
        raise ValueError("raised powers must not be below the current ones")
    n = len(positions)
    tree = cKDTree(positions)
    blocked = blocked or segment_test(obstacles, positions)
    base = link_pairs(positions, p0_db, members, obstacles, signal, p_link_db, tree, blocked)
    mask = connected_to(root, n, base)
    outside = np.flatnonzero(members & ~mask)
    if outside.size == 0:
        return mask
    r = search_radius(signal, p_link_db, float(raised_db.max()), positions)
    near = tree.query_ball_point(positions[outside], r)
    i = np.repeat(outside, [len(v) for v in near])
    j = np.fromiter(chain.from_iterable(near), np.int64, len(i))
    keep = (i != j) & members[j] & ((i < j) | mask[j])  # each outside pair once
    i, j = i[keep], j[keep]
    extra = np.stack([i, j], axis=1)[linked(signal, positions, raised_db, i, j, p_link_db, blocked)]
    return connected_to(root, n, np.concatenate([base.reshape(-1, 2), extra]))


def discovered_graph(heard: dict[int, set[int] | dict], members: set[int]) -> nx.Graph:
    """The neighbour graph the UUVs measured: i~j iff each heard the other (section 3.3)."""
    import networkx as nx  # imported on the first tree, not at start-up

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
    import networkx as nx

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

    * The true links among standing UUVs are kept in a :class:`DynamicComponents` graph
      and updated only for the UUVs that changed since the last check (started or
      stopped moving, changed power or place, stopped emitting): their links are tested,
      the rest stands. Moving spheres change the UUVs within link range of where they
      were at the last check and where they are now. A change of root, other moving
      obstacles, or a change of a large part of the standing set rebuilds the graph from
      scratch instead.
    * The UUVs gathered at the root are contracted into it: a standing UUV inside the
      root's obstacle-free ball that hears and is heard by the root is linked to it for
      sure, so the dense cluster of arrivals costs no pair tests.
    * Each tick, a mover linked to a standing target in the root's component is connected
      (the argument of Theorem 1's proof); only when some mover is not are all the
      movers' links tested, against the components and each other.

    Exact: the same answer as :func:`connected_to` on :func:`link_pairs` of everyone
    (``tests/sim/test_checks.py`` compares them with networkx).
    """

    #: rebuild from scratch when more than this share of the standing set changed
    REBUILD_SHARE = 0.25

    def __init__(
        self, obstacles: ObstacleField, signal: SignalModel, p_link_db: float, blocked=None
    ) -> None:
        self.obstacles = obstacles
        self.signal = signal
        self.p_link_db = p_link_db
        self.blocked = blocked
        self.graph: DynamicComponents | None = None
        self._pos = np.zeros((0, 3))
        self._p0 = np.zeros(0)
        self._standing = np.zeros(0, dtype=bool)
        self._core = np.zeros(0, dtype=bool)  # contracted into the root
        self._root = -1
        self._rho = 0.0  # the root's clearance: its obstacle-free ball
        self._spheres = (np.zeros((0, 3)), np.zeros(0))  # moving spheres at the last check
        self.recomputes = 0  # rebuilds from scratch
        self.updates = 0  # incremental updates
        self.link_tests = 0  # pairs handed to the true-link rule (the cost that matters)
        self._old_splits = 0

    @property
    def splits(self) -> int:
        """Updates in which a standing component fell apart (since the first check)."""
        return self._old_splits + (self.graph.splits if self.graph is not None else 0)

    def _range(self, p0_db: float) -> float:
        return float(self.signal.range_for_power(self.p_link_db, p0_db))

    def _linked(self, positions, p0, i, j) -> np.ndarray:
        """The true link rule for index arrays i, j (:func:`uuvnet.physics.links.linked`)."""
        self.link_tests += len(i)
        blocked = self.blocked or segment_test(self.obstacles, positions)
        return linked(self.signal, positions, p0, i, j, self.p_link_db, blocked)

    def _core_of(self, positions, p0, ids, root) -> np.ndarray:
        """Mask of ``ids`` contracted into the standing root: inside its free ball (the
        segment is clear) and heard both ways."""
        d = np.linalg.norm(positions[ids] - positions[root], axis=1)
        out = (d <= self._rho) & (ids != root)
        if out.any():
            idx = np.flatnonzero(out)
            out[idx] = linked(
                self.signal,
                positions,
                p0,
                ids[idx],
                np.full(idx.size, root),
                self.p_link_db,
                lambda i, j: np.zeros(len(i), dtype=bool),
            )
        return out

    def _standing_components(self, positions, p0, standing, root, tree=None) -> np.ndarray:
        """Component label per standing UUV (-1 for the others), kept up to date."""
        g = self.graph
        n = len(positions)
        spheres = self._moving_spheres()
        if (
            g is None
            or len(self._standing) != n
            or root != self._root
            or bool(standing[root]) != bool(self._standing[root])
            or spheres is None
        ):
            return self._rebuild(positions, p0, standing, root)
        was = self._standing
        same = (p0 == self._p0) & (positions == self._pos).all(axis=1)
        if spheres[0].size:
            same &= ~self._near_spheres(positions, p0, tree, spheres)
        self._spheres = spheres
        removed = was & ~(standing & same)
        added = standing & ~(was & same)
        n_rem, n_add = int(removed.sum()), int(added.sum())
        if n_rem == 0 and n_add == 0:
            return g.label
        if (
            removed[root]
            or self._core[removed].any()
            or n_rem + n_add > self.REBUILD_SHARE * max(int(standing.sum()), 1)
        ):
            return self._rebuild(positions, p0, standing, root)
        self.updates += 1
        if n_rem:
            self._core[removed] = False
            g.remove_nodes(np.flatnonzero(removed).tolist())
        self._standing = standing.copy()
        self._pos[added] = positions[added]
        self._p0[added] = p0[added]
        if n_add:
            self._insert(positions, p0, np.flatnonzero(added), root, tree)
        return g.label

    def _moving_spheres(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Centres and radii of the moving spheres now; None if something else moves
        (then every check rebuilds)."""
        parts = getattr(self.obstacles, "parts", [self.obstacles])
        if any(p.moving and not isinstance(p, SphereSet) for p in parts):
            return None
        centers, radii = self.obstacles.moving_spheres()
        return np.array(centers, dtype=float).reshape(-1, 3), np.asarray(radii, dtype=float)

    def _near_spheres(self, positions, p0, tree, spheres) -> np.ndarray:
        """UUVs whose links a moving sphere may have changed: within link range plus the
        radius of a moving sphere at the last check or now (a link's segment lies within
        link range of either end)."""
        tree = cKDTree(positions) if tree is None else tree
        r = self._range(float(p0.max()))
        near = np.zeros(len(positions), dtype=bool)
        for centers, radii in (self._spheres, spheres):
            for c, rad in zip(centers, radii, strict=True):
                near[tree.query_ball_point(c, r + float(rad))] = True
        return near

    def _rebuild(self, positions, p0, standing, root) -> np.ndarray:
        n = len(positions)
        self.recomputes += 1
        self._spheres = self._moving_spheres() or (np.zeros((0, 3)), np.zeros(0))
        self._old_splits = self.splits
        self._pos, self._p0 = positions.copy(), p0.copy()
        self._standing, self._root = standing.copy(), root
        self._core = np.zeros(n, dtype=bool)
        ids = np.flatnonzero(standing)
        if standing[root]:
            clearance = float(self.obstacles.signed_distance(positions[root][None])[0])
            self._rho = max(clearance, 0.0)
            self._core[ids[self._core_of(positions, p0, ids, root)]] = True
        rest = ids[~self._core[ids]]  # the root among them when it stands
        core = np.flatnonzero(self._core)
        r = self._range(float(p0.max()))
        a = [np.zeros(0, dtype=np.int64)]
        b = [np.zeros(0, dtype=np.int64)]
        if rest.size > 1:
            local = cKDTree(positions[rest]).query_pairs(r, output_type="ndarray")
            if local.size:
                cand = rest[local]
                ok = self._linked(positions, p0, cand[:, 0], cand[:, 1])
                a.append(cand[ok, 0])
                b.append(cand[ok, 1])
        if core.size and rest.size:  # links from the rest to the root's cluster
            lists = cKDTree(positions[core]).query_ball_point(positions[rest], r)
            u = np.repeat(rest, [len(x) for x in lists])
            w = core[np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=len(u))]
            if u.size:
                ok = self._nearest_first(positions, p0, u, w, u)
                linked_u = np.unique(u[ok])
                linked_u = linked_u[linked_u != root]
                a.append(linked_u)
                b.append(np.full(linked_u.size, root))
        self.graph = DynamicComponents.from_edges(n, rest, np.concatenate(a), np.concatenate(b))
        for v in core.tolist():
            self.graph.add_node(v, anchor=root)
        return self.graph.label

    def _insert(self, positions, p0, new, root, tree) -> None:
        """Add standing UUVs ``new`` and test their links to every standing UUV."""
        g = self.graph
        standing = self._standing
        if standing[root]:
            core_new = new[self._core_of(positions, p0, new, root)]
            self._core[core_new] = True
            for v in core_new.tolist():
                g.add_node(v, anchor=root)
        for v in new[~self._core[new]].tolist():
            g.add_node(v)
        tree = cKDTree(positions) if tree is None else tree
        r = self._range(float(p0.max()))
        lists = tree.query_ball_point(positions[new], r, return_sorted=False)
        a = np.repeat(new, [len(x) for x in lists])
        b = np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=len(a))
        is_new = np.zeros(len(positions), dtype=bool)
        is_new[new] = True
        keep = (a != b) & standing[b] & (~is_new[b] | (a < b))  # each new pair once
        a, b = a[keep], b[keep]
        core = self._core.copy()
        if standing[root]:
            core[root] = True  # the root stands for its cluster
        ca, cb = core[a], core[b]
        plain = ~ca & ~cb
        if plain.any():
            x, y = a[plain], b[plain]
            ok = self._linked(positions, p0, x, y)
            for i, j in zip(x[ok].tolist(), y[ok].tolist(), strict=True):
                g.add_edge(i, j)
        mixed = ca != cb
        if mixed.any():  # one end in the root's cluster: one link to it is enough
            u = np.where(ca, b, a)[mixed]
            w = np.where(ca, a, b)[mixed]
            fresh = np.array([root not in g.adj[x] for x in u.tolist()], dtype=bool)
            u, w = u[fresh], w[fresh]
            if u.size:
                ok = self._nearest_first(positions, p0, u, w, u)
                for x in np.unique(u[ok]).tolist():
                    g.add_edge(x, root)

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
        is connected. ``tree`` is a k-d tree of ``positions``.
        """
        movers = np.flatnonzero(moving & emitting)
        if movers.size == 0:
            return movers
        standing = emitting & ~moving
        labels = self._standing_components(positions, p0, standing, root, tree)
        n = len(positions)
        # graph nodes: a standing UUV is its component's label (>= 0), a mover -(1 + id)
        root_node = int(labels[root]) if standing[root] else -(1 + root)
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
        a_node = -(1 + m_idx)
        b_node = np.where(moving[other], -(1 + other), labels[other])
        span = int(labels.max(initial=0)) + n + 2
        ok = self._nearest_first(positions, p0, m_idx, other, m_idx * span + (b_node + n + 1))
        known = np.flatnonzero(via_target)
        pairs_a = np.concatenate([a_node[ok], -(1 + known)])
        pairs_b = np.concatenate([b_node[ok], np.full(known.size, root_node)])
        seen = reachable(root_node, pairs_a.tolist(), pairs_b.tolist())
        return np.array([u for u in todo.tolist() if -(1 + u) not in seen], dtype=np.int64)
