"""Membership: who is alive, suspected or faulty, in the style of SWIM (docs/model.md §8).

A runtime-free core (no SimPy, no clock of its own): the agent's shell feeds it what it
observes (acknowledgements, missed acknowledgements, membership updates carried by
messages, the time) and sends what it returns. Following SWIM (Das, Gupta, Motivala
2002) and Lifeguard, a missed direct probe leads to indirect probes through up to
``indirect_probes`` helpers, then to a *suspicion* that becomes a confirmation after
``suspicion_timeout_s`` unless refuted. Every UUV owns an incarnation number; one that
learns it is suspected or declared faulty claims *alive* at a higher incarnation.

Updates are ordered by ``(incarnation, status)`` with ALIVE < SUSPECT < FAULTY, and the
larger always wins, so merging updates is a max (they commute and converge):
* alive(i) beats suspect(j) and faulty(j) iff i > j (a refutation needs a new incarnation);
* suspect(i) beats alive(j) iff i >= j; faulty(i) beats both iff i >= j.
SWIM makes a confirmation final; here a wrongly confirmed UUV can come back with a higher
incarnation (a signal lost behind an obstacle is not a fault, docs/model.md §8).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum


class Status(IntEnum):
    """A member's state as one UUV believes it (ordered for the merge rule)."""

    ALIVE = 0
    SUSPECT = 1
    FAULTY = 2


@dataclass(frozen=True, slots=True, order=True)
class Update:
    """One membership claim, carried by messages: ``member`` is ``status`` at ``incarnation``."""

    member: int
    incarnation: int
    status: Status

    @property
    def rank(self) -> tuple[int, int]:
        return (self.incarnation, int(self.status))


@dataclass(slots=True)
class Probe:
    """One outstanding probe of ``member``: direct first, then indirect (ping-req)."""

    member: int
    seq: int
    started_s: float
    indirect: bool = False
    helpers: tuple[int, ...] = ()
    timeout_s: float | None = None  # suspicion timeout if it fails (None: the default)


