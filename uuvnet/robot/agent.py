"""One UUV's program: the activities and handlers that carry out Algorithms 1 and 2,
encounters, fault detection and rebuilds (docs/protocol.md).

A :class:`UUVAgent` knows only what its six intensity sensors measure (through its
:class:`~uuvnet.robot.ports.Body`) and what its modem receives. Its activities are
generators of requests (:mod:`uuvnet.robot.requests`) that a driver carries out:

* the **receiver** handles every message as it arrives (hop counts, parent
  acknowledgements, subtree reports, start, stop floods, encounters, pings);
* the **journey** stands still to discover neighbours, waits for the tree, waits for its
  descendants (Algorithm 2, line 8), then visits every ancestor on its path to the root
  by following the gradient of the current target's signal (section 4.4);
* the **membership loop** (fault detection on) probes the members someone waits for.

A stop flood (new ``epoch``) interrupts the journey, which starts over from neighbour
discovery at the current position, possibly with another root and another power.

This module is the glue. The state and the decisions are the agent's runtime-free
parts': :class:`~uuvnet.robot.tree.TreeState` (Algorithm 1),
:class:`~uuvnet.robot.steering.Steering` (Algorithm 2's law),
:class:`~uuvnet.robot.membership.Membership` (SWIM, Lifeguard),
:class:`~uuvnet.robot.waypoints.WaypointBook` (4.3.2) and :mod:`uuvnet.robot.epochs`
(stop floods, merges, adoption). Two concerns' glue lives beside it, each with a narrow
handle on the agent: :class:`~uuvnet.robot.detector.Detector` (``agent.detector``:
probes, suspicions, the membership loop) and :class:`~uuvnet.robot.journey.Journey`
(``agent.travel``: the visits of Algorithm 2, encounters). The agent feeds them, sends
what they decide, and asks its driver for timers, activities and interrupts through its
:class:`Effects`.
"""

from __future__ import annotations

import math
import random
from dataclasses import replace

from uuvnet.acoustics.modem import Modem
from uuvnet.robot.autopilot import AutopilotLaw
from uuvnet.robot.detector import Detector
from uuvnet.robot.epochs import Action, Knowledge, adopt, merge, new_stop, on_stop
from uuvnet.robot.journey import Journey
from uuvnet.robot.loss import LossMeter
from uuvnet.robot.membership import Membership, Status, Update
from uuvnet.robot.messages import (
    Announce,
    EncounterReply,
    EncounterRequest,
    HopCount,
    Message,
    ParentAck,
    Ping,
    PingAck,
    PingReq,
    ReportAck,
    Start,
    Stop,
    SubtreeReport,
)
from uuvnet.robot.params import AgentParams
from uuvnet.robot.ports import Body, Telemetry
from uuvnet.robot.requests import RECEIVE, Clock, Effects, Interrupted, Signal
from uuvnet.robot.steering import Steering
from uuvnet.robot.tree import Offer, TreeState, isolation_delay
from uuvnet.robot.waypoints import WaypointBook

INF = math.inf


