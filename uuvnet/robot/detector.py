"""Fault detection (section 4.3, docs/model.md §8): the SWIM/Lifeguard shell around
:class:`~uuvnet.robot.membership.Membership`.

A :class:`Detector` probes (ping, ping-req through helpers, then a suspicion), answers
and relays probes, merges the claims messages carry (refuting one about me), confirms
the suspicions that time out, rechecks the UUVs it holds faulty, listens while outside
the tree, and decides what a detection means: a waypoint (4.3.2) or a rebuild (4.3.1).
It holds a narrow handle on its agent (:class:`DetectorHost`); its membership loop is a
generator of requests (:mod:`uuvnet.robot.requests`), its timers go through the agent's
own :class:`~uuvnet.robot.requests.Effects`.
"""

from __future__ import annotations

import math
from typing import Any, Protocol

import numpy as np

from uuvnet.robot.epochs import raised_power
from uuvnet.robot.loss import LossMeter
from uuvnet.robot.membership import Membership, Status
from uuvnet.robot.messages import Announce, Ping, PingAck, PingReq
from uuvnet.robot.params import AgentParams
from uuvnet.robot.ports import Body, Telemetry
from uuvnet.robot.requests import Clock, Effects, Signal, Sleep
from uuvnet.robot.tree import TreeState
from uuvnet.robot.waypoints import WaypointBook

__all__ = ["Detector", "DetectorHost"]

INF = math.inf
#: Forwards of an accusation's and a refutation's announcement: paths around what cuts
#: my one- and two-hop probe paths to a suspect (an obstacle near me shadows the UUVs
#: around me too), twice the length of an indirect probe's.
ACCUSATION_HOPS = 4
#: Passing an accusation or a refutation on: a random wait of up to this, plus one longest
#: packet per copy, then only if fewer than PASS_ON_COPIES copies were heard meanwhile.
PASS_ON_WAIT_S = 0.1
PASS_ON_COPIES = 3


class DetectorHost(Protocol):
    """What the detector reads of its agent (``UUVAgent`` satisfies it)."""

    id: int
    params: AgentParams
    body: Body
    telemetry: Telemetry
    clock: Clock
    effects: Effects
    members: Membership
    loss: LossMeter
    book: WaypointBook
    tree: TreeState
    started: Signal
    _released: Signal
    encountered: set[int]
    epoch: int
    root: int
    p0_db: float
    alive: bool
    faulty: frozenset[int]
    rng: Any  # its own random draws (random.Random)
    reported_faulty: frozenset[int]

    @property
    def waypoints(self) -> frozenset[int]: ...
    @property
    def wait_list(self) -> frozenset[int]: ...
    def _send(self, cls: type, to: int | None = None, **fields: Any) -> None: ...
    def _is_waypoint(self, member: int) -> bool: ...
    def _wp_claims(self, members: Any) -> frozenset[tuple[int, int]]: ...
    def _add_waypoints(self, waypoints: frozenset[int]) -> None: ...
    def _learn_waypoints(self, claims: Any, notify: bool = True) -> None: ...
    def _check_complete(self) -> None: ...
    def _maybe_release(self) -> None: ...
    def _take_back(self, member: int) -> None: ...
    def initiate_stop(self, reason: str, faulty: frozenset[int] = ..., root: int | None = ...,
                      power_db: float | None = ...) -> None: ...  # fmt: skip