@dataclass(slots=True)
class Membership:
    """One UUV's view of the fleet: statuses, incarnations, probes and suspicions."""

    me: int
    suspicion_timeout_s: float = 4.0
    indirect_probes: int = 3
    incarnation: int = 0
    view: dict[int, Update] = field(default_factory=dict)
    suspected_at: dict[int, float] = field(default_factory=dict)
    timeouts: dict[int, float] = field(default_factory=dict)  # longer ones (Lifeguard)
    probes: dict[int, Probe] = field(default_factory=dict)  # seq -> probe
    _seq: int = 0
    refuted: int = 0  # suspicions of me I answered with a higher incarnation
    raised: int = 0  # suspicions I raised
    cleared: int = 0  # suspicions I raised that an alive claim refuted

    # ------------------------------------------------------------ queries
    def status(self, member: int) -> Status:
        u = self.view.get(member)
        return Status.ALIVE if u is None else u.status

    def incarnation_of(self, member: int) -> int:
        u = self.view.get(member)
        return 0 if u is None else u.incarnation

    def faulty(self) -> frozenset[int]:
        """Members confirmed faulty (never me)."""
        return frozenset(m for m, u in self.view.items() if u.status == Status.FAULTY)

    def suspects(self) -> frozenset[int]:
        return frozenset(m for m, u in self.view.items() if u.status == Status.SUSPECT)

    def table(self) -> tuple[Update, ...]:
        """Confirmed faults and alive claims above incarnation 0, for a stop flood (sorted:
        equal tables compare equal). Suspicions stay local: each is confirmed by the UUV
        that raised it, or refuted to it, never by a UUV that only heard of it."""
        mine = Update(self.me, self.incarnation, Status.ALIVE)
        rows = {
            m: u
            for m, u in self.view.items()
            if u.status == Status.FAULTY or (u.status == Status.ALIVE and u.incarnation > 0)
        }
        if self.incarnation > 0:
            rows[self.me] = mine
        return tuple(sorted(rows.values()))

    # ------------------------------------------------------------ the merge
    def apply(self, update: Update, now: float) -> Update | None:
        """Merge one claim. About me and not alive: refute (returns my alive claim).
        About another member: keep the larger claim; returns it when it changed my view."""
        if update.member == self.me:
            if update.status != Status.ALIVE and update.incarnation >= self.incarnation:
                self.incarnation = update.incarnation + 1
                self.refuted += 1
                return Update(self.me, self.incarnation, Status.ALIVE)
            return None
        old = self.view.get(update.member)
        if old is not None and update.rank <= old.rank:
            return None
        if old is None and update.rank == (0, 0):
            return None  # the default belief: nothing to store
        self.view[update.member] = update
        if update.status == Status.SUSPECT:
            self.suspected_at.setdefault(update.member, now)  # only my own: see suspect()
        else:
            cleared = self.suspected_at.pop(update.member, None) is not None
            self.timeouts.pop(update.member, None)
            if cleared and update.status == Status.ALIVE:
                self.cleared += 1
        return update

    def merge(self, updates, now: float) -> list[Update]:
        """Merge many claims; returns those that changed my view (and my refutations)."""
        return [c for u in updates if (c := self.apply(u, now)) is not None]

    def alive(self, member: int, incarnation: int, now: float) -> Update | None:
        """Direct evidence (an acknowledgement, any message from it) at its incarnation."""
        return self.apply(Update(member, incarnation, Status.ALIVE), now)

    def suspect(self, member: int, now: float, timeout_s: float | None = None) -> Update | None:
        """No answer on any probe path: suspect it at its current incarnation. A member
        whose probe paths are longer (far below me in the tree) may get a longer
        ``timeout_s`` before confirmation (Lifeguard's dynamic suspicion timeout)."""
        if self.status(member) != Status.ALIVE:
            return None
        u = self.apply(Update(member, self.incarnation_of(member), Status.SUSPECT), now)
        if u is not None:
            self.raised += 1
            if timeout_s is not None:
                self.timeouts[member] = timeout_s
        return u

    def confirm(self, member: int, now: float) -> Update | None:
        """Proof of a fault (a silent suspicion timed out, or a beacon heard at encounter
        range that never answers): faulty at its current incarnation."""
        if self.status(member) == Status.FAULTY:
            return None
        return self.apply(Update(member, self.incarnation_of(member), Status.FAULTY), now)

    def expired(self, now: float) -> list[int]:
        """Suspicions older than the suspicion timeout (to be confirmed by the caller)."""
        t = self.suspicion_timeout_s
        return sorted(
            m
            for m, since in self.suspected_at.items()
            if now - since >= self.timeouts.get(m, t) - 1e-9
        )

    # ------------------------------------------------------------ probes
    def probe(self, member: int, now: float, timeout_s: float | None = None) -> Probe:
        """Start a direct probe of ``member`` (the shell sends a ping with this seq)."""
        self._seq += 1
        p = Probe(member, self._seq, now, timeout_s=timeout_s)
        self.probes[p.seq] = p
        return p

    def probing(self, member: int) -> bool:
        return any(p.member == member for p in self.probes.values())

    def can_probe(self, member: int) -> bool:
        """Believed alive and not already under a probe: a new probe may start."""
        return self.status(member) == Status.ALIVE and not self.probing(member)

    def acked(self, seq: int, incarnation: int, now: float) -> Update | None:
        """An acknowledgement (direct, or relayed by a helper) closes the probe."""
        p = self.probes.pop(seq, None)
        if p is None:
            return None
        return self.alive(p.member, incarnation, now)

    def timed_out(self, seq: int, candidates: list[int], now: float):
        """The probe's wait ended without an acknowledgement. After the direct probe:
        returns ``("indirect", helpers)`` (up to ``indirect_probes`` of ``candidates``);
        after the indirect probes (or with no helper): ``("suspect", update)``."""
        p = self.probes.get(seq)
        if p is None:
            return None
        helpers = tuple(c for c in candidates if c not in (self.me, p.member))
        helpers = helpers[: self.indirect_probes]
        if not p.indirect and helpers:
            p.indirect = True
            p.helpers = helpers
            return ("indirect", helpers)
        del self.probes[seq]
        return ("suspect", self.suspect(p.member, now, p.timeout_s))

    def forget_probes(self) -> None:
        """A rebuild: outstanding probes belong to the old tree."""
        self.probes.clear()
