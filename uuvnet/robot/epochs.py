"""Rebuilds as pure functions: the stop flood that starts a new epoch (section 4.3;
docs/model.md §8).

A :class:`~uuvnet.robot.messages.Stop` carries what the next tree is built from, a
:class:`Knowledge`: the membership table (confirmed faults, alive claims above
incarnation 0), the waypoint claims, the emission power and the root. Two UUVs may flood
stops at once; one that receives a stop merges it into what it holds: the larger
membership claim per member (merged by its ``Membership``), the union of waypoint claims
(its ``WaypointBook``), the higher power and the root: the nominal one (known a priori)
unless it is held faulty, else the lowest proposed root that is not faulty. Each part
only grows, so the floods converge on one epoch and one tree.

A refutation needs no new epoch: a stop whose tree differs from what I hold only by
members I know to be alive (they refuted the fault that named them) is adopted as it is
with those members taken back, or, in my own epoch, absorbed and forwarded
(:func:`on_stop`): a member is left out of a tree for a fault, never for an alive claim.

Functions of plain values returning plain values: the agent merges the claims into its
own state, asks here what follows, and carries it out (sends, telemetry, interrupts).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import Enum

from uuvnet.robot.membership import Status
from uuvnet.robot.messages import Claims, Stop, Waypoints

FAULTY = int(Status.FAULTY)


@dataclass(frozen=True, slots=True)
class Knowledge:
    """What the next tree is built from, as a stop carries it (``members`` sorted)."""

    members: Claims
    waypoints: Waypoints
    power_db: float
    root: int

    @classmethod
    def of(cls, stop: Stop) -> Knowledge:
        return cls(tuple(sorted(stop.members)), stop.waypoints, stop.power_db, stop.root)

    @property
    def faulty(self) -> frozenset[int]:
        return faulty_in(self.members)


def faulty_in(members: Claims) -> frozenset[int]:
    """The members a table holds confirmed faulty."""
    return frozenset(m for m, _inc, status in members if status == FAULTY)


def healthy_root(
    proposed: tuple[int, ...], faulty: frozenset[int], me: int, nominal: int | None = None
) -> int:
    """The nominal root (``AgentParams.root``, known a priori) unless it is held faulty: a
    root wrongly confirmed that refuted stays the root. Else the lowest proposed root
    that is not faulty; none left: me."""
    if nominal is not None and nominal not in faulty:
        return nominal
    roots = [r for r in proposed if r not in faulty]
    return min(roots) if roots else me


def merge(
    members: Claims, waypoints: Waypoints, held: Knowledge, stop: Knowledge, me: int,
    nominal: int | None = None,
) -> Knowledge:  # fmt: skip
    """What I hold once ``stop`` is merged in: ``members`` and ``waypoints`` as my
    membership and my waypoint book merged the stop's claims, the higher of the two
    powers, the root by :func:`healthy_root` (the nominal one if not faulty)."""
    power = max(held.power_db, stop.power_db)
    root = healthy_root((held.root, stop.root), faulty_in(members), me, nominal)
    return Knowledge(members, waypoints, power, root)


def takes_back_only(after: Knowledge, tree: Knowledge) -> bool:
    """``after`` builds ``tree``'s tree, only with members taken back: the same root,
    power and waypoints, and no member faulty that ``tree`` does not leave out (the
    members ``tree`` leaves out and ``after`` does not refuted their faults)."""
    return (
        after.root == tree.root
        and after.power_db == tree.power_db
        and after.waypoints == tree.waypoints
        and after.faulty <= tree.faulty
    )


class Action(Enum):
    """What a received stop asks of me."""

    ADOPT = "adopt"  # newer, and nothing I hold is missing from it: forward it as it is
    MERGE = "merge"  # it knows something I do not, or I know something it does not
    REVIVE = "revive"  # my epoch's, bringing refutations only: taken back, no rebuild
    RESEND = "resend"  # old news from a sender that is behind: it gets my stop
    IGNORE = "ignore"  # old news


@dataclass(frozen=True, slots=True)
class Decision:
    action: Action
    stop: Stop | None = None  # the stop to adopt (ADOPT, MERGE)


def on_stop(epoch: int, before: Knowledge, after: Knowledge, stop: Stop) -> Decision:
    """A stop received in ``epoch``; ``before``/``after``: what I held before and after
    merging it (:func:`merge`). The same as the stop's: adopt it if newer. Unchanged by
    it and no newer: old news (its sender is behind if older). Refutations are no reason
    for a new epoch (:func:`takes_back_only`): a newer stop whose tree differs from mine
    only by members I know alive is adopted with my claims (they are taken back in its
    tree); one of my epoch that only brings refutations is absorbed (REVIVE: the agent
    takes the members back, and floods its own stop again with their alive claims).
    Else a merge, under an epoch above both, flooded afresh (hops 0)."""
    theirs = Knowledge.of(stop)
    if after == theirs:
        if stop.epoch > epoch:
            return Decision(Action.ADOPT, stop)
        if stop.epoch == epoch and after != before and takes_back_only(after, before):
            return Decision(Action.REVIVE, stop)  # it took back members I left out
        return Decision(Action.IGNORE)
    if after == before and stop.epoch <= epoch:
        return Decision(Action.RESEND if stop.epoch < epoch else Action.IGNORE)
    if stop.epoch > epoch and takes_back_only(after, theirs):
        return Decision(Action.ADOPT, _with(stop, after))
    if stop.epoch == epoch and takes_back_only(after, before):
        return Decision(Action.REVIVE, _with(stop, after))
    merged = replace(
        stop, epoch=max(epoch, stop.epoch) + 1, root=after.root, members=after.members,
        waypoints=after.waypoints, power_db=after.power_db, hops=0,
    )  # fmt: skip
    return Decision(Action.MERGE, merged)


def _with(stop: Stop, held: Knowledge) -> Stop:
    """``stop`` (its epoch, its tree) carrying the claims I hold."""
    return replace(stop, members=held.members, waypoints=held.waypoints)


def new_stop(
    me: int, epoch: int, p0_db: float, held: Knowledge, reason: str, root: int | None = None,
    power_db: float | None = None, nominal: int | None = None,
) -> Stop:  # fmt: skip
    """The stop I flood to start epoch ``epoch + 1`` from what I hold: the nominal root
    unless it is faulty, else my root unless another is proposed (a faulty one: me); my
    power unless a raised one is."""
    stop = Stop(
        sender=me, epoch=epoch + 1, p0_db=p0_db, root=held.root if root is None else root,
        members=held.members, waypoints=held.waypoints,
        power_db=held.power_db if power_db is None else power_db, reason=reason,
    )  # fmt: skip
    faulty = stop.faulty
    if nominal is not None and nominal not in faulty:
        stop = replace(stop, root=nominal)
    elif stop.root in faulty:
        stop = replace(stop, root=me)
    return stop


@dataclass(frozen=True, slots=True)
class Adoption:
    """What joining a stop's epoch makes of me."""

    epoch: int
    root: int
    faulty: frozenset[int]  # the UUVs the new tree leaves out (never me)
    power_db: float
    stop_hops: int  # forwards the flood had made when it reached me
    prev_hops: float  # my hop count in the tree I leave (the last one I had)
    forward: Stop  # the flood as I forward it (and resend to a UUV that is behind)


def adopt(stop: Stop, me: int, hops: float, prev_hops: float) -> Adoption:
    """Join ``stop``'s epoch, holding hop count ``hops`` (inf: none) in the current tree."""
    forward = replace(stop, sender=me, p0_db=stop.power_db, to=None, hops=stop.hops + 1)
    return Adoption(
        epoch=stop.epoch, root=stop.root, faulty=stop.faulty - {me}, power_db=stop.power_db,
        stop_hops=stop.hops, prev_hops=hops if hops < math.inf else prev_hops,
        forward=forward,
    )  # fmt: skip


def raised_power(p0_db: float, step_db: float, max_db: float) -> float | None:
    """One power step up for a UUV left outside the tree; None at the maximum."""
    power = min(p0_db + step_db, max_db)
    return power if power > p0_db else None