class Detector:
    """Probes, suspicions and confirmations on behalf of ``host``."""

    def __init__(self, host: DetectorHost) -> None:
        self.host = host
        self.id = host.id
        self.params = host.params
        self.body = host.body
        self.telemetry = host.telemetry
        self.clock = host.clock
        self.effects = host.effects
        self.members = host.members
        self._send = host._send
        self.idle: Signal | None = None  # the membership loop sleeps on it, idle
        self.outside: frozenset[int] | None = None  # not in the tree: whom I heard then
        self.refuted_fault = False  # I refuted a fault claim: a tree may have left me out
        self.passed_on: set[tuple[int, int, int]] = set()  # claims I forwarded (announce)
        self.copies: dict[tuple[int, int, int], int] = {}  # heard while I wait to pass on
        #: suspicions of mine in a row that a refutation cleared while no probe reached
        #: the member: alive, and my probe paths to it are cut
        self.unreachable: dict[int, int] = {}
        #: my suspicions raised by a probe: the paths it tried in vain (direct, helpers)
        self.paths: dict[int, int] = {}

    # ------------------------------------------------------------ claims, evidence
    def tell_if_accused(self, member: int) -> None:
        """A message from ``member`` itself: it is alive, whatever I was told. If I hold it
        faulty or a waypoint, tell it (a ping carrying the claim), so that it refutes."""
        if not self.params.detect_faults:
            return
        claim = None
        if self.members.status(member) == Status.FAULTY:
            claim = self.members.rows_about(member)
        elif self.host._is_waypoint(member):
            claim = ((member, self.host.book.named[member], int(Status.FAULTY)),)
        if claim:
            self._send(Ping, to=member, seq=0, claims=claim)

    def merge_claims(self, claims, sender: int | None = -1, hops: int = 1) -> bool:
        """Merge claims a message carried (``Membership.receive``: ``sender``'s suspicion
        only counts as a confirmation); one against me is refuted at once, announced
        and passed on ``hops`` times (as far as the claim travelled to me, and one more).
        True when another member is now held faulty (my wait list may have shrunk)."""
        faulty = False
        suspected = self.members.suspected_at
        why = self.members.reasons
        mine = {r[0]: why.get(r[0]) for r in claims if r[0] in suspected} if suspected else {}
        for c in self.members.receive(claims, sender, self.clock.now):
            if c.member == self.id:
                self.telemetry.emit("refuted", self.id, incarnation=c.incarnation)
                if any(m == self.id and st == Status.FAULTY for m, _i, st in claims):
                    self.refuted_fault = True
                self.announce((c,), hops=hops)  # back to my accusers
            elif c.status == Status.FAULTY:
                faulty = True
            else:
                self._taken_back(c.member)
                if c.member in mine:
                    self.telemetry.emit("suspicion_refuted", self.id, member=c.member)
                    self._refuted_unreached(c.member, mine[c.member])
        return faulty

    def _refuted_unreached(self, member: int, how: str | None) -> None:
        """A suspicion of mine refuted by an announcement (the accusation reached
        ``member`` the long way round) while none of my probes reached it: it is alive,
        and my probe paths to it are cut. ``missed_acks`` such suspicions in a row (more
        under the loss I observe) of my child while I wait for it (its report during
        the build, its trip after the start), or of the ancestor I am looking for (I
        lost its signal and cannot find it; refuted by any path): our tree link is
        lost, as
        when it answers only through a helper (``_link_evidence``); rebuild from where
        the fleet is (else I would suspect it, and it refute, for ever). A suspicion a
        probe raised counts as many misses in a row as the probe tried paths (the direct
        ping, each helper). One miss is enough for the ancestor I lost (``how``
        "lost_signal": I backtracked and searched for it, and no probe path reached it
        either: it is alive and I cannot find it), under no observed loss."""
        host = self.host
        n = self.unreachable.get(member, 0) + self.paths.pop(member, 1)  # misses in a row
        self.unreachable[member] = n
        target = self.body.target  # the ancestor I am visiting (None: I stand)
        waiting = member in host.tree.children and target is None
        seeking = target == member
        base = 1 if seeking and how == "lost_signal" else self.params.missed_acks
        if n < host.loss.need(base):
            return
        if not (waiting or seeking):
            return  # (a descendant further down may be on its way, out of my range)
        self.unreachable.pop(member, None)
        host.loss.explained(member)
        self.telemetry.emit("link_lost", self.id, peer=member)
        host.initiate_stop(f"lost_link u{member}")

    def _taken_back(self, member: int) -> None:
        """``member`` refuted the fault that left it out of my epoch's tree: it is no
        longer left out (no new epoch for a refutation, docs/model.md §8)."""
        if member in self.host.faulty:
            self.host._take_back(member)

    def local_evidence(self, member: int) -> None:
        """A direct answer from ``member`` clears a suspicion I raised myself."""
        self.unreachable.pop(member, None)
        if self.members.answered(member, self.clock.now):
            self.telemetry.emit("suspicion_refuted", self.id, member=member)

    def raise_suspicion(self, member: int, how: str, probe: bool = False) -> None:
        """Suspect ``member`` (a missing encounter reply, its beacon heard above P_e), or
        first probe it (a lost signal: silence alone is never proof)."""
        if self.host._is_waypoint(member) or member in self.host.faulty:
            return
        if probe:
            if self.members.can_probe(member):
                self._probe(member, self._helpers(member), reason=how)
            return
        tries = self.host.loss.need(1)
        u = self.members.suspect(member, self.clock.now, reason=how, mute=True, tries=tries)
        if u is not None:
            self.nudge()
            self.telemetry.emit("suspected", self.id, member=member, how=how)
            self._accuse(member, tries, self.members.suspected_at[member])

    def _accuse(self, member: int, tries: int, since: float) -> None:
        """Tell a suspect that I suspect it (SWIM: the suspicion travels to it, not only
        on whatever messages happen to go out): a ping carrying my claim, directly and
        through up to ``indirect_probes`` helpers (a ping-req carrying it; the helper
        pings the suspect with it), so that a healthy suspect refutes and its answer or
        its announcement comes back. Again each refutation window while the suspicion
        ``since`` runs, ``tries`` times in all (as many misses in a row as the loss I
        observe needs to be evidence, ``LossMeter.need``); the suspicion's timeout covers
        them all (``Membership.refute_time_s``)."""
        members = self.members
        if not self.params.refute_first:
            return  # the paper's protocol: the suspicion rides on gossip only
        if not self.host.alive or members.status(member) != Status.SUSPECT:
            return
        if members.suspected_at.get(member) != since:
            return  # refuted or confirmed since (or a newer suspicion of its own)
        claims = members.rows_about(member)
        if claims and claims[0] not in self.passed_on:  # the first time: it travels
            self.passed_on.add(claims[0])
            self._send(Announce, claims=claims, hops=ACCUSATION_HOPS)
        self._send(Ping, to=member, seq=members.new_seq(), claims=claims)
        seq = members.new_seq()
        for h in self._helpers(member)[: self.params.indirect_probes]:
            self._send(PingReq, to=h, seq=seq, target=member, claims=claims)
        if tries > 1:
            self.effects.after(
                members.refute_window_s, lambda: self._accuse(member, tries - 1, since)
            )

    def announce(self, claims, waypoints: frozenset[int] = frozenset(), hops: int = 0) -> None:
        """Tell the UUVs around of a membership change (refutation, fault, waypoint),
        passed on ``hops`` times."""
        rows = tuple(u.row() for u in claims)
        self.passed_on.update(rows)
        self._send(Announce, claims=rows, waypoints=self.host._wp_claims(waypoints), hops=hops)

    def on_announce(self, msg: Announce) -> None:
        # a suspicion passed on is nobody's I know: no independent confirmation
        travelled = max(0, ACCUSATION_HOPS - msg.hops)  # forwards it took to reach me
        self.merge_claims(msg.claims, msg.sender if travelled == 0 else None, travelled + 1)
        self.host._learn_waypoints(msg.waypoints)
        if msg.hops > 0 and self.host.alive:
            # an accusation or a refutation travelling: pass on what I had not passed on,
            # after a random wait, unless enough neighbours passed it on meanwhile (the
            # counter-based scheme against broadcast storms: among a thousand UUVs around
            # the root every one passing it on made 1.5 million receptions of a few)
            copies = self.copies
            for r in msg.claims:
                if r in copies:
                    copies[r] += 1
            new = tuple(r for r in msg.claims if r not in self.passed_on and r[0] != self.id)
            if new:
                self.passed_on.update(new)
                for r in new:
                    copies[r] = 1
                hops = msg.hops - 1
                window = PASS_ON_WAIT_S + PASS_ON_COPIES * self.params.packet_s
                wait = self.host.rng.uniform(0.0, window)
                self.effects.after(wait, lambda: self._pass_on(new, hops))

    def _pass_on(self, claims, hops: int) -> None:
        """Pass on those of ``claims`` that fewer than PASS_ON_COPIES neighbours passed on
        while I waited (their copies reached where mine would)."""
        copies = self.copies
        rows = tuple(r for r in claims if copies.pop(r, 0) < PASS_ON_COPIES)
        if rows and self.host.alive:
            self._send(Announce, claims=rows, hops=hops)

    # ------------------------------------------------------------ probes (SWIM)
    def _helpers(self, member: int) -> list[int]:
        """Indirect probe paths to ``member``: for a descendant, down the tree (my child
        on its branch relays hop by hop: they stand and wait for it); then a neighbour
        of mine that heard it at its discovery, then its own tree neighbours (its
        parent and children: a tree edge is a mutual neighbourship), then the other
        neighbours that heard it, then the UUVs loudest in my last sample. Paths of
        different kinds first: what cuts my link to it (an obstacle near me) often cuts
        those of the UUVs around me too."""
        host = self.host
        tree = host.tree
        route = tree.route_child(member)
        down = [] if route is None or route == member else [route]
        heard = tree.heard_by(member)
        kin = [c for c, parent in tree.tree_parent.items() if parent == member]
        up = tree.tree_parent.get(member)
        if up is not None and up != self.id:
            kin.insert(0, up)
        skip = host.waypoints | host.faulty | {member}
        return self.members.helpers(down + heard[:1] + kin + heard[1:], exclude=skip)

    def _probe(self, member: int, helpers: list[int], timeout_s: float | None = None,
               loud: bool = False, reason: str | None = None) -> None:  # fmt: skip
        """SWIM: a direct ping; after a round trip (twice ack_timeout), ping-req through
        ``helpers`` (two round trips); then a suspicion (``Membership.timed_out``)."""
        pr = self.members.probe(member, self.clock.now, timeout_s, loud=loud, reason=reason)
        self._send(Ping, to=member, seq=pr.seq, claims=self.members.rows_about(member))
        self.effects.after(
            self.members.direct_wait_s, lambda: self._probe_timeout(pr.seq, member, helpers)
        )

    def _probe_timeout(self, seq: int, member: int, helpers: list[int]) -> None:
        if not self.host.alive:
            return
        p = self.members.outstanding(seq)
        if p is None:
            return  # acknowledged
        if not p.indirect:
            self.host.loss.unanswered(member)  # my direct ping: a loss, or a fault
        tries = self.host.loss.need(1)
        kind, value = self.members.timed_out(seq, helpers, self.clock.now, tries=tries)
        if kind == "indirect":
            claims = self.members.rows_about(member)
            for h in value:
                self._send(PingReq, to=h, seq=seq, target=member, claims=claims)
            self.effects.after(
                self.members.indirect_wait_s, lambda: self._probe_timeout(seq, member, helpers)
            )
        elif value is not None:
            self.nudge()
            tried = [h for h in helpers if h not in (self.id, member)]
            self.paths[member] = 1 + len(tried[: self.params.indirect_probes])
            how = self.members.reasons[member]
            self.telemetry.emit("suspected", self.id, member=member, how=how)
            self._accuse(member, tries, self.members.suspected_at[member])

    def on_ping(self, msg: Ping) -> None:
        if msg.to != self.id:
            return
        self.merge_claims(msg.claims)
        self._send(PingAck, to=msg.sender, seq=msg.seq, origin=msg.origin, subject=self.id,
                   incarnation=self.members.incarnation,
                   standing=not self.host._released.triggered)  # fmt: skip

    def on_ping_req(self, msg: PingReq) -> None:
        """Probe ``target`` for the sender: directly, or (a descendant I did not hear at
        discovery) one hop further down the tree, remembering whom to answer."""
        if msg.to != self.id or msg.target == self.id:
            return
        tree = self.host.tree
        down = tree.route_child(msg.target)
        if down is not None and down != msg.target and msg.target not in tree.heard:
            self.members.relay(msg.seq, msg.target, msg.sender)
            self._send(PingReq, to=down, seq=msg.seq, target=msg.target, claims=msg.claims)
            return
        self._send(Ping, to=msg.target, seq=msg.seq, origin=msg.sender, claims=msg.claims)

    def on_ping_ack(self, msg: PingAck) -> None:
        if msg.to != self.id:
            return
        members = self.members
        up = msg.origin if msg.origin >= 0 and msg.origin != self.id else None  # a helper's
        if up is None:
            up = members.relayed(msg.seq, msg.subject)  # a tree-routed probe's
        if up is not None:  # relay the answer of an indirect probe, one hop back
            self._send(PingAck, to=up, seq=msg.seq, subject=msg.subject,
                       incarnation=msg.incarnation, standing=msg.standing)  # fmt: skip
            return
        probe = members.outstanding(msg.seq)
        if probe is None or probe.member != msg.subject:
            # an accusation's answer (or a late one): the suspect refuted at a higher
            # incarnation, or it is old news
            was = members.status(msg.subject)
            how = members.reasons.get(msg.subject)
            u = members.alive(msg.subject, msg.incarnation, self.clock.now)
            if u is not None and was == Status.SUSPECT and self.body.target == msg.subject:
                self._refuted_unreached(msg.subject, how)  # alive, and I cannot find it
            else:
                self.unreachable.pop(msg.subject, None)  # a probe path reached it
            if u is not None and was != Status.ALIVE:
                members.reasons.pop(msg.subject, None)
                self._taken_back(msg.subject)
                self.telemetry.emit("suspicion_refuted", self.id, member=msg.subject)
            return
        if not probe.indirect:
            self.host.loss.answered(msg.subject)  # my direct ping, answered
        self._link_evidence(msg.subject, indirect=probe.indirect, standing=msg.standing)
        was_faulty = members.status(msg.subject) == Status.FAULTY
        members.acked(msg.seq, msg.incarnation, self.clock.now)
        self.local_evidence(msg.subject)
        if was_faulty and members.status(msg.subject) == Status.ALIVE:
            self._revived(msg.subject)
        elif msg.subject in members.cut and members.can_probe(msg.subject):
            # a link in question is checked again at once, while both still stand
            self._probe(msg.subject, self._helpers(msg.subject))

    def _revived(self, member: int) -> None:
        """A UUV confirmed faulty answered at a higher incarnation: it is healthy. If the
        tree I am in left it out (it is not below me, above me or my root: discarded, or
        in the other part of a split fleet), a stop and rebuild takes it back (model §8)."""
        host = self.host
        self.members.revived(member)
        self._taken_back(member)
        self.telemetry.emit("suspicion_refuted", self.id, member=member)
        tree = host.tree
        mine = member == host.root or member in tree.descendants or member in tree.path
        if not mine and host.alive:
            host.initiate_stop(f"u{member} alive")

    def _link_evidence(self, member: int, indirect: bool, standing: bool) -> None:
        """A tree link cut while both ends are alive (Algorithm 2, lines 13-18; model §8):
        my standing child answers only through a helper, ``missed_acks`` probes in a
        row (more under the loss I observe: ``LossMeter.need``), while I stand too.
        Nobody is faulty: rebuild the tree from where the fleet is."""
        host = self.host
        if not indirect or not standing or member not in host.tree.children:
            self.members.link_fine(member)
            return
        if not host.started.triggered or host._released.triggered:
            return
        need = host.loss.need(self.params.missed_acks)
        if self.members.link_doubted(member, need):
            host.loss.explained(member)  # its misses were the cut, not the channel
            self.telemetry.emit("link_lost", self.id, peer=member)
            host.initiate_stop(f"lost_link u{member}")

    # ------------------------------------------------------------ the membership loop
    def membership_loop(self):
        """Every probe interval (stretched by Lifeguard's health multiplier): confirm the
        suspicions that timed out (woken at the earliest expiry too), and, while I stand
        and someone depends on a member, probe the members whose evidence is old. During
        the build: my children that accepted me and have not reported. While I wait for
        my descendants (Algorithm 2, line 8): a sample of every signal gives motion
        evidence and silences; whom I watch: ``TreeState.watched``."""
        p, host, members, clock, body = self.params, self.host, self.members, self.clock, self.body
        n = len(p.fleet)
        # staggered phases: probes of neighbours at the same instant would collide
        yield Sleep(p.ping_interval_s * (self.id % n) / n)
        tick = clock.now + members.interval_s
        while host.alive:
            if self._nothing_to_watch():
                self.idle = Signal(self.effects)
                yield self.idle  # until a rebuild, a suspicion or the outside wakes me
                self.idle = None
                tick = clock.now
            wake = tick
            expiry = members.next_expiry()
            if expiry is not None and expiry < wake:
                wake = expiry
            yield Sleep(max(0.0, wake - clock.now))
            if not host.alive:
                return
            yield from self._expire()
            if not host.alive:
                return
            if clock.now < tick - 1e-9:
                continue  # woken for an expiry only
            tick = clock.now + members.interval_s
            epoch = host.epoch
            if self.outside is not None:
                yield from self._listen_outside()
                continue
            tree = host.tree
            if host._released.triggered or not tree.discovered:
                continue
            if not host.started.triggered:
                # building the tree: a child that accepted me but broke before its
                # report would hold the convergecast (and the whole fleet) for good
                # (a child is quiet while its own subtree builds: on a slow modem for
                # several flood hops, so only a long silence is worth a probe)
                quiet = 4 * p.rebuild_hop_s
                unreported = {
                    c for c in tree.children - set(tree.reports)
                    if members.stale(c, clock.now, quiet)
                }  # fmt: skip
                # and a neighbour heard above P_thres still silent after every retry
                # of my hop count (protocol.ask_again): alive, or not?
                silent = tree.silent()
                for m in members.next_probes(clock.now, unreported | silent):
                    self._probe(m, self._helpers(m), loud=m in silent)
                continue
            pending = host.wait_list - host.encountered
            if not pending and not members.faulty():
                continue  # nobody to wait for, nobody to recheck: no sample needed
            yield body.sense(None)
            if host.epoch != epoch or not host.alive or host._released.triggered:
                continue
            means = _means(body.latest)
            members.observe(means, clock.now, p.p_thres_db)
            silenced = set(members.silent)  # fell silent, not heard nor answered since
            # loud: above P_thres (a detection near the floor may be noise, model §2, not
            # a UUV the modem can reach)
            loud = _above(means, p.p_thres_db)
            cut = members.cut
            tree = host.tree
            need = tree.watched(pending, loud, silenced, cut, p.approach == "waypoint")
            for m in members.next_probes(clock.now, need, silenced, links=cut):
                k = tree.depth_if_quiet(m, loud)  # Lifeguard: k timeouts
                timeout = None if k is None else k * p.suspicion_timeout_s
                self._probe(m, self._helpers(m), timeout, loud=m in loud)
            self._recheck_faulty(loud)

    def _nothing_to_watch(self) -> bool:
        """Moving (released), or standing with nobody to wait for and nobody to recheck,
        no suspicion of mine running, not outside the tree: the loop has nothing to do
        until one of those changes (each change nudges it)."""
        host = self.host
        if not host.started.triggered or self.outside is not None:
            return False
        if self.members.suspecting():
            return False
        if host._released.triggered:
            return True
        return not (host.wait_list - host.encountered) and not self.members.faulty()

    def nudge(self) -> None:
        """Wake the idle membership loop (a rebuild began, a suspicion was raised, I am
        outside the tree)."""
        ev = self.idle
        if ev is not None and not ev.triggered:
            ev.succeed()

    def _expire(self):
        """Suspicions that timed out: confirm them, or probe afresh one detected again."""
        host, members, body = self.host, self.members, self.body
        for m in members.expired(self.clock.now):
            yield body.sense((m,))  # is its beacon still on?
            if not host.alive:
                return
            # still within the modem's range (detected at all: a reading at the edge of
            # P_thres is a coin toss of the noise, its detection is not)
            detected = body.latest.get(m) is not None
            beacon = detected and m in members.mute  # loud, and answered nothing
            how = members.drop_suspicion(m)
            if not (detected and not beacon):
                host.loss.explained(m)  # confirmed: its misses were its fault
            if detected and not beacon:
                # it failed out of my range and is detected now: probe it afresh
                members.reprobe(m, self.clock.now)
                self._probe(m, self._helpers(m), None, loud=True)
                continue
            if not beacon and self.params.approach == "waypoint" and host.tree.far_below(m):
                # no answer on any probe path, and out of my range below a faulty UUV:
                # confirmed faulty here (off my wait list, told to the UUVs above me
                # when I reach them); no rebuild (it cannot bring a static UUV nearer),
                # no waypoint (nobody met it); a message from it takes it back
                members.confirm(m, self.clock.now)
                host.reported_faulty = host.reported_faulty | {m}
                self.telemetry.emit("fault_detected", self.id, faulty=m, how=how, waypoint=False)
                host._maybe_release()
                continue
            self.fault_detected(m, how, beacon=beacon)

    def _recheck_faulty(self, loud: set[int]) -> None:
        """A UUV I hold faulty whose beacon is loud may be healthy after all (a
        confirmation made while an obstacle cut us apart, or by the other side of a split
        fleet): ping it directly, with my claim about it, so that it refutes."""
        loud_faulty = sorted(loud & self.members.faulty() - self.host.waypoints)
        gap = self.params.ping_interval_s  # before the second recheck
        for m in self.members.due_rechecks(loud_faulty, self.clock.now, gap):
            self._probe(m, [], None, loud=True)  # direct only: its answer is the proof

    def _listen_outside(self):
        """Outside the tree at full power, or hidden at the first build (Algorithm 2, lines
        13-18; model §8): every probe period, listen; a UUV loud (above P_thres) that I did
        not hear at discovery (an obstacle moved, or it came nearer) means the tree can
        take me in now: flood a stop, so that the rebuild does."""
        host = self.host
        epoch = host.epoch
        if host.tree.hops < INF:
            self.outside = None  # a hop count reached me after all: I am in the tree
            return
        yield self.body.sense(None)
        if not host.alive or epoch != host.epoch or self.outside is None:
            return
        loud = _above(_means(self.body.latest), self.params.p_thres_db)
        news = loud - self.outside - (host.faulty | self.members.faulty() | host.waypoints)
        if news:
            self.outside = None
            self.telemetry.emit("newly_visible", self.id, heard=sorted(news))
            host.initiate_stop("newly_visible")

    # ------------------------------------------------------------ what a detection means
    def check_isolated(self, epoch: int) -> None:
        """No hop count within the isolation delay of discovery: I am not in the tree.
        Raise my power one step and flood a stop at that power, so the whole fleet
        rebuilds with a longer range (section 4.3; the merge keeps the highest power)."""
        host = self.host
        if epoch != host.epoch or not host.alive:
            return
        if host.tree.hops < INF:
            self.refuted_fault = False  # in the tree after all
            return
        if self.refuted_fault:
            # a tree built while I was held faulty left me out: my refutation takes me
            # back at the power I have (no evidence that my range is too short)
            self.refuted_fault = False
            host.initiate_stop(f"u{self.id} alive")
            return
        p = self.params
        power = raised_power(host.p0_db, p.power_step_db, p.power_max_db)
        if power is None:
            self.outside = frozenset(host.tree.heard)  # at the maximum: stay, and listen
            self.nudge()
            return
        self.telemetry.emit("power_raised", self.id, p0_db=power, epoch=host.epoch + 1)
        host.initiate_stop("not in the tree", power_db=power)

    def fault_detected(self, faulty: int, how: str, beacon: bool) -> None:
        """Local detection (4.3): use a static faulty UUV as a waypoint (4.3.2), or
        discard it and rebuild the tree without it (4.3.1)."""
        host = self.host
        if faulty in host.faulty or host._is_waypoint(faulty) or faulty == self.id:
            return
        if self.params.approach == "waypoint" and beacon and faulty != host.root:
            self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how, waypoint=True)
            host.book.name((faulty,), self.members.incarnation_of)
            self.announce((), waypoints=frozenset({faulty}))
            host._add_waypoints(frozenset({faulty}))
            host._check_complete()  # a child that broke before its report is dropped
            return
        self.members.confirm(faulty, self.clock.now)
        self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how)
        tree = host.tree
        in_tree = faulty == host.root or faulty in tree.heard or faulty in tree.descendants
        if not in_tree and faulty not in tree.path:
            host._check_complete()  # (it may have been a child that never reported)
            return  # not in the tree I am in (a suspicion of an older tree): no rebuild;
            # the confirmation travels in the next stop's membership table
        root = self.id if faulty == host.root else None
        host.initiate_stop(f"{how} of u{faulty}", root=root)


def _means(latest) -> dict[int, float]:
    """Every emitter's mean reading (eq 6) in a sample, in one numpy pass."""
    if not latest:
        return {}
    ids = list(latest)
    means = np.stack([latest[e] for e in ids]).mean(axis=1)
    return dict(zip(ids, means.tolist(), strict=True))


def _above(means: dict[int, float], p_db: float) -> set[int]:
    """The emitters whose mean reading (eq 6) exceeds ``p_db``."""
    return {e for e, v in means.items() if v > p_db}
