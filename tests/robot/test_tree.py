"""Algorithm 1's state (uuvnet/robot/tree.py) without SimPy: a message-queue driver over
networkx graphs; hop counts and parents against networkx's BFS, subtrees against
networkx's descendants."""

from __future__ import annotations

import random
from collections import deque

import networkx as nx
import pytest

from uuvnet.robot.tree import Offer, TreeState


def run_bfs(
    g: nx.Graph,
    root: int,
    order: str = "fifo",
    cls=TreeState,
    seed: int = 0,
    first: dict[int, frozenset[int]] | None = None,
    drop_leaves: bool = False,
):
    """Deliver hop counts, acknowledgements and subtree reports between TreeStates:
    in sending order (fifo) or from a random link each time (per link in order, as an
    acoustic link delivers); returns every UUV's final state. ``first`` collects each
    UUV's first complete subtree (the root starts Algorithm 2 on its first).
    ``drop_leaves``: every "I leave you" (a UUV's decline to its old parent) is lost."""
    rng = random.Random(seed)
    states = {u: cls(u, u == root) for u in g}
    for u in g:
        states[u].heard = {v: 0.0 for v in g[u]}
    links: dict[tuple[int, int], deque] = {}
    sent: deque = deque()  # links in the order their messages were sent (fifo)
    reported: dict[int, frozenset[int]] = {}

    def send(kind, u, v, data):
        links.setdefault((u, v), deque()).append((kind, data))
        sent.append((u, v))

    def broadcast(u):
        st = states[u]
        st.pending = set(st.heard) - {st.parent}
        for v in st.heard:
            send("hop", u, v, (int(st.hops), st.path, frozenset(st.heard)))

    broadcast(root)
    while sent:
        if order == "random":
            busy = sorted(k for k, q in links.items() if q)
            u, v = busy[rng.randrange(len(busy))]
            sent.remove((u, v))
        else:
            u, v = sent.popleft()
        kind, data = links[(u, v)].popleft()
        st = states[v]
        if kind == "hop":
            offer, old = st.offer(u, *data)
            if offer is Offer.ADOPT:
                if old is not None and not drop_leaves:
                    send("ack", v, old, (False, True))
                send("ack", v, u, (True, True))
                reported.pop(v, None)
                broadcast(v)
            elif offer in (Offer.CONFIRM, Offer.DECLINE, Offer.DECLINE_STRANGER):
                send("ack", v, u, (offer is Offer.CONFIRM, offer is not Offer.DECLINE_STRANGER))
        elif kind == "ack":
            st.acked(u, *data)
        else:
            st.reported(u, *data)
        desc = st.convergecast()
        if desc is not None and st.is_root and st.missing():
            desc = None  # the root knows its tree is partial: it does not start
        if desc is not None and first is not None:
            first.setdefault(v, desc)
        if desc is not None and not st.is_root and reported.get(v) != (desc, st.reach()):
            reported[v] = (desc, st.reach())
            send("report", v, st.parent, (desc, st.edges(), st.reach()))
    return states


def _graph(n: int, seed: int) -> nx.Graph:
    for k in range(100):
        g = nx.random_geometric_graph(n, 0.3, seed=seed * 100 + k)
        if nx.is_connected(g):
            return g
    raise AssertionError("no connected graph")


@pytest.mark.parametrize("order", ["fifo", "random"])
@pytest.mark.parametrize("seed", range(4))
def test_hop_counts_parents_and_subtrees_match_networkx(order, seed):
    g = _graph(30, seed)
    root = seed % 30
    states = run_bfs(g, root, order, seed=seed)
    ref = nx.single_source_shortest_path_length(g, root)
    assert {u: st.hops for u, st in states.items()} == ref  # eq 9
    tree = nx.DiGraph()
    for u, st in states.items():
        if u == root:
            assert st.parent is None
            continue
        assert g.has_edge(u, st.parent) and ref[st.parent] == ref[u] - 1
        assert st.path[0] == st.parent and st.path[-1] == root
        tree.add_edge(st.parent, u)
    for u, st in states.items():  # the convergecast: every UUV knows its subtree
        want = nx.descendants(tree, u) if u in tree else set()
        assert st.descendants == frozenset(want), u
        assert st.children == set(tree.successors(u)) if u in tree else not st.children
    assert states[root].descendants == frozenset(g) - {root}


def test_a_convergecast_that_skips_reports_is_caught():
    """Negative control: a tree state that reports before its children did."""

    class Hasty(TreeState):
        def convergecast(self, discovered=True):
            if self.pending or self.hops == float("inf"):
                return None
            self.descendants = frozenset(self.children)
            return self.descendants

    g = _graph(30, 1)
    states = run_bfs(g, 0, cls=Hasty)
    assert states[0].descendants != frozenset(g) - {0}


