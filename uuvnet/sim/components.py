"""Connected components of an undirected graph under node insertions and deletions.

The Theorem 1 monitor keeps the true links among standing UUVs here, so a tick's cost
follows what changed rather than the fleet: inserting a node merges the components of
its neighbours (the smaller component is relabelled); deleting nodes searches from their
former neighbours in lockstep (one node per search in turn, searches that meet merge) and
stops as soon as at most one search is still running, so a split costs the size of the
pieces that broke off, not of the component that stays.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

import numpy as np


class DynamicComponents:
    """Component labels (``label[u] >= 0``; -1 for a node not in the graph) over ``n`` ids.

    Labels are opaque ints; two nodes are connected iff their labels are equal.
    """

    def __init__(self, n: int) -> None:
        self.label = np.full(n, -1, dtype=np.int64)
        self.adj: dict[int, set[int]] = {}
        self.members: dict[int, set[int]] = {}
        self.attached: dict[int, set[int]] = {}  # anchor -> nodes contracted into it
        self._next = 0
        self.splits = 0  # deletions that broke a component (for tests and the bench)

    # ------------------------------------------------------------------ building
    @classmethod
    def from_edges(
        cls, n: int, nodes: np.ndarray, a: np.ndarray, b: np.ndarray
    ) -> DynamicComponents:
        """The graph on ``nodes`` with edges a[k]-b[k], its components from scipy."""
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components

        g = cls(n)
        nodes = np.asarray(nodes, dtype=np.int64)
        if nodes.size == 0:
            return g
        adj: dict[int, set[int]] = {u: set() for u in nodes.tolist()}
        for x, y in zip(np.asarray(a).tolist(), np.asarray(b).tolist(), strict=True):
            adj[x].add(y)
            adj[y].add(x)
        g.adj = adj
        m = coo_matrix((np.ones(len(a)), (a, b)), shape=(n, n))
        _, comp = connected_components(m, directed=False)
        _, lab = np.unique(comp[nodes], return_inverse=True)
        g.label[nodes] = lab
        order = np.argsort(lab, kind="stable")
        cuts = np.flatnonzero(np.diff(lab[order])) + 1
        for k, group in enumerate(np.split(nodes[order], cuts)):
            g.members[k] = set(group.tolist())
        g._next = int(lab.max()) + 1
        return g

    def add_node(self, u: int, anchor: int | None = None) -> None:
        """A new node, alone, or *attached* to ``anchor``: contracted into it, with no
        edges of its own (the caller vouches that u and the anchor are linked). An
        anchor with attached nodes must not be removed (rebuild instead)."""
        if anchor is None:
            label = self._next
            self._next += 1
            self.members[label] = set()
            self.adj[u] = set()
        else:
            label = int(self.label[anchor])
            self.attached.setdefault(anchor, set()).add(u)
        self.label[u] = label
        self.members[label].add(u)

    def add_edge(self, x: int, y: int) -> None:
        """Link two nodes of the graph; their components merge."""
        self.adj[x].add(y)
        self.adj[y].add(x)
        self._merge(int(self.label[x]), int(self.label[y]))

    def _merge(self, la: int, lb: int) -> None:
        if la == lb:
            return
        if len(self.members[la]) < len(self.members[lb]):
            la, lb = lb, la
        moved = self.members.pop(lb)
        self.label[list(moved)] = la
        self.members[la] |= moved

    # ------------------------------------------------------------------ deleting
    def remove_nodes(self, nodes: Iterable[int]) -> None:
        """Delete nodes and their edges; split the components that fell apart."""
        nodes = list(nodes)
        for u in nodes:
            if self.attached.get(u):
                raise ValueError(f"node {u} has attached nodes; rebuild instead")
            for group in self.attached.values():
                group.discard(u)
            lab = int(self.label[u])
            self.members[lab].discard(u)
            if not self.members[lab]:
                del self.members[lab]
            self.label[u] = -1
        touched: dict[int, set[int]] = {}
        for u in nodes:
            for w in self.adj.pop(u, ()):
                lab = int(self.label[w])
                if lab >= 0:
                    self.adj[w].discard(u)
                    touched.setdefault(lab, set()).add(w)
        for lab, seeds in touched.items():
            if len(seeds) > 1:
                self._split(lab, list(seeds))

    def _split(self, lab: int, seeds: list[int]) -> None:
        """Lockstep searches from ``seeds`` (all labelled ``lab``); pieces found complete
        get new labels, the one search still running (if any) keeps ``lab``."""
        adj = self.adj
        k = len(seeds)
        parent = list(range(k))

        def find(x: int) -> int:
            while parent[x] != x:
                parent[x] = parent[parent[x]]
                x = parent[x]
            return x

        owner = {s: i for i, s in enumerate(seeds)}
        queues = [deque([s]) for s in seeds]
        while True:
            groups = {find(i) for i in range(k)}
            if len(groups) == 1:
                return  # every former neighbour is still connected to every other
            live = {find(i) for i in range(k) if queues[i]}
            if len(live) <= 1:
                break
            for i in range(k):
                q = queues[i]
                if not q:
                    continue
                x = q.popleft()
                gi = find(i)
                for y in adj[x]:
                    o = owner.get(y)
                    if o is None:
                        owner[y] = i
                        q.append(y)
                    else:
                        go = find(o)
                        if go != gi:
                            parent[go] = gi
        pieces: dict[int, set[int]] = {}
        for y, i in owner.items():
            g = find(i)
            if g not in live:
                pieces.setdefault(g, set()).add(y)
        if not live:  # every search finished: the largest piece keeps the label
            keep = max(pieces, key=lambda g: len(pieces[g]))
            del pieces[keep]
        rest = self.members[lab]
        for piece in pieces.values():
            new = self._next
            self._next += 1
            for anchor in [a for a in self.attached if a in piece]:
                piece |= self.attached[anchor]  # attached nodes follow their anchor
            rest -= piece
            self.members[new] = piece
            self.label[list(piece)] = new
            self.splits += 1
        if not rest:
            del self.members[lab]