class UUVAgent:
    """A UUV's onboard software (Algorithms 1 and 2 of the paper)."""

    def __init__(
        self,
        params: AgentParams,
        body: Body,
        modem: Modem,
        telemetry: Telemetry,
        clock: Clock,
    ) -> None:
        """``body``, ``modem`` and ``telemetry`` are this UUV's own handles, ``clock`` the
        time its driver sets before each step (docs/architecture.md, "Sealed ports"). The
        driver starts :attr:`activities` and carries out :attr:`effects`."""
        self.clock = clock
        self.effects = Effects()
        self.active = None  # the activity the driver is stepping (set by the driver)
        self.params = params
        self.id = params.uuv_id
        self.body = body
        self.modem = modem
        self.telemetry = telemetry
        self.epoch = 0
        self.root = params.root
        self.p0_db = params.p0_db
        self.faulty: frozenset[int] = frozenset()  # left out of this epoch's tree
        self.book = WaypointBook()  # static faulty UUVs as waypoints (4.3.2)
        self.p0_of: dict[int, float] = {}  # last emission power each UUV's messages carried
        self.steering = Steering(params.sensor_offsets, params.beta, params.s_max_m_s)
        self.autopilot_law = AutopilotLaw.from_offsets(  # the same law, run by the body
            params.sensor_offsets, params.beta, params.s_max_m_s, params.backtrack_memory
        )
        self.bfs_broadcasts = 0
        self.encounter_requests = 0  # requests sent (one per try of a handshake)
        self.encounters = 0  # confirmed encounters of mine (as the mover)
        self.alive = True
        self.loss = LossMeter()  # what my own exchanges showed of the channel's losses
        #: my own draws (reply slots, jitter): the run's seed and my id, nothing shared
        self.rng = random.Random(params.seed * 1_000_003 + params.uuv_id)
        self.members = Membership(
            params.uuv_id,
            suspicion_timeout_s=params.suspicion_timeout_s,
            indirect_probes=params.indirect_probes,
            # a probe period holds a probe's round trips: on a slow modem it is longer
            probe_interval_s=max(params.ping_interval_s, 2 * params.ack_timeout_s),
            ack_timeout_s=params.ack_timeout_s,
            fleet_size=len(params.fleet),
            per_period=params.probes_per_period,
            refute_first=params.refute_first,
        )
        self.last_stop: Stop | None = None  # my epoch's stop flood, as I forwarded it
        self.stop_hops = 0  # forwards the stop of this epoch had made when it reached me
        self.prev_hops: float = INF  # my hop count in the previous tree
        self.stop_wait: set[int] = set()  # neighbours not yet heard forwarding my stop
        self._anti_entropy: set[tuple[int, int]] = set()  # (UUV, epoch) my stop was resent
        #: fault detection (robot/detector.py) and Algorithm 2's moves (robot/journey.py)
        self.detector = Detector(self)
        self.travel = Journey(self, self.detector)
        self._reset_tree()
        self.journey = self._journey()
        #: the activities the driver starts (each a generator of requests)
        self.activities = [self._receive(), self.journey]
        if params.detect_faults:
            self.activities.append(self.detector.membership_loop())

    def _reset_tree(self) -> None:
        """Forget the tree of the previous epoch (Algorithm 1 starts over)."""
        self.tree = TreeState(self.id, self.is_root)  # Algorithm 1 (robot/tree.py)
        self.buffer: list[Message] = []  # messages that arrived during discovery
        self.started = Signal(self.effects)
        self.start_heard: set[int] = set()  # UUVs heard forwarding this epoch's start
        self.encountered: set[int] = set()  # descendants that have encountered me
        self._released = Signal(self.effects)
        self.travel.new_tree()  # no encounter request pending, nobody watched
        self.detector.outside = None  # not in the tree: whom I heard then
        self.book.new_epoch(self.members.claim)
        self.reported_faulty: frozenset[int] = frozenset()  # descendants probes confirmed
        self.report_version = 0  # my subtree reports this epoch (acknowledgements name one)
        self.report_acked = False  # my parent acknowledged my last report

    @property
    def is_root(self) -> bool:
        return self.id == self.root

    @property
    def waypoints(self) -> frozenset[int]:
        """The static faulty UUVs I believe in (4.3.2: my book, against my membership)."""
        return self.book.current(self.members.claim)

    def _is_waypoint(self, member: int) -> bool:
        return self.book.holds(member, self.members.claim)

    def _wp_claims(self, members) -> frozenset[tuple[int, int]]:
        return self.book.claims(members, self.members.claim)

    @property
    def gone(self) -> frozenset[int]:
        """UUVs no tree of mine waits for: left out of this epoch, confirmed faulty by my
        membership, or static faulty waypoints (4.3.2)."""
        return self.faulty | self.members.faulty() | self.waypoints

    @property
    def wait_list(self) -> frozenset[int]:
        """Descendants that must encounter me before I move (waypoints excluded, 4.3.2;
        members confirmed faulty since the tree was built too)."""
        return self.tree.descendants - self.waypoints - self.faulty - self.members.faulty()

    def p_e_for(self, emitter: int) -> float:
        """Encounter threshold for an emitter at its current power (section 4.3)."""
        return self.params.p_e_db + self.p0_of.get(emitter, self.params.p0_db) - self.params.p0_db

    def _msg(self, cls, to: int | None = None, **fields) -> Message:
        if self.params.detect_faults:  # membership news rides on every message (Lifeguard)
            fields["gossip"] = self.members.piggyback()
        return cls(sender=self.id, epoch=self.epoch, p0_db=self.p0_db, to=to, **fields)

    def _send(self, cls, to: int | None = None, **fields) -> None:
        if self.alive:
            self.modem.send(self._msg(cls, to, **fields))

    # ------------------------------------------------------------ activities
    def _receive(self):
        """The receiver: handle every message in arrival order."""
        travel, detector = self.travel, self.detector
        handlers = {
            HopCount: self._on_hop_count,
            ParentAck: self._on_parent_ack,
            SubtreeReport: self._on_subtree_report,
            ReportAck: self._on_report_ack,
            Start: self._on_start,
            Stop: self._on_stop,
            EncounterRequest: travel.on_encounter_request,
            EncounterReply: travel.on_encounter_reply,
            Ping: detector.on_ping,
            PingAck: detector.on_ping_ack,
            PingReq: detector.on_ping_req,
            Announce: detector.on_announce,
        }
        merge_claims = detector.merge_claims
        membership = (Ping, PingAck, PingReq, Announce, Stop)  # not tied to one tree
        while True:
            msg = yield RECEIVE
            if not self.alive:
                continue
            self.p0_of[msg.sender] = msg.p0_db
            if self.stop_wait and msg.epoch >= self.epoch:
                self.stop_wait.discard(msg.sender)  # it has my stop (or a later one)
            if self.params.detect_faults:
                self.members.message_from(msg.sender, self.clock.now)  # evidence: alive
                if msg.gossip and merge_claims(msg.gossip, msg.sender):
                    self._check_complete()  # a confirmation that is news to me
            if msg.epoch < self.epoch and not isinstance(msg, membership):
                self._resend_stop(msg.sender)
                continue  # a message of an abandoned tree
            handlers[type(msg)](msg)

    def _journey(self):
        """The journey: discovery, tree, wait for descendants, visit the path; each epoch
        afresh (a stop flood interrupts it)."""
        while True:
            try:
                epoch = self.epoch
                yield from self._one_epoch()
                if self.epoch == epoch:
                    yield Signal(self.effects)  # done: stand still until a rebuild interrupts
            except Interrupted:
                self.body.halt()
                if not self.alive:
                    return

    def _one_epoch(self):
        yield from self._discover()
        p, tree = self.params, self.tree
        if p.detect_faults and not self.is_root:
            if not tree.heard and self.epoch == 0:
                self.detector.outside = frozenset()  # hidden at the start? listen while I wait
                self.detector.nudge()
            epoch = self.epoch
            delay = isolation_delay(
                bool(tree.heard), self.prev_hops, self.stop_hops, len(p.fleet),
                p.rebuild_hop_s, rebuilding=self.epoch > 0,
            )  # fmt: skip
            delay += self._jitter(len(tree.heard) + 1)  # the UUVs left out time out together
            self.effects.after(delay, lambda: self.detector.check_isolated(epoch))
        yield self.started
        if not self.wait_list <= self.encountered:
            yield self._released
        if self.is_root:
            self.telemetry.emit("rendezvous", self.id, epoch=self.epoch)
            return
        yield from self.travel.walk()  # every ancestor on my path (Algorithm 2)

    # ------------------------------------------------------------ Algorithm 1
    def _discover(self):
        """Stand still and average ``neighbour_samples`` samples of every emitter heard."""
        self.body.halt()
        samples = self.params.neighbour_samples
        sums: dict[int, float] = {}
        counts: dict[int, int] = {}
        for _ in range(samples):
            yield self.body.sense(None)
            for emitter, values in self.body.latest.items():
                sums[emitter] = sums.get(emitter, 0.0) + float(values.mean())
                counts[emitter] = counts.get(emitter, 0) + 1
        gone = self.faulty | self.members.faulty()
        self.tree.discover(sums, counts, samples, self.params.p_thres_db, gone)
        self.tree.discovered = True
        self.members.expect(self.tree.heard)  # (a rebuild forgot the readings of the old tree)
        if self.is_root:
            self._broadcast_hops()
        for msg in self.buffer:
            self._on_hop_count(msg)
        self.buffer.clear()
        self._check_complete()

    def _slot(self, msg: HopCount, asked: frozenset[int]) -> float:
        """My reply slot's start, in seconds, among the UUVs ``asked`` to answer ``msg``
        (protocol.reply_slots; 0 with an infinite bit rate): my place in a random order
        of them that every one of them draws alike from the message (its sender, epoch,
        hop count and the asked set), so no two answers to one hop count overlap."""
        p = self.params
        if not p.reply_slots or p.slot_s <= 0.0 or len(asked) <= 1 or self.id not in asked:
            return 0.0
        salt = (msg.sender, msg.epoch, msg.hops, len(asked))
        order = sorted(asked, key=lambda u: hash((*salt, u)))
        return order.index(self.id) * p.slot_s

    def _jitter(self, k: int) -> float:
        """A random wait before a broadcast that ``k`` neighbours may make at the same
        instant (a re-broadcast after a new parent, a forwarded flood, an isolation
        timer): uniform over ``k`` long packets (0 with an infinite bit rate)."""
        p = self.params
        if not p.reply_slots or p.packet_s <= 0.0:
            return 0.0
        return self.rng.uniform(0.0, max(1, k) * p.packet_s)

    def _later(self, delay: float, fn) -> None:
        """``fn()`` now, or after ``delay`` if this epoch is still mine then."""
        if delay <= 0.0:
            fn()
            return
        epoch = self.epoch
        self.effects.after(delay, lambda: fn() if epoch == self.epoch and self.alive else None)

    def _broadcast_hops(self, retry: bool = False, delay: float = 0.0) -> None:
        """Algorithm 1 lines 4 and 9: tell the neighbours my hop count and path (a retry
        names the neighbours it asks again). Every neighbour answers in a random reply
        slot, so my wait for the answers spans the slots."""
        tree, p = self.tree, self.params
        if not retry:
            self.bfs_broadcasts += 1
            tree.broadcast(p.max_retries)
        version, epoch = tree.broadcasts, self.epoch
        ask = frozenset(tree.pending) if retry and p.ask_again else frozenset()
        k = len(ask) if ask else len(tree.heard)

        def send() -> None:
            if version != self.tree.broadcasts:
                return  # a newer broadcast (a better parent) went out instead
            self._send(HopCount, hops=int(tree.hops), path=tree.path,
                       heard=frozenset(tree.heard), root=self.root, ask=ask)  # fmt: skip
            if tree.pending:
                wait = p.ack_timeout_s + k * p.slot_s
                if p.ask_again:  # asked again and again: back off, up to 8 waits
                    wait *= min(8, 2 ** max(0, tree.tries - 1 - p.max_retries))
                self.effects.after(wait, lambda: self._retry_hops(version, epoch))

        self._later(delay, send)

    def _retry_hops(self, version: int, epoch: int) -> None:
        """Neighbours that did not answer: ask again (protocol.ask_again: until they do,
        or fault detection holds them faulty), else give up on them after the retries."""
        tree = self.tree
        if version != tree.broadcasts or epoch != self.epoch or not tree.pending:
            return
        self.loss.exchange(False, len(tree.pending))  # an answer lost (or a broken UUV)
        if tree.retry():
            if tree.silent():
                for n in sorted(tree.pending):
                    self._resend_stop(n)  # it may have missed the stop of this rebuild
                self.detector.nudge()  # silent after every retry: worth a probe
            self._broadcast_hops(retry=True)
        else:
            self._check_complete()

    def _on_hop_count(self, msg: HopCount) -> None:
        if msg.epoch > self.epoch:
            return  # a rebuild not yet known to me: its stop flood will reach me
        if msg.epoch == self.epoch and msg.root != self.root and self._two_roots(msg.root):
            return
        if not self.tree.discovered:
            self.buffer.append(msg)
            return
        n = msg.sender
        offer, old = self.tree.offer(n, msg.hops, msg.path, msg.heard)
        if offer is Offer.IGNORE:
            return  # a stranger, or my child's own flood (its acknowledgement answered)
        # every UUV the sender heard answers: each in its own random slot (a repeat asks
        # only the UUVs whose answer it missed)
        asked = msg.ask or msg.heard
        slot = self._slot(msg, asked)
        if msg.ask and self.id not in msg.ask:
            slot = -1.0  # a repeat for others: my answer arrived
        if offer is Offer.DECLINE_STRANGER:
            if slot >= 0:  # n heard me: it waits for my answer
                self._answer(n, False, False, slot)
            return
        if offer is Offer.ADOPT:  # eq 9 improves: n becomes my parent
            if old is not None:
                self._answer(old, False, True, 0.0)  # leave the old parent
            self._answer(n, True, True, max(0.0, slot))
            self._broadcast_hops(delay=self._jitter(len(self.tree.heard)))
        elif slot >= 0:  # my parent's repeated flood (confirm again), or no better path
            self._answer(n, offer is Offer.CONFIRM, True, slot)
        self._check_complete()

    def _answer(self, to: int, accept: bool, mutual: bool, delay: float) -> None:
        """My answer to ``to``'s hop count, in my reply slot."""
        self._later(delay, lambda: self._send(ParentAck, to=to, accept=accept, mutual=mutual))

    def _two_roots(self, other: int) -> bool:
        """A hop count of my epoch from another root's tree: concurrent stops (two UUVs
        that detected the same fault each proposed itself) whose floods never merged.
        Merge them as the stop merge does: the lower root, under a new epoch (model §8)."""
        if not self.alive:
            return False
        self.initiate_stop("two roots", root=min(self.root, other))
        return True

    def _on_parent_ack(self, msg: ParentAck) -> None:
        if msg.to == self.id:
            if msg.sender in self.tree.pending:
                self.loss.exchange(True)
            self.tree.acked(msg.sender, msg.accept, msg.mutual)
            self._check_complete()

    def _on_subtree_report(self, msg: SubtreeReport) -> None:
        if msg.to == self.id:
            if self.params.acknowledge:  # (a repeat too: my acknowledgement was lost)
                self._send(ReportAck, to=msg.sender, version=msg.version)
            self.tree.reported(msg.sender, msg.descendants, msg.edges, msg.reach)
            self._learn_waypoints(msg.waypoints)  # a static faulty descendant (4.3.2)
            self._check_complete()

    def _on_report_ack(self, msg: ReportAck) -> None:
        if msg.to == self.id and msg.version == self.report_version:
            if not self.report_acked:
                self.loss.exchange(True)
            self.report_acked = True

    def _check_complete(self) -> None:
        """Convergecast: report my subtree once every neighbour answered and every child
        reported; the root then knows the tree is complete and floods start."""
        gone = self.gone
        self.tree.drop_gone(gone)
        if not self.alive or self.tree.convergecast(self.tree.discovered) is None:
            return  # (a crashed UUV's pending timers change nothing)
        descendants = self.tree.descendants
        if self.is_root:
            if self.params.ask_again and self.tree.missing(gone):
                return  # a UUV of the tree is in no report yet: the tree I know is partial
            if not self.tree.complete:
                self.tree.complete = True
                members = descendants | {self.id}
                self.telemetry.emit(
                    "tree_built", self.id, epoch=self.epoch, root=self.id, size=len(members),
                    spanning=members >= set(self.params.fleet) - self.faulty,
                )  # fmt: skip
                self._start()
        elif self.tree.report_due():
            self._send_report()
        self._maybe_release()

    def _report(self) -> None:
        tree, p = self.tree, self.params
        reach = tree.reach() if p.ask_again else frozenset()
        self._send(SubtreeReport, to=tree.parent, descendants=tree.descendants,
                   waypoints=self._wp_claims(self.book.named), edges=tree.edges(),
                   reach=reach, version=self.report_version)  # fmt: skip

    def _send_report(self, retries_left: int | None = None) -> None:
        """Subtree report to the parent. Acknowledged (protocol.acknowledge): repeated,
        backing off, until the parent's acknowledgement of this version arrives or the
        start flood shows the root has the tree. Else, on an unreliable channel
        (protocol.repeat_reports), repeated every ack_timeout until the start."""
        p = self.params
        if p.acknowledge:
            self.report_version += 1
            self.report_acked = False
            self._report()
            self._await_report_ack(self.report_version, 1)
            return
        self._report()
        left = self.params.max_retries if retries_left is None else retries_left
        if self.params.unreliable_channel and left > 0:
            epoch, parent = self.epoch, self.tree.parent

            def again(epoch=epoch, parent=parent, left=left):
                same = epoch == self.epoch and parent == self.tree.parent
                if same and not self.started.triggered:
                    self._send_report(left - 1)

            self.effects.after(self.params.ack_timeout_s, again)

    def _await_report_ack(self, version: int, tries: int) -> None:
        epoch, parent = self.epoch, self.tree.parent
        wait = self.params.ack_timeout_s * min(8, 2 ** max(0, tries - 1))

        def again() -> None:
            same = epoch == self.epoch and parent == self.tree.parent and self.alive
            if not same or version != self.report_version or self.report_acked:
                return
            if self.started.triggered:
                return  # the root had the whole tree: my report arrived
            self.loss.exchange(False)
            self._report()
            self._await_report_ack(version, tries + 1)

        self.effects.after(wait, again)

    # ------------------------------------------------------------ waypoints (4.3.2)
    def _learn_waypoints(self, claims, notify: bool = True) -> None:
        """Waypoint claims a message carried, into my book; one naming me is refuted at
        once (a higher incarnation, announced)."""
        if not self.params.detect_faults:
            return
        about_me, new = self.book.learn(claims, self.id, self.members.claim)
        for inc in about_me:
            c = self.members.apply(Update(self.id, inc, Status.FAULTY), self.clock.now)
            if c is not None:
                self.telemetry.emit("refuted", self.id, incarnation=c.incarnation)
                self.detector.announce((c,))
        if new and notify:
            self._add_waypoints(new)

    def _add_waypoints(self, waypoints: frozenset[int]) -> None:
        """Static faulty UUVs in my subtree: not waited for, and my ancestors told, so
        that no one above waits for a UUV that cannot move (4.3.2)."""
        if not self.book.meet(waypoints, self.members.claim):
            return
        if self.tree.parent is not None and self.started.triggered and not self._released.triggered:
            self._report()
        self._maybe_release()

    # ------------------------------------------------------------ Algorithm 2
    def _start(self) -> None:
        if not self.started.triggered:
            self.started.succeed()
            # my neighbours in the tree forward it when I do: after a random wait
            wait = 0.0 if self.is_root else self._jitter(len(self.tree.heard))
            self._later(wait, lambda: self._send(Start))
            if self.params.acknowledge and self.tree.children:
                self._await_start_forwards(self.epoch, 1)
            if self.params.unreliable_channel:  # no acks for a flood: repeat it
                epoch = self.epoch
                for k in range(1, self.params.max_retries + 1):
                    self.effects.after(
                        k * self.params.ack_timeout_s,
                        lambda epoch=epoch: self._send(Start) if epoch == self.epoch else None,
                    )
            if self.is_root:
                self.telemetry.emit("start", self.id, epoch=self.epoch)

    def _on_start(self, msg: Start) -> None:
        mine = msg.epoch == self.epoch and self.tree.discovered and self.tree.hops < INF
        if not mine:
            return
        again = msg.sender in self.start_heard  # a repeat: its sender missed my forward
        self.start_heard.add(msg.sender)  # (a child forwarding it: my start arrived)
        if not self.is_root and not self.started.triggered:
            self._start()
        elif again and self.params.acknowledge and msg.sender == self.tree.parent:
            self._send(Start)  # my parent repeats it: my forward was lost, again

    def _await_start_forwards(self, epoch: int, tries: int) -> None:
        """The start flood, acknowledged by its forwards (protocol.acknowledge): every child
        forwards it, which I hear; a child I did not hear gets it again, backing off."""
        wait = self.params.ack_timeout_s * min(8, 2 ** (tries - 1))

        def again() -> None:
            if epoch != self.epoch or not self.alive:
                return
            missing = self.tree.children - self.start_heard - self.gone - self.encountered
            if not missing:
                return
            self.loss.exchange(False, len(missing))
            self._send(Start)
            self._await_start_forwards(epoch, tries + 1)

        self.effects.after(wait, again)

    def _maybe_release(self) -> None:
        ready = self.started.triggered and self.wait_list <= self.encountered
        if ready and not self._released.triggered:
            self._released.succeed()

    # ------------------------------------------------------------ stop floods (4.3)
    def _held(self) -> Knowledge:
        """What I hold for the next tree, as a stop carries it."""
        claims = self._wp_claims(self.book.named)
        return Knowledge(self.members.table_rows(), claims, self.p0_db, self.root)

    def initiate_stop(
        self,
        reason: str,
        faulty: frozenset[int] = frozenset(),
        root: int | None = None,
        power_db: float | None = None,
    ) -> None:
        """Flood a stop and rebuild the tree (section 4.3): a new epoch begins here."""
        for f in sorted(faulty):
            self.members.confirm(f, self.clock.now)
        stop = new_stop(self.id, self.epoch, self.p0_db, self._held(), reason, root, power_db,
                        nominal=self.params.root)  # fmt: skip
        self.telemetry.emit("stop", self.id, epoch=stop.epoch, reason=reason)
        self._adopt(stop)

    def _on_stop(self, msg: Stop) -> None:
        """A stop flood: merge its claims into my membership and my waypoint book (one
        naming me faulty is refuted, which takes me back), then adopt it, merge it under
        a new epoch, answer a sender that is behind, or drop it (``epochs.on_stop``)."""
        before = self._held()
        self.detector.merge_claims(msg.members)
        self._learn_waypoints(msg.waypoints)
        claims = self._wp_claims(self.book.named)
        after = merge(self.members.table_rows(), claims, before, Knowledge.of(msg), self.id,
                      self.params.root)  # fmt: skip
        decision = on_stop(self.epoch, before, after, msg)
        if decision.action is Action.RESEND:
            self._resend_stop(msg.sender)  # its sender is behind: it gets mine
        elif decision.action is Action.REVIVE:
            self.faulty = self.faulty & decision.stop.faulty  # (taken back as it came)
        elif decision.action is not Action.IGNORE:
            if decision.action is Action.MERGE:
                self.telemetry.emit("stop", self.id, epoch=decision.stop.epoch, reason="merge")
            self._adopt(decision.stop)

    def _take_back(self, member: int) -> None:
        """``member`` refuted the fault that left it out of my epoch's tree (its alive
        claim reached me, by any message): it is no longer left out, and no new epoch
        starts for it. If my epoch's stop named it, I flood that stop again with its
        alive claim in place of the fault (same epoch: nobody rebuilds), so that the
        refutation travels as far as the stop did (``epochs.on_stop``: REVIVE)."""
        self.faulty = self.faulty - {member}
        stop = self.last_stop
        claim = self.members.claim(member)
        if stop is None or stop.epoch != self.epoch or member not in stop.faulty or not claim:
            return
        rows = tuple(sorted(r if r[0] != member else claim.row() for r in stop.members))
        self.last_stop = replace(stop, members=rows)
        if self.alive:
            self.modem.send(self.last_stop)

    def _resend_stop(self, to: int) -> None:
        """Anti-entropy: a UUV still in an older epoch (it missed a stop flood while
        occluded) gets my current stop, once per epoch."""
        if self.last_stop is None or (to, self.epoch) in self._anti_entropy or not self.alive:
            return
        self._anti_entropy.add((to, self.epoch))
        self.modem.send(replace(self.last_stop, sender=self.id, p0_db=self.p0_db, to=to))

    def _adopt(self, stop: Stop) -> None:
        """Join the new epoch (``epochs.adopt``): forward the stop, halt, and restart
        Algorithm 1."""
        a = adopt(stop, self.id, self.tree.hops, self.prev_hops)
        neighbours = set(self.tree.heard) - a.faulty - {self.id}  # they should forward it
        self.prev_hops, self.epoch, self.root = a.prev_hops, a.epoch, a.root
        self.faulty, self.stop_hops = a.faulty, a.stop_hops
        self.detector.merge_claims(stop.members)
        self._learn_waypoints(stop.waypoints, notify=False)  # naming me (wrongly): refuted
        if a.power_db != self.p0_db:
            self.p0_db = a.power_db
            self.body.set_power(a.power_db)
        self.last_stop = a.forward
        if self.alive:  # forward the flood as my own message (after a random wait: my
            # neighbours got it when I did, and forward it too)
            fwd = a.forward
            self._later(self._jitter(len(neighbours)), lambda: self.modem.send(fwd))
            if self.params.acknowledge and neighbours:
                self.stop_wait = neighbours
                self._await_stop_forwards(self.epoch, 1)
        self.body.halt()
        self.body.target = None
        self.members.forget_probes()
        self.travel.carry = None
        self._reset_tree()
        self.detector.nudge()
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "rebuild")

    def _await_stop_forwards(self, epoch: int, tries: int) -> None:
        """The stop flood, acknowledged by its forwards (protocol.acknowledge): each UUV I
        heard at my last discovery forwards it (or sends anything of this epoch or a
        later one), which I hear; while one is silent I send it again, backing off, up
        to ``max_retries`` times (a broken one never answers; one that missed every
        repeat gets the stop when it next speaks, from anyone: anti-entropy)."""
        p = self.params
        wait = (p.ack_timeout_s + len(self.stop_wait) * p.packet_s) * 2 ** (tries - 1)

        def again() -> None:
            if epoch != self.epoch or not self.alive or self.last_stop is None:
                return
            self.stop_wait -= self.members.faulty()
            if not self.stop_wait:
                return
            self.loss.exchange(False, len(self.stop_wait))
            self.modem.send(replace(self.last_stop, p0_db=self.p0_db))
            if tries < p.max_retries:
                self._await_stop_forwards(epoch, tries + 1)

        self.effects.after(wait, again)

    def crash(self) -> None:
        """Hardware failure: the software halts (no motion, no messages, no replies)."""
        self.alive = False
        self.body.halt()
        self.body.target = None
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "crash")
