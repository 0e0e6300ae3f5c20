"""What one UUV observes of its channel's losses: the exchanges it started (a hop count
a neighbour must answer, a probe, an encounter request, a report) and whether the
answer came (docs/model.md §8, "Loss-aware protocol").

Runtime-free and local: a UUV never knows the channel's loss model, only what its own
exchanges showed. The protocol reads two things of it: whether any loss was observed
(then reports, start and stop are repeated until acknowledged) and how many unanswered
exchanges in a row are evidence of a fault rather than bad luck (:meth:`LossMeter.need`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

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

    def exchange(self, answered: bool, n: int = 1) -> None:
        """``n`` exchanges ended: answered, or not (a time-out)."""
        self.asked += n
        if not answered:
            self.missed += n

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
