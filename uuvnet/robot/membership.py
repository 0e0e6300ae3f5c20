"""Membership: who is alive, suspected or faulty, in the style of SWIM and Lifeguard
(docs/model.md §8).

A runtime-free instance (no SimPy, no clock of its own) that decides; the agent's shell
obeys. The shell feeds it events with the current time (a message from a member, a
measurement of the members' signals, a probe's acknowledgement or time-out, a period
tick) and carries out what it returns (send this probe with this wait, ask these helpers,
announce this claim, confirm this member). The shell never writes the tables: every
change of belief goes through :meth:`Membership.apply`, where the larger claim wins.

* **Evidence before probes.** Every message received from a member is evidence that it
  is alive, stamped with the time; so is a measured *motion* of its signal while this UUV
  stands still (a broken UUV does not move; a beacon heard at a steady level shows only
  that it is there). :meth:`next_probes` probes only members someone depends on (the
  shell says whom) whose last evidence is older than the probe interval: one probe per
  period, round robin, a member whose signal just went silent first (memberlist).
* **SWIM.** A missed direct probe leads to indirect probes through up to
  ``indirect_probes`` helpers, then to a *suspicion* that becomes a confirmation after
  its timeout unless refuted. Every UUV owns an incarnation number; one that learns it is
  suspected or declared faulty claims *alive* at a higher incarnation.
* **Lifeguard.** A local health multiplier stretches this UUV's probe interval and probe
  waits while it is itself slow (its probes go unanswered directly, it had to refute);
  a suspicion's timeout starts at ``suspicion_timeout_s`` and shrinks towards a quarter
  of it as independent suspicions of the same member arrive; suspicions, refutations and
  confirmations are piggybacked on the protocol's own messages, each a bounded number
  of times (:meth:`piggyback`).

Updates are ordered by ``(incarnation, status)`` with ALIVE < SUSPECT < FAULTY, and the
larger always wins, so merging updates is a max (they commute and converge):
* alive(i) beats suspect(j) and faulty(j) iff i > j (a refutation needs a new incarnation);
* suspect(i) beats alive(j) iff i >= j; faulty(i) beats both iff i >= j.
SWIM makes a confirmation final; here a wrongly confirmed UUV can come back with a higher
incarnation (a signal lost behind an obstacle is not a fault, docs/model.md §8).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum

#: A change of a member's mean reading (eq 6) of at least this many dB between two
#: samples taken while I stand still is motion, which no broken UUV shows. The noise of
#: a six-sensor mean is 1/sqrt(6) dB (sigma = 1 dB per sensor), so a difference of two
#: samples has sigma 0.58 dB: 3 dB is over five sigma.
MOTION_DB = 3.0
#: Lifeguard's local health score saturates here (the multiplier is 1 + score).
MAX_HEALTH = 8
#: Independent suspicions that shrink a suspicion's timeout to its minimum (Lifeguard K).
CONFIRMATIONS_K = 3
#: The shortest a suspicion's timeout shrinks to, as a share of ``suspicion_timeout_s``.
MIN_SUSPICION_SHARE = 0.25
#: Probes started per period at the most by default (memberlist: one; a UUV that waits
#: for several members after a mass failure needs a few in parallel).
PER_PERIOD = 3
#: Piggybacked claims per message at the most.
PIGGYBACK_MAX = 4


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

    def row(self) -> tuple[int, int, int]:
        """The claim as a message carries it."""
        return (self.member, self.incarnation, int(self.status))


@dataclass(slots=True)
class Probe:
    """One outstanding probe of ``member``: direct first, then indirect (ping-req)."""

    member: int
    seq: int
    indirect: bool = False
    timeout_s: float | None = None  # suspicion timeout if it fails (None: the default)
    loud: bool = False  # the member was loud (above P_thres) as I probed it: it should answer


@dataclass(slots=True)
class Membership:
    """One UUV's view of the fleet: statuses, incarnations, evidence, probes, suspicions."""

    me: int
    suspicion_timeout_s: float = 4.0
    indirect_probes: int = 3
    probe_interval_s: float = 2.0
    ack_timeout_s: float = 1.0
    fleet_size: int = 50
    per_period: int = PER_PERIOD
    incarnation: int = 0
    view: dict[int, Update] = field(default_factory=dict)
    suspected_at: dict[int, float] = field(default_factory=dict)
    timeouts: dict[int, float] = field(default_factory=dict)  # longer ones (far members)
    probes: dict[int, Probe] = field(default_factory=dict)  # seq -> probe
    evidence: dict[int, float] = field(default_factory=dict)  # member -> last evidence, s
    health: int = 0  # Lifeguard's local health score
    health_cap: int = MAX_HEALTH
    confirmations: dict[int, set[int]] = field(default_factory=dict)  # suspect -> suspecters
    _reading: dict[int, float] = field(default_factory=dict)  # reference mean reading
    _loud: frozenset[int] = frozenset()  # members loud (above P_thres) in my last sample
    silent: dict[int, float] = field(default_factory=dict)  # fell silent at, not heard since
    _gossip: dict[int, tuple[Update, int]] = field(default_factory=dict)  # member -> (claim, left)
    _last_probed: int = -1  # round-robin cursor
    _seq: int = 0
    raised: int = 0  # suspicions I raised
    cleared: int = 0  # suspicions I raised that an alive claim refuted
    #: why I suspect (or probe on suspicion) a member: the telemetry's "how"
    reasons: dict[int, str] = field(default_factory=dict)
    #: members whose beacon was loud while they left my probe or my encounter requests
    #: unanswered: a beacon that does not answer (a static faulty UUV, 4.3.2)
    mute: set[int] = field(default_factory=set)
    #: indirect probes I relay down the tree: (seq, target) -> whom to answer
    relays: dict[tuple[int, int], int] = field(default_factory=dict)
    #: links in question: member -> probes in a row it answered only through a helper
    cut: dict[int, int] = field(default_factory=dict)
    #: members I hold faulty and hear: (next direct recheck due, the gap after it)
    rechecks: dict[int, tuple[float, float]] = field(default_factory=dict)
    #: my suspicions: how many times the accusation is sent (one refutation window each)
    tries: dict[int, int] = field(default_factory=dict)
    #: protocol.refute_first: a suspicion gives its suspect its refutation windows
    #: (false: the configured suspicion timeout only, as SWIM without the accusation)
    refute_first: bool = True

    # ------------------------------------------------------------ queries
    def status(self, member: int) -> Status:
        u = self.view.get(member)
        return Status.ALIVE if u is None else u.status

    def incarnation_of(self, member: int) -> int:
        u = self.view.get(member)
        return 0 if u is None else u.incarnation

    def claim(self, member: int) -> Update | None:
        """What I hold of ``member`` (None: the default belief, alive at 0)."""
        return self.view.get(member)

    def outstanding(self, seq: int) -> Probe | None:
        """The probe with this seq, if it still waits for an answer."""
        return self.probes.get(seq)

    def faulty(self) -> frozenset[int]:
        """Members confirmed faulty (never me)."""
        return frozenset(m for m, u in self.view.items() if u.status == Status.FAULTY)

    def table(self) -> tuple[Update, ...]:
        """Confirmed faults and alive claims above incarnation 0, for a stop flood (sorted:
        equal tables compare equal). Suspicions are not in it: each is confirmed by the UUV
        that raised it, or refuted to it (they travel as piggybacked claims instead)."""
        mine = Update(self.me, self.incarnation, Status.ALIVE)
        rows = {
            m: u
            for m, u in self.view.items()
            if u.status == Status.FAULTY or (u.status == Status.ALIVE and u.incarnation > 0)
        }
        if self.incarnation > 0:
            rows[self.me] = mine
        return tuple(sorted(rows.values()))

    def table_rows(self) -> tuple[tuple[int, int, int], ...]:
        """:meth:`table` as a stop carries it."""
        return tuple(u.row() for u in self.table())

    def rows_about(self, member: int) -> tuple[tuple[int, int, int], ...]:
        """My claim of ``member`` as a message carries it (none: the default belief)."""
        u = self.view.get(member)
        return () if u is None else (u.row(),)

    def own_rows(self, reported: Iterable[int]) -> tuple[tuple[int, int, int], ...]:
        """For the UUVs I meet: those of ``reported`` (descendants of mine that probes
        confirmed) I still hold faulty, so they no longer wait for them ("named in an
        arriving UUV's report"), and my alive claim once I refuted something."""
        rows = [(m, self.incarnation_of(m), int(Status.FAULTY))
                for m in sorted(reported) if self.status(m) == Status.FAULTY]  # fmt: skip
        if self.incarnation > 0:
            rows.append((self.me, self.incarnation, int(Status.ALIVE)))
        return tuple(rows)

    @property
    def multiplier(self) -> int:
        """Lifeguard's local health multiplier: 1 when healthy, up to 1 + MAX_HEALTH."""
        return 1 + self.health

    @property
    def interval_s(self) -> float:
        """The probe interval, stretched while I am slow myself."""
        return self.probe_interval_s * self.multiplier

    @property
    def direct_wait_s(self) -> float:
        """How long a direct probe waits for its acknowledgement (a round trip)."""
        return 2 * self.ack_timeout_s * self.multiplier

    @property
    def indirect_wait_s(self) -> float:
        """How long indirect probes wait (two round trips)."""
        return 4 * self.ack_timeout_s * self.multiplier

    @property
    def refute_window_s(self) -> float:
        """How long one accusation gives its suspect to refute: the accusation to it and
        the refutation back, through a helper too (two round trips, as an indirect probe
        waits)."""
        return self.indirect_wait_s

    def new_seq(self) -> int:
        """A sequence number for a message that is no probe of mine (an accusation)."""
        self._seq += 1
        return self._seq

    # ------------------------------------------------------------ the merge
    def apply(self, update: Update, now: float) -> Update | None:
        """Merge one claim. About me and not alive: refute (returns my alive claim).
        About another member: keep the larger claim; returns it when it changed my view."""
        if update.member == self.me:
            if update.status != Status.ALIVE and update.incarnation >= self.incarnation:
                self.incarnation = update.incarnation + 1
                self._worse()  # Lifeguard: having to refute says I am slow to answer
                mine = Update(self.me, self.incarnation, Status.ALIVE)
                self._spread(mine)
                return mine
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
            self.tries.pop(update.member, None)
            self.confirmations.pop(update.member, None)
            if cleared and update.status == Status.ALIVE:
                self.cleared += 1
        return update

    def merge(self, updates: Iterable[Update], now: float) -> list[Update]:
        """Merge many claims; returns those that changed my view (and my refutations)."""
        return [c for u in updates if (c := self.apply(u, now)) is not None]

    def receive(
        self, rows: Iterable[tuple[int, int, int]], sender: int | None, now: float
    ) -> list[Update]:
        """Claims a message carried (``sender``'s). A suspicion of another member is not
        taken over (only its raiser confirms it) but counts as an independent
        confirmation of mine (``sender`` None: passed on by others, whose it is unknown,
        so it counts for nothing: it may be my own coming back); a claim against me is
        refuted (an alive claim of another clears why I suspected it). Returns what
        changed."""
        out = []
        for m, inc, st in rows:
            u = Update(m, inc, Status(st))
            if u.status == Status.SUSPECT and m != self.me:
                mine = self.view.get(m)
                if sender is None:
                    continue
                if mine is not None and mine.status == Status.SUSPECT and inc >= mine.incarnation:
                    self.confirmations.setdefault(m, set()).add(sender)
                continue
            c = self.apply(u, now)
            if c is not None:
                out.append(c)
                if c.status == Status.ALIVE and c.member != self.me:
                    self.reasons.pop(c.member, None)
        return out

    def alive(self, member: int, incarnation: int, now: float) -> Update | None:
        """Direct evidence (an acknowledgement, any message from it) at its incarnation."""
        self.evidence[member] = now
        return self.apply(Update(member, incarnation, Status.ALIVE), now)

    def suspect(
        self, member: int, now: float, timeout_s: float | None = None,
        reason: str | None = None, mute: bool = False, tries: int = 1,
    ) -> Update | None:  # fmt: skip
        """No answer on any probe path: suspect it at its current incarnation. A member
        whose probe paths are longer (far below me in the tree) may get a longer
        ``timeout_s`` before confirmation. The shell tells the suspect (the accusation,
        ``tries`` times, one :attr:`refute_window_s` apart) and the suspicion is
        piggybacked, so the suspect can refute and other suspecters count it.
        ``reason``: why (kept for telemetry); ``mute``: its beacon is loud (it is a
        beacon that does not answer)."""
        if self.status(member) != Status.ALIVE:
            return None
        u = self.apply(Update(member, self.incarnation_of(member), Status.SUSPECT), now)
        if u is not None:
            self.raised += 1
            self.tries[member] = max(1, tries)
            if timeout_s is not None:
                self.timeouts[member] = timeout_s
            if mute:
                self.mute.add(member)
            if reason is not None:
                self.reasons[member] = reason
            self._spread(u)
        return u

    def clear_suspicion(self, member: int, now: float) -> bool:
        """A direct answer from a member I suspect myself: my suspicion was wrong (the
        answer proves it alive at the incarnation I suspected). True if one was cleared."""
        if self.status(member) != Status.SUSPECT or member not in self.suspected_at:
            return False
        self.reprobe(member, now)
        self._gossip.pop(member, None)
        self.cleared += 1
        self.evidence[member] = now
        return True

    def answered(self, member: int, now: float) -> bool:
        """A direct answer from ``member``: True if it clears a suspicion I raised myself."""
        if member in self.reasons and self.clear_suspicion(member, now):
            self.reasons.pop(member, None)
            return True
        return False

    def confirm(self, member: int, now: float) -> Update | None:
        """Proof of a fault (a silent suspicion timed out, or a beacon heard at encounter
        range that never answers): faulty at its current incarnation."""
        if self.status(member) == Status.FAULTY:
            return None
        u = self.apply(Update(member, self.incarnation_of(member), Status.FAULTY), now)
        if u is not None:
            self._spread(u)
        return u

    def refute_time_s(self, member: int) -> float:
        """The time my suspicion of ``member`` gives it to refute: one refutation window
        per accusation sent (:meth:`suspect`'s ``tries``)."""
        if not self.refute_first:
            return 0.0
        return self.tries.get(member, 1) * self.refute_window_s

    def suspicion_timeout(self, member: int) -> float:
        """Lifeguard's dynamic suspicion timeout: from its full length (the configured
        one, or the time the accusations give the suspect to refute if longer),
        shrinking with the logarithm of the independent suspicions of the same member
        towards a quarter of it, never below the time to refute: nobody is confirmed
        before its accusations could have come back refuted."""
        refute = self.refute_time_s(member)
        full = max(self.timeouts.get(member, self.suspicion_timeout_s), refute)
        c = len(self.confirmations.get(member, ()))
        if c == 0:
            return full
        low = full * MIN_SUSPICION_SHARE
        frac = min(1.0, math.log(c + 1) / math.log(CONFIRMATIONS_K + 1))
        return max(low, refute, full - (full - low) * frac)

    def expired(self, now: float) -> list[int]:
        """Suspicions older than their timeout (to be confirmed by the shell)."""
        return sorted(
            m
            for m, since in self.suspected_at.items()
            if now - since >= self.suspicion_timeout(m) - 1e-9
        )

    def suspecting(self) -> bool:
        """A suspicion of mine is running (its expiry must be watched)."""
        return bool(self.suspected_at)

    def next_expiry(self) -> float | None:
        """When the earliest of my suspicions times out (the shell wakes me then)."""
        if not self.suspected_at:
            return None
        return min(since + self.suspicion_timeout(m) for m, since in self.suspected_at.items())

    def drop_suspicion(self, member: int) -> str:
        """The shell handled an expired suspicion (confirmed it, or probes it afresh);
        returns why it was raised."""
        self.suspected_at.pop(member, None)
        self.timeouts.pop(member, None)
        self.tries.pop(member, None)
        self.confirmations.pop(member, None)
        return self.reasons.pop(member, "probe")

    def reprobe(self, member: int, now: float) -> None:
        """An expired suspicion of a member I hear again: back to alive at its
        incarnation, to be probed afresh (a suspicion never outlives its timeout)."""
        self.drop_suspicion(member)
        self.view[member] = Update(member, self.incarnation_of(member), Status.ALIVE)

    # ------------------------------------------------------------ evidence
    def message_from(self, member: int, now: float) -> None:
        """A message from ``member`` itself: evidence that it is alive now."""
        self.evidence[member] = now

    def stale(self, member: int, now: float, after_s: float | None = None) -> bool:
        """No evidence of ``member`` within the probe interval (or ``after_s``)."""
        window = self.interval_s if after_s is None else max(after_s, self.interval_s)
        return now - self.evidence.get(member, -math.inf) >= window - 1e-9

    def observe(
        self, means: Mapping[int, float], now: float, loud_db: float = -math.inf
    ) -> frozenset[int]:
        """One sample of every emitter's mean reading (eq 6), taken standing still. A
        reading that moved by MOTION_DB from its reference is evidence (the member
        moves). Returns the members heard above ``loud_db`` in my previous sample and not
        detected at all in this one: a reason to probe now, never proof (a member at the
        edge of detection comes and goes with the noise, and is not counted). A silenced
        member stays in :attr:`silent` until it is detected again or answers a probe."""
        ref = self._reading
        for m, v in means.items():
            old = ref.get(m)
            if old is None:
                ref[m] = v
            elif abs(v - old) >= MOTION_DB:
                ref[m] = v
                self.evidence[m] = now
        silenced = frozenset(m for m in self._loud if m not in means)
        for m in silenced:
            ref.pop(m, None)
        self._loud = frozenset(m for m, v in means.items() if v > loud_db)
        self.silent = {m: t for m, t in self.silent.items() if m not in means}
        for m in silenced:
            self.silent[m] = now
        return silenced

    def expect(self, members: Iterable[int]) -> None:
        """The members I heard above P_thres at my discovery: one of them not detected at
        all in my first sample while I wait has fallen silent since."""
        self._loud = frozenset(members)

    def forget_readings(self) -> None:
        """I moved: my reference readings say nothing about the members' motion."""
        self._reading.clear()
        self._loud = frozenset()
        self.silent.clear()

    # ------------------------------------------------------------ probes
    def next_probes(
        self,
        now: float,
        needed: Iterable[int],
        urgent: Iterable[int] = (),
        links: Iterable[int] = (),
    ) -> list[int]:
        """The members to probe this period (at most ``per_period``). Among the members
        someone depends on (``needed``), believed alive and not under a probe: those
        without evidence within the probe interval, those whose link to me is in question
        (``links``: evidence of life says nothing of the link), and those that fell
        silent after their last evidence (:attr:`silent`: the silence is the newer news);
        the silent first (``urgent``), then round robin by id (memberlist)."""
        links = set(links)
        ev = self.evidence
        due = sorted(
            m
            for m in needed
            if self.can_probe(m)
            and (
                m in links
                or self.stale(m, now)
                or (m in self.silent and ev.get(m, -math.inf) < self.silent[m])
            )
        )
        if not due:
            return []
        hot = set(urgent)
        k = next((i for i, m in enumerate(due) if m > self._last_probed), 0)
        ring = due[k:] + due[:k]
        ring = [m for m in ring if m in hot] + [m for m in ring if m not in hot]
        picks = ring[: self.per_period]
        self._last_probed = picks[-1]
        return picks

    def probe(
        self, member: int, now: float, timeout_s: float | None = None, loud: bool = False,
        reason: str | None = None,
    ) -> Probe:  # fmt: skip
        """Start a direct probe of ``member`` (the shell sends a ping with this seq and
        waits ``direct_wait_s``); ``loud``: I hear it above P_thres, so it should answer
        me directly; ``reason``: a probe on suspicion (why, unless one is known)."""
        if reason is not None:
            self.reasons.setdefault(member, reason)
        self._seq += 1
        p = Probe(member, self._seq, timeout_s=timeout_s, loud=loud)
        self.probes[p.seq] = p
        self.mute.discard(member)
        return p

    def probing(self, member: int) -> bool:
        return any(p.member == member for p in self.probes.values())

    def can_probe(self, member: int) -> bool:
        """Believed alive and not already under a probe: a new probe may start."""
        return self.status(member) == Status.ALIVE and not self.probing(member)

    def acked(self, seq: int, incarnation: int, now: float) -> Update | None:
        """An acknowledgement (direct, or relayed by a helper) closes the probe; the
        incarnation it carries is merged either way (a relayed one can revive)."""
        p = self.probes.pop(seq, None)
        if p is None:
            return None
        self.silent.pop(p.member, None)  # it answered: alive (its link is the shell's matter)
        if not p.indirect:
            self._better()
        elif p.loud:
            self._worse()  # Lifeguard: others reached a member I hear, my probe did not
        return self.alive(p.member, incarnation, now)

    def timed_out(self, seq: int, candidates: Iterable[int], now: float, tries: int = 1):
        """The probe's wait ended without an acknowledgement. After the direct probe:
        returns ``("indirect", helpers)`` (up to ``indirect_probes`` of ``candidates``);
        after the indirect probes (or with no helper): ``("suspect", update)`` (a loud
        member is then :attr:`mute`; ``tries``: accusations, as for :meth:`suspect`)."""
        p = self.probes.get(seq)
        if p is None:
            return None
        helpers = tuple(c for c in candidates if c not in (self.me, p.member))
        helpers = helpers[: self.indirect_probes]
        if not p.indirect and helpers:
            p.indirect = True
            return ("indirect", helpers)
        del self.probes[seq]
        u = self.suspect(p.member, now, p.timeout_s, tries=tries)
        if p.loud:
            self.mute.add(p.member)
        if u is not None:
            self.reasons.setdefault(p.member, "probe")
        return ("suspect", u)

    def helpers(self, first: Iterable[int], exclude: Iterable[int] = ()) -> list[int]:
        """Up to ``indirect_probes`` helpers for an indirect probe: ``first`` (the tree
        route, the neighbours that heard the member) in order, then the loudest members of
        my last sample; only members believed alive. No sort of the whole fleet."""
        k = self.indirect_probes
        skip = set(exclude) | {self.me}
        out: list[int] = []
        for m in first:
            if m not in skip and self.status(m) == Status.ALIVE:
                out.append(m)
                skip.add(m)
                if len(out) >= k:
                    return out
        loud = heapq.nlargest(k + len(skip), self._reading.items(), key=lambda kv: kv[1])
        for m, _v in loud:
            if m not in skip and self.status(m) == Status.ALIVE:
                out.append(m)
                if len(out) >= k:
                    break
        return out

    def forget_probes(self) -> None:
        """A rebuild: outstanding probes (and relays) belong to the old tree; I may have
        moved."""
        self.probes.clear()
        self.relays.clear()
        self.forget_readings()

    def relay(self, seq: int, target: int, to: int) -> None:
        """I pass an indirect probe of ``target`` one hop down; its answer goes to ``to``."""
        self.relays[(seq, target)] = to

    def relayed(self, seq: int, subject: int) -> int | None:
        """Whom to pass the answer of a relayed probe to (None: not relayed by me)."""
        return self.relays.pop((seq, subject), None)

    # ------------------------------------------------------------ links and rechecks
    def link_fine(self, member: int) -> None:
        """An answer that says nothing against the link to ``member``."""
        self.cut.pop(member, None)

    def link_doubted(self, member: int, need: int) -> bool:
        """``member`` answered only through a helper, while its link should hold: True at
        ``need`` such probes in a row (the link is cut; every count starts over)."""
        self.cut[member] = self.cut.get(member, 0) + 1
        if self.cut[member] < need:
            return False
        self.cut.clear()
        return True

    def due_rechecks(self, loud: Iterable[int], now: float, first_gap_s: float) -> list[int]:
        """Members I hold faulty and hear loud (``loud``, in order) to ping directly now, so
        that a healthy one refutes: each unanswered recheck doubles the gap to the next (a
        static faulty beacon never answers)."""
        out = []
        for m in loud:
            due, gap = self.rechecks.get(m, (now, first_gap_s))
            if due > now + 1e-9 or self.probing(m):
                continue
            self.rechecks[m] = (now + gap, 2 * gap)
            out.append(m)
        return out

    def revived(self, member: int) -> None:
        """A member I held faulty answered at a higher incarnation: no more rechecks."""
        self.rechecks.pop(member, None)

    # ------------------------------------------------------------ Lifeguard
    def _worse(self) -> None:
        self.health = min(self.health_cap, self.health + 1)

    def _better(self) -> None:
        self.health = max(0, self.health - 1)

    def _spread(self, update: Update) -> None:
        """Queue a claim for piggybacking: about 3 log10(N + 1) transmissions."""
        n = max(1, math.ceil(3 * math.log10(self.fleet_size + 1)))
        self._gossip[update.member] = (update, n)

    def piggyback(self) -> tuple[tuple[int, int, int], ...]:
        """Claims to attach to my next message (most transmissions left first), each
        counted down; a claim overtaken by my view is dropped."""
        if not self._gossip:
            return ()
        out = []
        for m, (u, left) in sorted(self._gossip.items(), key=lambda kv: -kv[1][1])[:PIGGYBACK_MAX]:
            current = (
                Update(self.me, self.incarnation, Status.ALIVE)
                if m == self.me
                else self.view.get(m)
            )
            if current != u or left <= 1:
                del self._gossip[m]
                if current != u:
                    continue
            else:
                self._gossip[m] = (u, left - 1)
            out.append(u.row())
        return tuple(out)
