"""The waypoint book: static faulty UUVs used as waypoints, as one UUV believes them
(section 4.3.2; docs/model.md §8).

A UUV whose beacon is heard at encounter range but that never answers is *named* a
waypoint at the incarnation it had then: nobody waits for it, and a mover that reaches
it goes on to its next ancestor. A claim (member, incarnation named at) travels on
subtree reports, encounters, announcements and stop floods; an alive claim of the
membership at a higher incarnation refutes it (a healthy UUV wrongly named is taken
back). Merging keeps the higher incarnation per member, so the book only grows.

Runtime-free and silent: the book is given what it needs (the membership's claim
lookup, a member's incarnation) and answers; the agent sends and emits.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

from uuvnet.robot.membership import Status, Update

#: the membership's claim lookup (``Membership.claim``): what I hold of a member, or None
ClaimOf = Callable[[int], Update | None]


class WaypointBook:
    """Waypoint claims (member -> incarnation named at) and the waypoints known this epoch."""

    __slots__ = ("named", "met")

    def __init__(self) -> None:
        self.named: dict[int, int] = {}
        #: this epoch's waypoints I met or my subtree reported (held when it began, too)
        self.met: frozenset[int] = frozenset()

    # ------------------------------------------------------------ beliefs
    @staticmethod
    def refuted(inc: int, claim: Update | None) -> bool:
        """A claim named at ``inc`` against the membership's ``claim`` of that member."""
        return claim is not None and claim.status == Status.ALIVE and claim.incarnation > inc

    def holds(self, member: int, claim_of: ClaimOf) -> bool:
        """``member`` is a waypoint: named, and not refuted since."""
        inc = self.named.get(member)
        return inc is not None and not self.refuted(inc, claim_of(member))

    def current(self, claim_of: ClaimOf) -> frozenset[int]:
        """Every waypoint I believe in (named, minus those refuted since)."""
        return frozenset(m for m, inc in self.named.items() if not self.refuted(inc, claim_of(m)))

    def claims(self, members: Iterable[int], claim_of: ClaimOf) -> frozenset[tuple[int, int]]:
        """Claims for a message, about those of ``members`` I hold to be waypoints."""
        named = self.named
        return frozenset(
            (m, named[m]) for m in members if m in named and not self.refuted(named[m], claim_of(m))
        )

    # ------------------------------------------------------------ changes
    def name(self, members: Iterable[int], incarnation_of: Callable[[int], int]) -> None:
        """I name these waypoints myself, from evidence, at their current incarnation."""
        for m in members:
            self.named[m] = max(self.named.get(m, -1), incarnation_of(m))

    def learn(
        self, claims: Iterable[tuple[int, int]], me: int, claim_of: ClaimOf
    ) -> tuple[list[int], frozenset[int]]:
        """Merge claims a message carried (the higher incarnation per member). Returns the
        incarnations of the claims naming ``me`` (to refute: not stored) and the members
        that became waypoints."""
        about_me: list[int] = []
        new = set()
        for m, inc in claims:
            if m == me:
                about_me.append(inc)
                continue
            if inc > self.named.get(m, -1):
                was = self.holds(m, claim_of)
                self.named[m] = inc
                if not was and self.holds(m, claim_of):
                    new.add(m)
        return about_me, frozenset(new)

    def new_epoch(self, claim_of: ClaimOf) -> None:
        """A new tree: the waypoints known are those I believe in."""
        self.met = self.current(claim_of)

    def meet(self, members: Iterable[int], claim_of: ClaimOf) -> bool:
        """Waypoints met, or reported by my subtree: True when that is news this epoch (my
        ancestors must be told)."""
        news = frozenset(members) & self.current(claim_of)
        if news <= self.met:
            return False
        self.met = self.met | news
        return True
