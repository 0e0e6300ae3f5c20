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
(stop floods, merges, adoption). The agent feeds them, sends what they decide, and asks
its driver for timers, activities and interrupts through its :class:`Effects`.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from uuvnet.acoustics.modem import Modem
from uuvnet.robot.autopilot import AutopilotLaw
from uuvnet.robot.epochs import Action, Knowledge, adopt, merge, new_stop, on_stop, raised_power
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
from uuvnet.robot.requests import RECEIVE, Clock, Effects, FirstOf, Interrupted, Signal, Sleep
from uuvnet.robot.steering import Backtrack, Steering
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
        self._carry = None  # next target's readings from the tick that confirmed the last
        self._idle: Signal | None = None  # the membership loop sleeps on it, idle
        self._reset_tree()
        self.journey = self._journey()
        #: the activities the driver starts (each a generator of requests)
        self.activities = [self._receive(), self.journey]
        if params.detect_faults:
            self.activities.append(self._membership_loop())

    def _reset_tree(self) -> None:
        """Forget the tree of the previous epoch (Algorithm 1 starts over)."""
        self.tree = TreeState(self.id, self.is_root)  # Algorithm 1 (robot/tree.py)
        self.buffer: list[Message] = []  # messages that arrived during discovery
        self.started = Signal(self.effects)
        self.encountered: set[int] = set()  # descendants that have encountered me
        self._released = Signal(self.effects)
        self._encounter_reply: Signal | None = None
        self._watching: set[int] = set()  # movers whose encounter I am confirming
        self._outside: frozenset[int] | None = None  # not in the tree: whom I heard then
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
        handlers = {
            HopCount: self._on_hop_count,
            ParentAck: self._on_parent_ack,
            SubtreeReport: self._on_subtree_report,
            Start: self._on_start,
            Stop: self._on_stop,
            EncounterRequest: self._on_encounter_request,
            EncounterReply: self._on_encounter_reply,
            Ping: self._on_ping,
            PingAck: self._on_ping_ack,
            PingReq: self._on_ping_req,
            Announce: self._on_announce,
        }
        membership = (Ping, PingAck, PingReq, Announce, Stop)  # not tied to one tree
        while True:
            msg = yield RECEIVE
            if not self.alive:
                continue
            self.p0_of[msg.sender] = msg.p0_db
            if self.params.detect_faults:
                self.members.message_from(msg.sender, self.clock.now)  # evidence: alive
                if msg.gossip and self._merge_claims(msg.gossip, msg.sender):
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
                self._outside = frozenset()  # hidden at the start? listen while I wait
                self._nudge()
            epoch = self.epoch
            delay = isolation_delay(
                bool(tree.heard), self.prev_hops, self.stop_hops, len(p.fleet),
                p.rebuild_hop_s, rebuilding=self.epoch > 0,
            )  # fmt: skip
            self.effects.after(delay, lambda: self._check_isolated(epoch))
        yield self.started
        if not self.wait_list <= self.encountered:
            yield self._released
        if self.is_root:
            self.telemetry.emit("rendezvous", self.id, epoch=self.epoch)
            return
        epoch = self.epoch
        path = self.tree.path
        for k, target in enumerate(path):
            after = path[k + 1] if k + 1 < len(path) else None
            yield from self._visit(target, after)
            if self.epoch != epoch:
                return  # I flooded a stop myself: start over
        self.body.target = None
        self.telemetry.emit("arrived", self.id, root=self.root, epoch=self.epoch)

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
                self._announce((c,))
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

    def _visit(self, target: int, after: int | None = None):
        """Follow the gradient of ``target``'s signal until a confirmed encounter (4.4).

        One exchange per encounter: when the mover measures ``P > P_e`` it sends one
        request and keeps applying the gradient law (eq 17 gives zero speed above
        ``P_e``); the target watches the mover and confirms as soon as its own reading
        exceeds ``P_e`` (the mutual test). While waiting the mover also senses the next
        ancestor ``after``, so it steers towards it as soon as the reply arrives.

        Lost target (model §4): when a target detected on this visit goes silent (behind
        an obstacle), retrace this visit's commanded moves in reverse until it is heard
        again. When it was never detected (a hand-over point in the shadow of an
        obstacle) or the moves are used up, search locally (``Steering.search_plan``).
        Silence is never proof of a fault: a target still silent is probed (docs/model.md
        §8) while the search goes on.
        """
        p = self.params
        self.body.target = target
        moves = Backtrack(p.backtrack_memory)
        wanted = (target,) if after is None else (target, after)
        contact = False  # the target's signal was detected on this visit
        unanswered = 0  # encounter requests in a row with no reply
        reply: Signal | None = None
        asked_at = 0.0
        carried, self._carry = self._carry, None
        while True:
            if carried is not None and target in carried:
                readings, carried = carried[target], None
            elif reply is None:
                readings, detected = yield from self._follow(target, moves)
                contact = contact or detected
            else:
                tick = self.body.sense(wanted)
                sensed = True
                if reply.triggered:
                    yield tick
                else:  # the reply, or the next sample, whichever comes first
                    first, _ = yield FirstOf(tick, reply)
                    sensed = first == 0
                if reply.triggered:
                    if reply.value:  # confirmed: my readings of `after` are one tick old
                        got = self.body.latest.get(after) if after is not None else None
                        self._carry = None if got is None else {after: got}
                        self.body.halt()  # the next visit commands from the carried reading
                        self.encounters += 1
                        self.telemetry.emit("encounter", self.id, target=target)
                        return
                    reply = None  # not yet confirmed: approach further, ask again
                    if not sensed:
                        continue
                if reply is not None and self.clock.now - asked_at >= p.encounter_timeout_s:
                    reply = None  # no reply at all
                    self._encounter_reply = None
                    unanswered += 1
                    if p.detect_faults and unanswered >= p.missed_acks:
                        if p.approach == "waypoint" and target != self.root:
                            # the evidence itself: heard above P_e, never answers (4.3.2)
                            self._fault_detected(target, "encounter", beacon=True)
                        else:
                            self._raise_suspicion(target, "encounter")
                readings = self.body.latest.get(target)
            if readings is None and self._is_waypoint(target):
                self.body.halt()  # a known static faulty UUV I cannot hear: go on (4.3.2)
                return
            if readings is None:
                back = moves.undo()
                if back is not None:
                    self.body.command(*back)
                    continue
                self.body.halt()
                if contact:
                    # back where it was last heard: silent for lost_signal_s, probe it
                    readings = yield from self._listen(target, p.lost_signal_s)
                    if readings is None:
                        if p.detect_faults:
                            self._raise_suspicion(target, "lost_signal", probe=True)
                        contact = False
                        continue
                else:
                    if p.detect_faults:  # never detected on this visit: probe it as I search
                        self._raise_suspicion(target, "lost_signal", probe=True)
                    readings = yield from self._search(target)
                    if readings is None:
                        continue
            contact = True
            st = self.steering.steer(readings, self.p_e_for(target))  # eqs 6, 10-17
            if st.above and self._is_waypoint(target):
                self.body.halt()  # a static faulty UUV: reached as a waypoint (4.3.2)
                # one request, no wait: a UUV wrongly named a waypoint still counts me
                self._request_encounter(target)
                self._encounter_reply = None
                self.book.meet((target,), self.members.claim)
                self.telemetry.emit("encounter", self.id, target=target, waypoint=True)
                return
            if st.above and reply is None:
                reply = self._request_encounter(target)
                asked_at = self.clock.now
            self.body.command(st.direction, st.speed)
            moves.record(st.direction, st.speed)

    def _follow(self, target: int, moves: Backtrack):
        """One step of Algorithm 2: follow ``target``'s gradient until its reading exceeds
        P_e or its signal is lost. Returns (the last readings or None, whether it was
        detected at all). The onboard autopilot (:mod:`uuvnet.robot.autopilot`, eqs
        10-17) runs the per-tick loop while this activity sleeps; its moves feed the
        backtrack."""
        wake = yield self.body.autopilot(target, self.p_e_for(target), self.autopilot_law)
        for direction, speed in wake.moves:
            moves.record(direction, speed)
        detected = wake.readings is not None
        if wake.reason == "lost":
            return None, detected
        return wake.readings, detected

    def _search(self, target: int):
        """The local search: out-and-back legs of growing length along the six body axes
        until the target is detected; its readings, or None after one full round."""
        for direction, speed, ticks in self.steering.search_plan:  # out, then back
            self.body.command(direction, speed)
            for _ in range(ticks):
                yield self.body.sense((target,))
                readings = self.body.latest.get(target)
                if readings is not None:
                    self.body.halt()
                    return readings
                if self._is_waypoint(target):
                    self.body.halt()
                    return None
        self.body.halt()
        return None

    def _request_encounter(self, target: int) -> Signal:
        """One request "I measure you above P_e"; the signal fires with the reply."""
        self._encounter_reply = reply = Signal(self.effects)
        self.encounter_requests += 1
        claims = self.members.rows_about(target) + self.members.own_rows(self.reported_faulty)
        self._send(EncounterRequest, to=target, waypoints=self._wp_claims(self.book.met),
                   claims=claims)  # fmt: skip
        return reply

    def _listen(self, target: int, seconds: float):
        """Stand still and sense ``target`` for ``seconds``; its readings or None."""
        for _ in range(max(1, round(seconds / self.params.dt_s))):
            yield self.body.sense((target,))
            readings = self.body.latest.get(target)
            if readings is not None:
                return readings
        return None

    def _on_encounter_request(self, msg: EncounterRequest) -> None:
        if msg.to != self.id:
            return
        mover = msg.sender
        self._merge_claims(msg.claims)
        self._learn_waypoints(msg.waypoints)
        self._tell_if_accused(mover)
        if mover not in self._watching:
            self._watching.add(mover)
            self.effects.spawn(self._watch_encounter(mover, self.epoch))

    def _watch_encounter(self, mover: int, epoch: int):
        """Measure the mover every tick until my reading exceeds P_e (then confirm at once)
        or most of an encounter timeout has passed (then say "not yet")."""
        p = self.params
        ok = False
        for _ in range(max(1, int(0.75 * p.encounter_timeout_s / p.dt_s))):
            yield self.body.sense((mover,))
            if not self.alive or epoch != self.epoch:
                break
            readings = self.body.latest.get(mover)
            if readings is not None and float(readings.mean()) > self.p_e_for(mover):
                ok = True
                break
        self._watching.discard(mover)
        if not self.alive or epoch != self.epoch:
            return
        claims = self._wp_claims(self.book.named)
        self._send(EncounterReply, to=mover, confirmed=ok, waypoints=claims,
                   incarnation=self.members.incarnation)  # fmt: skip
        if ok:
            self.encountered.add(mover)
            self._maybe_release()

    def _on_encounter_reply(self, msg: EncounterReply) -> None:
        if msg.to != self.id:
            return
        self.members.alive(msg.sender, msg.incarnation, self.clock.now)
        self._local_evidence(msg.sender)
        self._learn_waypoints(msg.waypoints)
        reply = self._encounter_reply
        if reply is not None and not reply.triggered:
            reply.succeed(msg.confirmed)

    # ------------------------------------------------------------ membership (SWIM)
    def _tell_if_accused(self, member: int) -> None:
        """A message from ``member`` itself: it is alive, whatever I was told. If I hold it
        faulty or a waypoint, tell it (a ping carrying the claim), so that it refutes."""
        if not self.params.detect_faults:
            return
        claim = None
        if self.members.status(member) == Status.FAULTY:
            claim = self.members.rows_about(member)
        elif self._is_waypoint(member):
            claim = ((member, self.book.named[member], int(Status.FAULTY)),)
        if claim:
            self._send(Ping, to=member, seq=0, claims=claim)

    def _merge_claims(self, claims, sender: int = -1) -> bool:
        """Merge claims a message carried (``Membership.receive``: ``sender``'s suspicion
        only counts as a confirmation); one against me is refuted at once, announced.
        True when another member is now held faulty (my wait list may have shrunk)."""
        faulty = False
        for c in self.members.receive(claims, sender, self.clock.now):
            if c.member == self.id:
                self.telemetry.emit("refuted", self.id, incarnation=c.incarnation)
                self._announce((c,))
            elif c.status == Status.FAULTY:
                faulty = True
        return faulty

    def _local_evidence(self, member: int) -> None:
        """A direct answer from ``member`` clears a suspicion I raised myself."""
        if self.members.answered(member, self.clock.now):
            self.telemetry.emit("suspicion_refuted", self.id, member=member)

    def _raise_suspicion(self, member: int, how: str, probe: bool = False) -> None:
        """Suspect ``member`` (a missing encounter reply, its beacon heard above P_e), or
        first probe it (a lost signal: silence alone is never proof)."""
        if self._is_waypoint(member) or member in self.faulty:
            return
        if probe:
            if self.members.can_probe(member):
                self._probe(member, self._helpers(member), reason=how)
            return
        if self.members.suspect(member, self.clock.now, reason=how, mute=True) is not None:
            self._nudge()
            self.telemetry.emit("suspected", self.id, member=member, how=how)

    def _helpers(self, member: int) -> list[int]:
        """Indirect probe paths to ``member``: for a descendant, down the tree (my child
        on its branch relays hop by hop: they stand and wait for it); then neighbours
        that heard it at their discovery, then the UUVs loudest in my last sample."""
        route = self.tree.route_child(member)
        down = [] if route is None or route == member else [route]
        skip = self.waypoints | self.faulty | {member}
        return self.members.helpers(down + self.tree.heard_by(member), exclude=skip)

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
        if not self.alive:
            return
        res = self.members.timed_out(seq, helpers, self.clock.now)
        if res is None:
            return  # acknowledged
        kind, value = res
        if kind == "indirect":
            claims = self.members.rows_about(member)
            for h in value:
                self._send(PingReq, to=h, seq=seq, target=member, claims=claims)
            self.effects.after(
                self.members.indirect_wait_s, lambda: self._probe_timeout(seq, member, helpers)
            )
        elif value is not None:
            self._nudge()
            how = self.members.reasons[member]
            self.telemetry.emit("suspected", self.id, member=member, how=how)

    def _on_ping(self, msg: Ping) -> None:
        if msg.to != self.id:
            return
        self._merge_claims(msg.claims)
        self._send(PingAck, to=msg.sender, seq=msg.seq, origin=msg.origin, subject=self.id,
                   incarnation=self.members.incarnation,
                   standing=not self._released.triggered)  # fmt: skip

    def _on_ping_req(self, msg: PingReq) -> None:
        """Probe ``target`` for the sender: directly, or (a descendant I did not hear at
        discovery) one hop further down the tree, remembering whom to answer."""
        if msg.to != self.id or msg.target == self.id:
            return
        down = self.tree.route_child(msg.target)
        if down is not None and down != msg.target and msg.target not in self.tree.heard:
            self.members.relay(msg.seq, msg.target, msg.sender)
            self._send(PingReq, to=down, seq=msg.seq, target=msg.target, claims=msg.claims)
            return
        self._send(Ping, to=msg.target, seq=msg.seq, origin=msg.sender, claims=msg.claims)

    def _on_ping_ack(self, msg: PingAck) -> None:
        if msg.to != self.id:
            return
        up = msg.origin if msg.origin >= 0 and msg.origin != self.id else None  # a helper's
        if up is None:
            up = self.members.relayed(msg.seq, msg.subject)  # a tree-routed probe's
        if up is not None:  # relay the answer of an indirect probe, one hop back
            self._send(PingAck, to=up, seq=msg.seq, subject=msg.subject,
                       incarnation=msg.incarnation, standing=msg.standing)  # fmt: skip
            return
        probe = self.members.outstanding(msg.seq)
        if probe is None or probe.member != msg.subject:
            self.members.alive(msg.subject, msg.incarnation, self.clock.now)
            return
        self._link_evidence(msg.subject, indirect=probe.indirect, standing=msg.standing)
        was_faulty = self.members.status(msg.subject) == Status.FAULTY
        self.members.acked(msg.seq, msg.incarnation, self.clock.now)
        self._local_evidence(msg.subject)
        if was_faulty and self.members.status(msg.subject) == Status.ALIVE:
            self._revived(msg.subject)
        elif msg.subject in self.members.cut and self.members.can_probe(msg.subject):
            # a link in question is checked again at once, while both still stand
            self._probe(msg.subject, self._helpers(msg.subject))

    def _revived(self, member: int) -> None:
        """A UUV confirmed faulty answered at a higher incarnation: it is healthy. If the
        tree I am in left it out (it is not below me, above me or my root: discarded, or
        in the other part of a split fleet), a stop and rebuild takes it back (model §8)."""
        self.members.revived(member)
        self.telemetry.emit("suspicion_refuted", self.id, member=member)
        mine = member == self.root or member in self.tree.descendants or member in self.tree.path
        if not mine and self.alive:
            self.initiate_stop(f"u{member} alive")

    def _link_evidence(self, member: int, indirect: bool, standing: bool) -> None:
        """A tree link cut while both ends are alive (Algorithm 2, lines 13-18; model §8):
        my standing child answers only through a helper, ``missed_acks`` probes in a
        row (three times that on a lossy channel, protocol.repeat_reports), while I stand
        too. Nobody is faulty: rebuild the tree from where the fleet is."""
        if not indirect or not standing or member not in self.tree.children:
            self.members.link_fine(member)
            return
        if not self.started.triggered or self._released.triggered:
            return
        need = self.params.missed_acks * (3 if self.params.unreliable_channel else 1)
        if self.members.link_doubted(member, need):
            self.telemetry.emit("link_lost", self.id, peer=member)
            self.initiate_stop(f"lost_link u{member}")

    def _announce(self, claims, waypoints: frozenset[int] = frozenset()) -> None:
        """Tell the UUVs around of a membership change (refutation, fault, waypoint)."""
        rows = tuple(u.row() for u in claims)
        self._send(Announce, claims=rows, waypoints=self._wp_claims(waypoints))

    def _on_announce(self, msg: Announce) -> None:
        self._merge_claims(msg.claims)
        self._learn_waypoints(msg.waypoints)

    def _membership_loop(self):
        """Every probe interval (stretched by Lifeguard's health multiplier): confirm the
        suspicions that timed out (woken at the earliest expiry too), and, while I stand
        and someone depends on a member, probe the members whose evidence is old. During
        the build: my children that accepted me and have not reported. While I wait for
        my descendants (Algorithm 2, line 8): a sample of every signal gives motion
        evidence and silences; whom I watch: ``TreeState.watched``."""
        p = self.params
        n = len(p.fleet)
        # staggered phases: probes of neighbours at the same instant would collide
        yield Sleep(p.ping_interval_s * (self.id % n) / n)
        tick = self.clock.now + self.members.interval_s
        while self.alive:
            if self._nothing_to_watch():
                self._idle = Signal(self.effects)
                yield self._idle  # until a rebuild, a suspicion or the outside wakes me
                self._idle = None
                tick = self.clock.now
            wake = tick
            expiry = self.members.next_expiry()
            if expiry is not None and expiry < wake:
                wake = expiry
            yield Sleep(max(0.0, wake - self.clock.now))
            if not self.alive:
                return
            yield from self._expire()
            if not self.alive:
                return
            if self.clock.now < tick - 1e-9:
                continue  # woken for an expiry only
            tick = self.clock.now + self.members.interval_s
            epoch = self.epoch
            if self._outside is not None:
                yield from self._listen_outside()
                continue
            if self._released.triggered or not self.tree.discovered:
                continue
            if not self.started.triggered:
                # building the tree: a child that accepted me but broke before its
                # report would hold the convergecast (and the whole fleet) for good
                unreported = self.tree.children - set(self.tree.reports)
                for m in self.members.next_probes(self.clock.now, unreported):
                    self._probe(m, self._helpers(m))
                continue
            pending = self.wait_list - self.encountered
            if not pending and not self.members.faulty():
                continue  # nobody to wait for, nobody to recheck: no sample needed
            yield self.body.sense(None)
            if self.epoch != epoch or not self.alive or self._released.triggered:
                continue
            means = _means(self.body.latest)
            self.members.observe(means, self.clock.now, p.p_thres_db)
            silenced = set(self.members.silent)  # fell silent, not heard nor answered since
            # loud: above P_thres (a detection near the floor may be noise, model §2, not
            # a UUV the modem can reach)
            loud = _above(means, p.p_thres_db)
            cut = self.members.cut
            need = self.tree.watched(pending, loud, silenced, cut, p.approach == "waypoint")
            for m in self.members.next_probes(self.clock.now, need, silenced, links=cut):
                k = self.tree.depth_if_quiet(m, loud)  # Lifeguard: k timeouts
                timeout = None if k is None else k * p.suspicion_timeout_s
                self._probe(m, self._helpers(m), timeout, loud=m in loud)
            self._recheck_faulty(loud)

    def _nothing_to_watch(self) -> bool:
        """Moving (released), or standing with nobody to wait for and nobody to recheck,
        no suspicion of mine running, not outside the tree: the loop has nothing to do
        until one of those changes (each change nudges it)."""
        if not self.started.triggered or self._outside is not None:
            return False
        if self.members.suspecting():
            return False
        if self._released.triggered:
            return True
        return not (self.wait_list - self.encountered) and not self.members.faulty()

    def _nudge(self) -> None:
        """Wake the idle membership loop (a rebuild began, a suspicion was raised, I am
        outside the tree)."""
        ev = self._idle
        if ev is not None and not ev.triggered:
            ev.succeed()

    def _expire(self):
        """Suspicions that timed out: confirm them, or probe afresh one detected again."""
        for m in self.members.expired(self.clock.now):
            yield self.body.sense((m,))  # is its beacon still on?
            if not self.alive:
                return
            # still within the modem's range (detected at all: a reading at the edge of
            # P_thres is a coin toss of the noise, its detection is not)
            detected = self.body.latest.get(m) is not None
            beacon = detected and m in self.members.mute  # loud, and answered nothing
            how = self.members.drop_suspicion(m)
            if detected and not beacon:
                # it failed out of my range and is detected now: probe it afresh
                self.members.reprobe(m, self.clock.now)
                self._probe(m, self._helpers(m), None, loud=True)
                continue
            if not beacon and self.params.approach == "waypoint" and self.tree.far_below(m):
                # no answer on any probe path, and out of my range below a faulty UUV:
                # confirmed faulty here (off my wait list, told to the UUVs above me
                # when I reach them); no rebuild (it cannot bring a static UUV nearer),
                # no waypoint (nobody met it); a message from it takes it back
                self.members.confirm(m, self.clock.now)
                self.reported_faulty = self.reported_faulty | {m}
                self.telemetry.emit("fault_detected", self.id, faulty=m, how=how, waypoint=False)
                self._maybe_release()
                continue
            self._fault_detected(m, how, beacon=beacon)

    def _recheck_faulty(self, loud: set[int]) -> None:
        """A UUV I hold faulty whose beacon is loud may be healthy after all (a
        confirmation made while an obstacle cut us apart, or by the other side of a split
        fleet): ping it directly, with my claim about it, so that it refutes."""
        loud_faulty = sorted(loud & self.members.faulty() - self.waypoints)
        gap = self.params.ping_interval_s  # before the second recheck
        for m in self.members.due_rechecks(loud_faulty, self.clock.now, gap):
            self._probe(m, [], None, loud=True)  # direct only: its answer is the proof

    def _listen_outside(self):
        """Outside the tree at full power, or hidden at the first build (Algorithm 2, lines
        13-18; model §8): every probe period, listen; a UUV loud (above P_thres) that I did
        not hear at discovery (an obstacle moved, or it came nearer) means the tree can
        take me in now: flood a stop, so that the rebuild does."""
        epoch = self.epoch
        if self.tree.hops < INF:
            self._outside = None  # a hop count reached me after all: I am in the tree
            return
        yield self.body.sense(None)
        if not self.alive or epoch != self.epoch or self._outside is None:
            return
        loud = _above(_means(self.body.latest), self.params.p_thres_db)
        news = loud - self._outside - (self.faulty | self.members.faulty() | self.waypoints)
        if news:
            self._outside = None
            self.telemetry.emit("newly_visible", self.id, heard=sorted(news))
            self.initiate_stop("newly_visible")

    def _check_isolated(self, epoch: int) -> None:
        """No hop count within the isolation delay of discovery: I am not in the tree.
        Raise my power one step and flood a stop at that power, so the whole fleet
        rebuilds with a longer range (section 4.3; the merge keeps the highest power)."""
        if epoch != self.epoch or self.tree.hops < INF or not self.alive:
            return
        power = raised_power(self.p0_db, self.params.power_step_db, self.params.power_max_db)
        if power is None:
            self._outside = frozenset(self.tree.heard)  # at the maximum: stay, and listen
            self._nudge()
            return
        self.telemetry.emit("power_raised", self.id, p0_db=power, epoch=self.epoch + 1)
        self.initiate_stop("not in the tree", power_db=power)

    def _fault_detected(self, faulty: int, how: str, beacon: bool) -> None:
        """Local detection (4.3): use a static faulty UUV as a waypoint (4.3.2), or
        discard it and rebuild the tree without it (4.3.1)."""
        if faulty in self.faulty or self._is_waypoint(faulty) or faulty == self.id:
            return
        if self.params.approach == "waypoint" and beacon and faulty != self.root:
            self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how, waypoint=True)
            self.book.name((faulty,), self.members.incarnation_of)
            self._announce((), waypoints=frozenset({faulty}))
            self._add_waypoints(frozenset({faulty}))
            self._check_complete()  # a child that broke before its report is dropped
            return
        self.members.confirm(faulty, self.clock.now)
        self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how)
        tree = self.tree
        in_tree = faulty == self.root or faulty in tree.heard or faulty in tree.descendants
        if not in_tree and faulty not in tree.path:
            self._check_complete()  # (it may have been a child that never reported)
            return  # not in the tree I am in (a suspicion of an older tree): no rebuild;
            # the confirmation travels in the next stop's membership table
        self.initiate_stop(f"{how} of u{faulty}", root=self.id if faulty == self.root else None)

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
        stop = new_stop(self.id, self.epoch, self.p0_db, self._held(), reason, root, power_db)
        self.telemetry.emit("stop", self.id, epoch=stop.epoch, reason=reason)
        self._adopt(stop)

    def _on_stop(self, msg: Stop) -> None:
        """A stop flood: merge its claims into my membership and my waypoint book (one
        naming me faulty is refuted, which takes me back), then adopt it, merge it under
        a new epoch, answer a sender that is behind, or drop it (``epochs.on_stop``)."""
        before = self._held()
        self._merge_claims(msg.members)
        self._learn_waypoints(msg.waypoints)
        claims = self._wp_claims(self.book.named)
        after = merge(self.members.table_rows(), claims, before, Knowledge.of(msg), self.id)
        decision = on_stop(self.epoch, before, after, msg)
        if decision.action is Action.RESEND:
            self._resend_stop(msg.sender)  # its sender is behind: it gets mine
        elif decision.action is not Action.IGNORE:
            if decision.action is Action.MERGE:
                self.telemetry.emit("stop", self.id, epoch=decision.stop.epoch, reason="merge")
            self._adopt(decision.stop)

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
        self._merge_claims(stop.members)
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
        self._carry = None
        self._reset_tree()
        self._nudge()
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "rebuild")

    def crash(self) -> None:
        """Hardware failure: the software halts (no motion, no messages, no replies)."""
        self.alive = False
        self.body.halt()
        self.body.target = None
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "crash")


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