def test_the_convergecast_waits_for_every_neighbour_and_every_child():
    """By hand: u1 adopts u0, asks its neighbour u2; no subtree while u2 has not answered,
    none while the child u2 has not reported, then {u2}."""
    st = TreeState(1, False)
    st.heard = {0: 90.0, 2: 90.0}
    assert st.offer(0, 0, (), frozenset({1}))[0] is Offer.ADOPT
    st.pending = {2}
    assert st.convergecast() is None  # u2 has not answered my hop count
    st.acked(2, True)
    assert st.convergecast() is None  # my child u2 has not reported
    st.reported(2, frozenset(), ())
    assert st.convergecast() == frozenset({2})


class IgnoresPending(TreeState):
    """A planted fault: a convergecast that does not wait for pending neighbours."""

    def convergecast(self, discovered=True):
        pending, self.pending = self.pending, set()
        try:
            return TreeState.convergecast(self, discovered)
        finally:
            self.pending = pending


def _partial_starts(cls, order: str, seeds) -> list[int]:
    """Seeds whose root completes first on less than the whole fleet."""
    out = []
    for seed in seeds:
        g = _graph(30, seed)
        first: dict[int, frozenset[int]] = {}
        run_bfs(g, 0, order, cls=cls, seed=seed, first=first)
        if first.get(0) != frozenset(g) - {0}:
            out.append(seed)
    return out


@pytest.mark.parametrize("hasty", [False, True])
def test_the_root_starts_only_on_the_whole_tree(hasty):
    """Messages delivered in sending order: the root's first complete subtree (it starts
    Algorithm 2 on it) is the whole fleet. Negative control: a convergecast that reports
    before its pending neighbours answered lets every root start on part of the tree."""
    partial = _partial_starts(IgnoresPending if hasty else TreeState, "fifo", range(6))
    assert partial == (list(range(6)) if hasty else [])


class NoReach(TreeState):
    """A planted fault: a root that does not check its subtree's reach (the paper's
    convergecast: complete once every child reported)."""

    def missing(self, gone=frozenset()):
        return frozenset()


def test_the_root_starts_only_on_the_whole_tree_in_any_delivery_order():
    """Delivered in random order per link (any delays): a later, shorter path re-parents
    a UUV after its old parent reported it, and its new parent's report is not up yet.
    Each report carries its subtree's reach (the mutual neighbours of its members), so
    the root sees a UUV of the tree that is in no report and waits: its first complete
    subtree is the whole fleet. Negative control: without the reach check the root
    completes on part of the fleet in some of these seeds."""
    assert _partial_starts(TreeState, "random", range(12)) == []
    assert _partial_starts(NoReach, "random", range(12)) != []


def test_subtree_queries_on_a_hand_built_tree():
    """Me (0) -> 1 -> 2 -> {3, 4}; 1 -> 5."""
    st = TreeState(0, True)
    st.tree_parent = {1: 0, 2: 1, 3: 2, 4: 2, 5: 1}
    assert st.route_child(4) == 1 and st.route_child(1) == 1 and st.route_child(9) is None
    assert [st.depth_below(m) for m in (1, 2, 3, 5)] == [1, 2, 3, 2]
    assert st.covered({3}) == {2, 1} and st.covered({5}) == {1} and st.covered(set()) == set()
    assert st.edges() == ((1, 0), (2, 1), (3, 2), (4, 2), (5, 1))


def test_offers_follow_eq_9():
    st = TreeState(5, False)
    st.heard = {1: 0.0, 2: 0.0, 3: 0.0}
    assert st.offer(9, 0, (), frozenset({5}))[0] is Offer.DECLINE_STRANGER  # I did not hear 9
    assert st.offer(1, 2, (7, 0), frozenset({4}))[0] is Offer.IGNORE  # 1 did not hear me
    assert st.offer(1, 2, (7, 0), frozenset({5})) == (Offer.ADOPT, None)
    assert (st.hops, st.parent, st.path) == (3, 1, (1, 7, 0))
    assert st.offer(2, 1, (0,), frozenset({5})) == (Offer.ADOPT, 1)  # leave 1 for 2
    assert st.offer(2, 1, (0,), frozenset({5}))[0] is Offer.CONFIRM
    assert st.offer(3, 1, (0,), frozenset({5}))[0] is Offer.DECLINE  # no better
    assert st.offer(3, 3, (5, 0), frozenset({5}))[0] is Offer.IGNORE  # my child's flood


