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
        self.members = Membership(
            params.uuv_id,
            suspicion_timeout_s=params.suspicion_timeout_s,
            indirect_probes=params.indirect_probes,
            probe_interval_s=params.ping_interval_s,
            ack_timeout_s=params.ack_timeout_s,
            fleet_size=len(params.fleet),
            per_period=params.probes_per_period,
        )
        self.last_stop: Stop | None = None  # my epoch's stop flood, as I forwarded it
        self.stop_hops = 0  # forwards the stop of this epoch had made when it reached me
        self.prev_hops: float = INF  # my hop count in the previous tree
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
        self.encountered: set[int] = set()  # descendants that have encountered me
        self._released = Signal(self.effects)
        self.travel.new_tree()  # no encounter request pending, nobody watched
        self.detector.outside = None  # not in the tree: whom I heard then
        self.book.new_epoch(self.members.claim)
        self.reported_faulty: frozenset[int] = frozenset()  # descendants probes confirmed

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

    def _broadcast_hops(self, retry: bool = False) -> None:
        """Algorithm 1 lines 4 and 9: tell the neighbours my hop count and path."""
        tree = self.tree
        if not retry:
            self.bfs_broadcasts += 1
            tree.broadcast(self.params.max_retries)
        self._send(HopCount, hops=int(tree.hops), path=tree.path, heard=frozenset(tree.heard),
                   root=self.root)  # fmt: skip
        if tree.pending:
            version, epoch = tree.broadcasts, self.epoch
            self.effects.after(self.params.ack_timeout_s, lambda: self._retry_hops(version, epoch))

    def _retry_hops(self, version: int, epoch: int) -> None:
        """Neighbours that did not answer: ask again, then give up on them."""
        if version != self.tree.broadcasts or epoch != self.epoch or not self.tree.pending:
            return
        if self.tree.retry():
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
        if offer is Offer.DECLINE_STRANGER:
            self._send(ParentAck, to=n, accept=False)  # n heard me: it waits for my answer
            return
        if offer is Offer.ADOPT:  # eq 9 improves: n becomes my parent
            if old is not None:
                self._send(ParentAck, to=old, accept=False)  # leave the old parent
            self._send(ParentAck, to=n, accept=True)
            self._broadcast_hops()
        else:  # my parent's repeated flood (confirm again), or a path no better than mine
            self._send(ParentAck, to=n, accept=offer is Offer.CONFIRM)
        self._check_complete()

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
            self.tree.acked(msg.sender, msg.accept)
            self._check_complete()

    def _on_subtree_report(self, msg: SubtreeReport) -> None:
        if msg.to == self.id:
            self.tree.reported(msg.sender, msg.descendants, msg.edges)
            self._learn_waypoints(msg.waypoints)  # a static faulty descendant (4.3.2)
            self._check_complete()

    def _check_complete(self) -> None:
        """Convergecast: report my subtree once every neighbour answered and every child
        reported; the root then knows the tree is complete and floods start."""
        self.tree.drop_gone(self.faulty | self.members.faulty() | self.waypoints)
        if not self.alive or self.tree.convergecast(self.tree.discovered) is None:
            return  # (a crashed UUV's pending timers change nothing)
        descendants = self.tree.descendants
        if self.is_root:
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
        tree = self.tree
        self._send(SubtreeReport, to=tree.parent, descendants=tree.descendants,
                   waypoints=self._wp_claims(self.book.named), edges=tree.edges())  # fmt: skip

    def _send_report(self, retries_left: int | None = None) -> None:
        """Subtree report to the parent; on an unreliable channel, repeated every
        ack_timeout until the start flood shows the root has the tree."""
        self._report()
        left = self.params.max_retries if retries_left is None else retries_left
        if self.params.unreliable_channel and left > 0:
            epoch, parent = self.epoch, self.tree.parent

            def again(epoch=epoch, parent=parent, left=left):
                same = epoch == self.epoch and parent == self.tree.parent
                if same and not self.started.triggered:
                    self._send_report(left - 1)

            self.effects.after(self.params.ack_timeout_s, again)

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
            self._send(Start)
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
        if mine and not self.is_root and not self.started.triggered:
            self._start()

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
        self.prev_hops, self.epoch, self.root = a.prev_hops, a.epoch, a.root
        self.faulty, self.stop_hops = a.faulty, a.stop_hops
        self.detector.merge_claims(stop.members)
        self._learn_waypoints(stop.waypoints, notify=False)  # naming me (wrongly): refuted
        if a.power_db != self.p0_db:
            self.p0_db = a.power_db
            self.body.set_power(a.power_db)
        self.last_stop = a.forward
        if self.alive:  # forward the flood as my own message
            self.modem.send(a.forward)
        self.body.halt()
        self.body.target = None
        self.members.forget_probes()
        self.travel.carry = None
        self._reset_tree()
        self.detector.nudge()
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "rebuild")

    def crash(self) -> None:
        """Hardware failure: the software halts (no motion, no messages, no replies)."""
        self.alive = False
        self.body.halt()
        self.body.target = None
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "crash")
