"""What one UUV observes of its channel's losses: the exchanges it started (a hop count
a neighbour must answer, a probe, an encounter request, a report) and whether the
answer came (docs/model.md §8, "Loss-aware protocol").

Runtime-free and local: a UUV never knows the channel's loss model, only what its own
exchanges showed. The protocol reads two things of it: whether any loss was observed
(then reports, start and stop are repeated until acknowledged) and how many unanswered
exchanges in a row are evidence of a fault rather than bad luck (:meth:`LossMeter.need`).

A miss is counted as a loss only once the same peer answers directly again: the misses
of a peer that is broken (or behind a cut link) are the very evidence under test, and
counting them would raise the bar they must clear with each miss, so that a beacon that
never answers would never be confirmed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["LossMeter"]

#: How unlikely a run of misses must be under the observed loss before it is evidence.
ALPHA = 1e-3
#: Prior exchanges (all answered) behind the estimate: a first miss is not 100 % loss.
PRIOR = 4


@dataclass(slots=True)
class LossMeter:
    """Counts of the exchanges one UUV started and of those left unanswered."""

    asked: int = 0
    missed: int = 0
    #: exchanges with a peer left unanswered since its last direct answer: not counted
    #: yet (a broken peer answers nothing, which says nothing of the channel)
    pending: dict[int, int] = field(default_factory=dict)

    def exchange(self, answered: bool, n: int = 1) -> None:
        """``n`` exchanges ended: answered, or not (a time-out)."""
        self.asked += n
        if not answered:
            self.missed += n

    def unanswered(self, peer: int) -> None:
        """An exchange with ``peer`` timed out: a loss, or ``peer`` is broken (or its
        link cut); counted once ``peer`` answers me directly again (:meth:`answered`)."""
        self.pending[peer] = self.pending.get(peer, 0) + 1

    def answered(self, peer: int) -> None:
        """``peer`` answered an exchange of mine directly: that one counts as answered,
        and its misses since its last answer were the channel's losses."""
        lost = self.pending.pop(peer, 0)
        if lost:
            self.exchange(False, lost)
        self.exchange(True)

    def explained(self, peer: int) -> None:
        """``peer``'s misses are explained otherwise (confirmed faulty, its link cut):
        they are no loss of the channel's."""
        self.pending.pop(peer, None)

    @property
    def observed(self) -> bool:
        """Some exchange of mine went unanswered: the channel loses packets."""
        return self.missed > 0

    @property
    def round_trip_loss(self) -> float:
        """The share of my exchanges left unanswered (with a prior of answered ones)."""
        return self.missed / (self.asked + PRIOR)

    @property
    def packet_loss(self) -> float:
        """The per-packet loss the round-trip share implies (two packets per exchange)."""
        return 1.0 - math.sqrt(max(0.0, 1.0 - self.round_trip_loss))

    def need(self, base: int, alpha: float = ALPHA) -> int:
        """Unanswered exchanges in a row that are evidence (at least ``base``): so many
        that the observed round-trip loss alone explains them with probability below
        ``alpha``."""
        q = self.round_trip_loss
        if q <= 0.0:
            return base
        if q >= 0.9:
            return max(base, math.ceil(math.log(alpha) / math.log(0.9)))
        return max(base, math.ceil(math.log(alpha) / math.log(q)))