def test_the_isolation_delay_follows_the_rebuild_not_a_fixed_time():
    from uuvnet.robot.tree import isolation_delay

    assert isolation_delay(False, 3, 5, 50, 0.5) == 0.0  # a rebuild, nobody heard: at once
    # nobody heard at the first build (hidden?): the deepest first tree of 50 UUVs
    assert isolation_delay(False, float("inf"), 0, 50, 0.5, rebuilding=False) == 0.5 * 104
    assert isolation_delay(True, 3, 5, 50, 0.5) == 0.5 * (2 * (3 + 5) + 4)  # 10 s
    assert isolation_delay(True, 1, 0, 50, 0.5) == 3.0  # near the root, a fresh stop
    assert isolation_delay(True, float("inf"), 2, 50, 0.5) == 0.5 * (2 * 52 + 4)
    # grows with the stop's progress: a far UUV waits longer than a near one
    assert isolation_delay(True, 2, 9, 50, 0.5) > isolation_delay(True, 2, 1, 50, 0.5)


def test_covered_is_remembered_only_while_pending_and_shape_stand():
    """The memo of covered(): the same answer for the same pending set and tree shape, a
    new answer when someone arrives or a report changes the shape (a stale memo would
    keep a member vouched for by a descendant that has arrived)."""
    t = TreeState(0, True)
    t.reported(1, frozenset({2, 3}), ((2, 1), (3, 2)))
    assert t.covered({3}) == {1, 2}
    assert t.covered(frozenset({3})) == {1, 2}  # remembered
    assert t.covered({2}) == {1}  # u3 arrived: pending changed
    t.reported(1, frozenset({2, 3, 4}), ((2, 1), (3, 2), (4, 3)))
    assert t.covered({4}) == {1, 2, 3}
    t.reported(5, frozenset({4}), ((4, 5),))  # u4 re-reported under u5: the shape changed
    assert t.covered({4}) == {5}


class NoImplicitLeave(TreeState):
    """A planted fault: a UUV that keeps a child whose hop count no longer runs through it
    (it waits for that child's report for ever once the leave message was lost)."""

    def offer(self, sender, hops, path, heard):
        was, report = sender in self.children, self.reports.get(sender)
        out = TreeState.offer(self, sender, hops, path, heard)
        if was and sender not in self.children:
            self.children.add(sender)
            if report is not None:
                self.reports[sender] = report
        return out


@pytest.mark.parametrize("cls", [TreeState, NoImplicitLeave])
def test_a_lost_leave_is_read_from_the_childs_next_hop_count(cls):
    """Every leave message lost, messages in random order (so UUVs re-parent): the old
    parent learns from the child's own hop count, whose path no longer starts with it, and
    the convergecast still completes on the whole fleet. Negative control: a UUV that keeps
    such a child waits for its report for ever in some seeds."""
    stuck = []
    for seed in range(12):
        g = _graph(30, seed)
        states = run_bfs(g, 0, "random", cls=cls, seed=seed, drop_leaves=True)
        if states[0].convergecast() != frozenset(g) - {0}:
            stuck.append(seed)
    assert (stuck == []) == (cls is TreeState)


@pytest.mark.parametrize("ask_again", [True, False])
def test_silence_is_asked_again_or_given_up_after_the_retries(ask_again):
    """protocol.ask_again: a neighbour heard above P_thres that never answers is asked
    again and again (it stays pending: the convergecast waits, fault detection will say
    whether it broke) and counts as silent once the retries are spent; the paper's rule
    (the control) gives up on it after the retries and completes without it."""
    st = TreeState(1, True, ask_again=ask_again)
    st.heard = {2: 90.0, 3: 90.0}
    st.discovered = True
    st.broadcast(retries=2)
    st.acked(2, True, True)
    st.reported(2, frozenset(), ())
    assert st.silent() == set()
    tries = [st.retry() for _ in range(6)]
    if ask_again:
        assert all(tries) and st.pending == {3} and st.silent() == {3}
        assert st.convergecast() is None  # u3 has not answered: no tree yet
    else:
        assert tries[:2] == [True, True] and tries[2] is False and not st.pending
        assert st.convergecast() == frozenset({2})


def test_the_reach_names_the_mutual_neighbours_only():
    """A decline from a stranger (it did not hear me) is no mutual neighbour; an answer
    from one that heard me, or its hop count naming me, is; a child's report adds its
    reach; the root misses whoever is in the reach and in no report."""
    st = TreeState(0, True)
    st.heard = {1: 90.0, 2: 90.0, 3: 90.0}
    st.acked(1, True, True)
    st.acked(2, False, False)  # a stranger's decline
    st.offer(3, 2, (5, 0), frozenset({0}))  # u3 heard me: mutual
    assert st.mutual == {1, 3}
    st.reported(1, frozenset({4}), ((4, 1),), frozenset({0, 4, 6}))
    assert st.reach() == frozenset({0, 1, 3, 4, 6})
    st.convergecast()
    assert st.missing() == frozenset({3, 6})
    assert st.missing(gone=frozenset({6})) == frozenset({3})
