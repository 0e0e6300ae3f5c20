"""Algorithm 1's state and decisions for one UUV: hop count, parent, children, the
convergecast of descendants (section 4.2, eq 9; docs/model.md §6).

Runtime-free: no SimPy, no clock, no messages. The agent's shell (:mod:`uuvnet.robot.agent`)
feeds it what arrives (hop counts, parent acknowledgements, subtree reports) and sends
what its decisions ask for. A fresh :class:`TreeState` is made for every epoch.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import Enum

INF = math.inf


class Offer(Enum):
    """What a hop count from a neighbour means to me (Algorithm 1, lines 6-10)."""

    IGNORE = "ignore"  # not a mutual neighbour (and it does not wait for me), or my child
    DECLINE_STRANGER = "decline_stranger"  # not mutual, but it heard me: it waits for me
    ADOPT = "adopt"  # eq 9 improves: the sender becomes my parent, I broadcast again
    CONFIRM = "confirm"  # my parent's repeated flood: acknowledge again
    DECLINE = "decline"  # a neighbour whose path does not improve mine


@dataclass(slots=True)
class TreeState:
    """One UUV's view of the tree of one epoch."""

    me: int
    is_root: bool
    #: heard at my discovery (above P_thres): my candidate neighbours, their mean reading
    heard: dict[int, float] = field(default_factory=dict)
    hops: float = INF
    parent: int | None = None
    path: tuple[int, ...] = ()  # ancestors from the parent up to the root
    children: set[int] = field(default_factory=set)
    pending: set[int] = field(default_factory=set)  # neighbours yet to answer my hop count
    reports: dict[int, frozenset[int]] = field(default_factory=dict)
    #: mutual neighbours: they heard me and I heard them (an answer or a hop count said so)
    mutual: set[int] = field(default_factory=set)
    #: each child's reach: the mutual neighbours of its subtree (its report said so)
    reach_of: dict[int, frozenset[int]] = field(default_factory=dict)
    descendants: frozenset[int] = frozenset()
    tree_parent: dict[int, int] = field(default_factory=dict)  # each descendant's parent
    #: what each neighbour heard at its discovery (its hop count said so)
    neighbour_heard: dict[int, frozenset[int]] = field(default_factory=dict)
    discovered: bool = False  # my discovery is done (hop counts are no longer held back)
    broadcasts: int = 0  # my hop-count broadcasts this epoch (a retry names its own)
    retries_left: int = 0  # tries left for the neighbours yet to answer the last one
    tries: int = 0  # tries of the last broadcast so far (the first is 1)
    #: a neighbour heard above P_thres that stays silent is asked again, never given up
    #: on (protocol.ask_again; False: the paper's rule, given up after the retries)
    ask_again: bool = False
    #: descendants and reach my last report named
    reported_as: tuple[frozenset[int], frozenset[int]] | None = None
    complete: bool = False  # (the root) the convergecast is complete: the start flooded
    _shape: int = 0  # bumped whenever tree_parent changes (the covered memo's key)
    _covered: tuple[object, set[int]] | None = None

    def __post_init__(self) -> None:
        if self.is_root:
            self.hops = 0

    @property
    def is_leaf(self) -> bool:
        return not self.children

    # ------------------------------------------------------------ discovery
    def discover(
        self, sums: Mapping[int, float], counts: Mapping[int, int], samples: int,
        p_thres_db: float, gone: frozenset[int],
    ) -> None:  # fmt: skip
        """Algorithm 1, line 1: I heard the emitters detected in at least half of my
        ``samples`` discovery samples whose mean reading (``sums / counts``) exceeds
        P_thres, none of them ``gone`` (held faulty)."""
        need = (samples + 1) // 2
        self.heard = {
            e: sums[e] / counts[e]
            for e in sorted(sums)
            if counts[e] >= need and sums[e] / counts[e] > p_thres_db and e not in gone
        }

    # ------------------------------------------------------------ hop counts (eq 9)
    def offer(self, sender: int, hops: int, path: tuple[int, ...], heard: frozenset[int]):
        """A hop count from ``sender`` (its hops, path and the UUVs it heard). Returns the
        decision and, for ADOPT, the old parent to leave (or None)."""
        self.neighbour_heard[sender] = heard
        mutual = sender in self.heard and self.me in heard
        if mutual:
            self.mutual.add(sender)
        if not mutual:
            return (Offer.DECLINE_STRANGER if self.me in heard else Offer.IGNORE), None
        if path and path[0] == self.me:
            return Offer.IGNORE, None  # my child's own flood
        if sender in self.children:
            self.acked(sender, False)  # its path no longer runs through me: it left me
            # (its leave message may have been lost; its hop count says as much)
        if hops + 1 < self.hops:
            old = self.parent
            self.hops = hops + 1
            self.parent = sender
            self.path = (sender, *path)
            self.reported_as = None  # a new parent: it gets my report
            return Offer.ADOPT, (old if old is not None and old != sender else None)
        if sender == self.parent:
            return Offer.CONFIRM, None
        return Offer.DECLINE, None

    def broadcast(self, retries: int) -> None:
        """A new broadcast of my hop count: every neighbour but my parent must answer,
        with ``retries`` more tries for those that do not."""
        self.broadcasts += 1
        self.pending = set(self.heard) - {self.parent}
        self.retries_left = retries
        self.tries = 1

    def retry(self) -> bool:
        """Neighbours still silent after a try: True to ask again. With ``ask_again``
        always (a UUV heard above P_thres that does not answer is asked again: its answer
        was lost, or it broke and fault detection will say so); else while retries are
        left, then give up on them (the paper's rule: they cannot hear me, not neighbours
        after all; on a channel with collisions that truncates the tree)."""
        if self.retries_left > 0 or self.ask_again:
            self.retries_left = max(0, self.retries_left - 1)
            self.tries += 1
            return True
        self.pending.clear()
        return False

    def silent(self) -> set[int]:
        """Neighbours still silent after every retry (asked again, and worth a probe)."""
        return set(self.pending) if self.retries_left == 0 and self.tries > 1 else set()

    def drop_gone(self, gone: frozenset[int]) -> None:
        """Children that broke (or turned out waypoints) before they reported: not my
        children after all."""
        for c in [c for c in self.children if c in gone and c not in self.reports]:
            self.acked(c, False)
        self.pending -= gone  # a silent neighbour that broke: no answer will come

    def acked(self, sender: int, accept: bool, mutual: bool = True) -> None:
        """A neighbour answered my hop count: my child, or not (``mutual``: it heard me,
        and I heard it: it belongs to a tree I am in)."""
        self.pending.discard(sender)
        if mutual and sender in self.heard:
            self.mutual.add(sender)
        if accept:
            self.children.add(sender)
        else:
            self.children.discard(sender)
            self.reports.pop(sender, None)
            self.reach_of.pop(sender, None)

    def reported(
        self, child: int, descendants: frozenset[int], edges: tuple[tuple[int, int], ...],
        reach: frozenset[int] = frozenset(),
    ) -> None:  # fmt: skip
        """A child's subtree report (its descendants, their parents and its subtree's
        mutual neighbours)."""
        self.children.add(child)
        self.reports[child] = descendants
        self.reach_of[child] = reach
        self.tree_parent.update(edges)
        self.tree_parent[child] = self.me
        self._shape += 1

    # ------------------------------------------------------------ convergecast
    def convergecast(self, discovered: bool = True) -> frozenset[int] | None:
        """My descendants once every neighbour answered and every child reported (then I
        report them to my parent, or, as the root, start Algorithm 2); else None."""
        if not discovered or self.hops == INF or self.pending:
            return None
        if any(c not in self.reports for c in self.children):
            return None
        desc = set(self.children)
        for sub in self.reports.values():
            desc |= sub
        self.descendants = frozenset(desc)
        return self.descendants

    def reach(self) -> frozenset[int]:
        """The mutual neighbours of my subtree: UUVs that belong to the tree, wherever
        it put them (my own, and my children's reports')."""
        out = set(self.mutual)
        for r in self.reach_of.values():
            out |= r
        return frozenset(out)

    def missing(self, gone: frozenset[int] = frozenset()) -> frozenset[int]:
        """(The root) UUVs a tree member is a mutual neighbour of that are in no report
        yet: the tree I know is partial while any is left (a UUV moved to another branch
        whose report has not come up yet, say). ``gone``: held faulty or waypoints."""
        return self.reach() - self.descendants - {self.me} - gone

    def report_due(self) -> bool:
        """My descendants or my subtree's reach changed since my last report (or my parent
        did): report now."""
        key = (self.descendants, self.reach())
        if key == self.reported_as:
            return False
        self.reported_as = key
        return True

    def edges(self) -> tuple[tuple[int, int], ...]:
        """The shape of my subtree, (descendant, its parent), for my parent's records."""
        return tuple(sorted(self.tree_parent.items()))

    # ------------------------------------------------------------ subtree queries
    def route_child(self, member: int) -> int | None:
        """My child whose subtree holds ``member`` (None if it is not my descendant)."""
        a, steps = member, 0
        while a is not None and steps <= len(self.tree_parent):
            up = self.tree_parent.get(a)
            if up == self.me:
                return a
            a, steps = up, steps + 1
        return None

    def far_below(self, member: int) -> bool:
        """A descendant below my children that I did not hear at discovery."""
        return (
            member in self.descendants and member not in self.children and member not in self.heard
        )

    def heard_by(self, member: int) -> list[int]:
        """My neighbours whose discovery heard ``member`` (by id): probe paths to it."""
        return [n for n, h in sorted(self.neighbour_heard.items()) if member in h]

    def depth_below(self, member: int) -> int:
        """Tree hops from me down to ``member`` (1 for a child)."""
        k, a = 1, self.tree_parent.get(member)
        while a is not None and a != self.me and k <= len(self.tree_parent):
            k, a = k + 1, self.tree_parent.get(a)
        return k

    def covered(self, pending: set[int] | frozenset[int]) -> set[int]:
        """UUVs (below me) with a pending member in their subtree: that member's trip
        will meet them, or name them waypoints. Remembered for the last (pending, tree
        shape): a waiting UUV asks every probe period, and the answer changes only when
        someone arrives or a report comes (the root of 1000 UUVs walks 1000 paths)."""
        key = (frozenset(pending), self._shape)
        if self._covered is not None and self._covered[0] == key:
            return self._covered[1]
        out: set[int] = set()
        for m in pending:
            a = self.tree_parent.get(m)
            while a is not None and a != self.me and a not in out:
                out.add(a)
                a = self.tree_parent.get(a)
        self._covered = (key, out)
        return out

    def watched(
        self, pending: frozenset[int], loud: set[int], silenced: set[int],
        cut: Iterable[int], everyone: bool,
    ) -> set[int]:  # fmt: skip
        """Members of my wait list (``pending``) I depend on, so that I watch them: the
        deepest pending ones (none of their own descendants still pending: a member with
        a pending descendant is vouched for by that descendant's trip, which will meet
        it, or name it a waypoint). Among my children only (the discard approach: a
        rebuild after any detection leaves every dead UUV out, a dead one falls silent,
        and a mover is watched by the ancestor it waits at), or, with ``everyone`` (the
        waypoint approach: nobody else finds a static UUV below a static one), also the
        children and the ``loud`` members I wait for: a static one fails its probe while
        I hear it. Also any pending member that just went ``silenced``, and a child whose
        link is in question (``cut``)."""
        deepest = pending - self.covered(pending)
        if not everyone:
            deepest = deepest & self.children
        else:
            deepest = deepest | (pending & (self.children | loud))
        return deepest | (pending & silenced) | (pending & set(cut))

    def depth_if_quiet(self, member: int, loud: set[int]) -> int | None:
        """Tree hops down to ``member`` when it is quiet (not loud in my last sample) and
        not my child: its probe paths are longer, Lifeguard gives it that many suspicion
        timeouts."""
        if member in loud or member in self.children:
            return None
        return self.depth_below(member)


def isolation_delay(
    heard_any: bool,
    prev_hops: float,
    stop_hops: int,
    n_uuvs: int,
    per_hop_s: float,
    rebuilding: bool = True,
) -> float:
    """How long a UUV waits for a hop count after its discovery before it concludes it is
    outside the tree and raises its power (model §8): from the rebuild's own progress,
    not a fixed time. A per-hop bound times the hops of the rebuild there and back: the
    stop's forwards to me (``stop_hops``) plus my hop count in the previous tree
    (``prev_hops``; the fleet size if I had none), twice, plus 4. Nobody heard during a
    rebuild (a stop reached me, the UUVs I hear are gone): no wait. Nobody heard at the
    first build (no stop, ``rebuilding`` false): I may be hidden behind an obstacle, so
    wait for the deepest first tree a fleet of ``n_uuvs`` can build, listening (a UUV
    that appears then is taken in at nominal power, Algorithm 2 lines 16-17)."""
    if not heard_any and rebuilding:
        return 0.0
    hops = prev_hops if prev_hops < INF else n_uuvs
    return per_hop_s * (2 * (hops + stop_hops) + 4)
