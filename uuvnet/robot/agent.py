"""One UUV as an independent SimPy agent: Algorithm 1, Algorithm 2 and encounters.

A :class:`UUVAgent` knows only what its six intensity sensors measure (through its
:class:`~uuvnet.robot.ports.Body`) and what its modem receives. It runs two processes:

* the **receiver** handles every message as it arrives (hop counts, parent
  acknowledgements, subtree reports, start, stop, encounter requests, pings);
* the **pilot** stands still to discover neighbours, waits for the tree, waits for its
  descendants (Algorithm 2, line 8), then visits every ancestor on its path to the root
  by following the gradient of the current target's signal (section 4.4).

A stop/rebuild (new ``epoch``) interrupts the pilot, which starts over from neighbour
discovery at the current position, possibly with another root and another power.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from uuvnet.acoustics.messages import (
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
from uuvnet.acoustics.modem import Modem
from uuvnet.robot.autopilot import AutopilotLaw
from uuvnet.robot.membership import Membership, Status, Update
from uuvnet.robot.params import AgentParams
from uuvnet.robot.ports import Body, Telemetry
from uuvnet.robot.requests import RECEIVE, Clock, Effects, FirstOf, Interrupted, Signal, Sleep
from uuvnet.robot.steering import Backtrack, Steering
from uuvnet.robot.tree import Offer, TreeState, isolation_delay

INF = math.inf


def _tree_field(name: str) -> property:
    """An agent attribute that is a field of its :class:`TreeState`."""
    return property(
        lambda self: getattr(self.tree, name),
        lambda self, value: setattr(self.tree, name, value),
        doc=f"Algorithm 1 state: ``tree.{name}``.",
    )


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
        self.faulty: frozenset[int] = frozenset()
        # waypoint claims (4.3.2): member -> its incarnation when named; a higher alive
        # claim refutes one (see the waypoints property)
        self.wp: dict[int, int] = {}
        self.p0_of: dict[int, float] = {}  # last emission power heard from each UUV
        self.steering = Steering(params.sensor_offsets, params.beta, params.s_max_m_s)  # Alg. 2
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
        self.last_stop: Stop | None = None
        self.stop_hops = 0  # forwards the stop of this epoch had made when I heard it
        self.prev_hops: float = INF  # my hop count in the previous tree
        self._anti_entropy: set[tuple[int, int]] = set()
        self._relays: dict[tuple[int, int], int] = {}  # (seq, target) -> whom to answer
        self._cut: dict[int, int] = {}  # child -> probes in a row answered only indirectly
        self._failed_heard: set[int] = set()  # heard above P_thres when its probe failed
        self._probe_heard: set[int] = set()  # probes (seq) sent while I heard the member
        self._suspect_how: dict[int, str] = {}
        self._recheck: dict[int, tuple[float, float]] = {}  # faulty heard: next probe, gap
        self._carry = None  # next target's readings from the tick that confirmed the last
        self._idle: Signal | None = None  # the membership loop sleeps on it, idle
        self._reset_tree()
        self.receiver = self._receive()
        self.journey = self._journey()
        #: the activities the driver starts (each a generator of requests)
        self.activities = [self.receiver, self.journey]
        if params.detect_faults:
            self.activities.append(self._membership_loop())

    # ------------------------------------------------------------ tree state
    def _reset_tree(self) -> None:
        """Forget the tree of the previous epoch (Algorithm 1 starts over)."""
        self.tree = TreeState(self.id, self.is_root)  # Algorithm 1 (robot/tree.py)
        self.discovered = False
        self.buffer: list[Message] = []  # messages that arrived during discovery
        self._reported: frozenset[int] | None = None
        self._broadcast_version = 0
        self._retries_left = 0
        self.tree_complete = False
        self.started = Signal(self.effects)
        self.encountered: set[int] = set()  # descendants that have encountered me
        self._released = Signal(self.effects)
        self._encounter_reply: Signal | None = None
        self._watching: set[int] = set()  # movers whose encounter I am confirming
        self.arrived = False
        self._outside: frozenset[int] | None = None  # not in the tree: whom I heard then
        self.met_waypoints: frozenset[int] = self.waypoints  # static faulty UUVs I know
        self.reported_faulty: frozenset[int] = frozenset()  # descendants probes confirmed

    # Algorithm 1's state lives in self.tree; these read (and set) it by the paper's names
    heard = _tree_field("heard")
    hops = _tree_field("hops")
    parent = _tree_field("parent")
    path = _tree_field("path")
    children = _tree_field("children")
    pending = _tree_field("pending")
    reports = _tree_field("reports")
    descendants = _tree_field("descendants")
    tree_parent = _tree_field("tree_parent")
    neighbour_heard = _tree_field("neighbour_heard")

    @property
    def is_root(self) -> bool:
        return self.id == self.root

    @property
    def is_leaf(self) -> bool:
        return not self.children

    @property
    def waypoints(self) -> frozenset[int]:
        """Static faulty UUVs as I believe them (4.3.2): named by evidence (a beacon heard
        at encounter range that never answers), minus those refuted since (an alive claim
        at a higher incarnation than the one they were named at)."""
        return frozenset(m for m, inc in self.wp.items() if not self._wp_refuted(m, inc))

    def _wp_refuted(self, member: int, inc: int) -> bool:
        u = self.members.claim(member)
        return u is not None and u.status == Status.ALIVE and u.incarnation > inc

    def _wp_claims(self, members) -> frozenset[tuple[int, int]]:
        """Waypoint claims for a message: (member, incarnation named at)."""
        wp = self.wp
        return frozenset((m, wp[m]) for m in members if m in wp and not self._wp_refuted(m, wp[m]))

    def _name_waypoints(self, members) -> None:
        """I name these waypoints myself, from evidence, at their current incarnation."""
        for m in members:
            self.wp[m] = max(self.wp.get(m, -1), self.members.incarnation_of(m))
        self._add_waypoints(frozenset(members))

    def _learn_waypoints(self, claims, notify: bool = True) -> None:
        """Waypoint claims carried by a message. One naming me is refuted at once (a
        higher incarnation, announced); the others are merged (the higher incarnation)."""
        if not self.params.detect_faults:
            return
        new = set()
        for m, inc in claims:
            if m == self.id:
                c = self.members.apply(Update(m, inc, Status.FAULTY), self.clock.now)
                if c is not None:
                    self.telemetry.emit("refuted", self.id, incarnation=c.incarnation)
                    self._announce((c,))
                continue
            if inc > self.wp.get(m, -1):
                was = m in self.waypoints
                self.wp[m] = inc
                if not was and m in self.waypoints:
                    new.add(m)
        if new and notify:
            self._add_waypoints(frozenset(new))

    @property
    def wait_list(self) -> frozenset[int]:
        """Descendants that must encounter me before I move (waypoints excluded, 4.3.2;
        members confirmed faulty since the tree was built too)."""
        return self.descendants - self.waypoints - self.faulty - self.members.faulty()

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

    # ------------------------------------------------------------ processes
    def _receive(self):
        """Receiver process: handle every message in arrival order."""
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
                self.members.heard_from(msg.sender, self.clock.now)  # evidence: it is alive
                if msg.gossip and self._merge_claims(msg.gossip, msg.sender):
                    self._check_complete()  # a confirmation I had not heard of
            if msg.epoch < self.epoch and not isinstance(msg, membership):
                self._resend_stop(msg.sender)
                continue  # a message of an abandoned tree
            handlers[type(msg)](msg)

    def _journey(self):
        """Pilot process: discovery, tree, wait for descendants, visit the path."""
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
        if self.params.detect_faults and not self.is_root:
            if not self.heard and self.epoch == 0:
                self._outside = frozenset()  # hidden at the start? listen while I wait
                self._nudge()
            epoch = self.epoch
            self.effects.after(self._isolation_delay(), lambda: self._check_isolated(epoch))
        yield self.started
        if not self.wait_list <= self.encountered:
            yield self._released
        if self.is_root:
            self.telemetry.emit("rendezvous", self.id, epoch=self.epoch)
            return
        epoch = self.epoch
        path = self.path
        for k, target in enumerate(path):
            after = path[k + 1] if k + 1 < len(path) else None
            yield from self._visit(target, after)
            if self.epoch != epoch:
                return  # I flooded a stop myself: start over
        self.arrived = True
        self.body.target = None
        self.telemetry.emit("arrived", self.id, root=self.root, epoch=self.epoch)

    # ------------------------------------------------------------ Algorithm 1
    def _discover(self):
        """Stand still and average ``neighbour_samples`` samples of every emitter heard."""
        self.body.halt()
        sums: dict[int, float] = {}
        counts: dict[int, int] = {}
        for _ in range(self.params.neighbour_samples):
            yield self.body.sense(None)
            for emitter, values in self.body.latest.items():
                sums[emitter] = sums.get(emitter, 0.0) + float(values.mean())
                counts[emitter] = counts.get(emitter, 0) + 1
        need = (self.params.neighbour_samples + 1) // 2
        self.heard = {
            e: sums[e] / counts[e]
            for e in sorted(sums)
            if counts[e] >= need
            and sums[e] / counts[e] > self.params.p_thres_db
            and e not in self.faulty
            and self.members.status(e) != Status.FAULTY
        }
        self.discovered = True
        self.members.expect(self.heard)  # (a rebuild forgot the readings of the old tree)
        if self.is_root:
            self._broadcast_hops()
        for msg in self.buffer:
            self._on_hop_count(msg)
        self.buffer.clear()
        self._check_complete()

    def _broadcast_hops(self, retry: bool = False) -> None:
        """Algorithm 1 lines 4 and 9: tell the neighbours my hop count and path."""
        if not retry:
            self.bfs_broadcasts += 1
            self._broadcast_version += 1
            self.pending = set(self.heard) - {self.parent}
            self._retries_left = self.params.max_retries
        self._send(
            HopCount,
            hops=int(self.hops),
            path=self.path,
            heard=frozenset(self.heard),
            root=self.root,
        )
        if self.pending:
            version, epoch = self._broadcast_version, self.epoch
            self.effects.after(self.params.ack_timeout_s, lambda: self._retry_hops(version, epoch))

    def _retry_hops(self, version: int, epoch: int) -> None:
        """Neighbours that did not answer: ask again, then give up on them."""
        if version != self._broadcast_version or epoch != self.epoch or not self.pending:
            return
        if self._retries_left > 0:
            self._retries_left -= 1
            self._broadcast_hops(retry=True)
        else:
            self.pending.clear()  # they cannot hear me: not neighbours after all
            self._check_complete()

    def _on_hop_count(self, msg: HopCount) -> None:
        if msg.epoch > self.epoch:
            return  # a rebuild I have not heard of yet: its stop flood will reach me
        if msg.epoch == self.epoch and msg.root != self.root and self._two_roots(msg.root):
            return
        if not self.discovered:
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
            self._reported = None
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
        if msg.to != self.id:
            return
        self.tree.acked(msg.sender, msg.accept)
        self._check_complete()

    def _on_subtree_report(self, msg: SubtreeReport) -> None:
        if msg.to != self.id:
            return
        self.tree.reported(msg.sender, msg.descendants, msg.edges)
        self._learn_waypoints(msg.waypoints)  # a static faulty descendant (4.3.2)
        self._check_complete()

    def _add_waypoints(self, waypoints: frozenset[int]) -> None:
        """Static faulty UUVs in my subtree: not waited for, and my ancestors told, so
        that no one above waits for a UUV that cannot move (4.3.2)."""
        waypoints = frozenset(waypoints) & self.waypoints
        if waypoints <= self.met_waypoints:
            return
        self.met_waypoints = self.met_waypoints | waypoints
        if self.parent is not None and self.started.triggered and not self._released.triggered:
            self._send(
                SubtreeReport, to=self.parent, descendants=self.descendants,
                waypoints=self._wp_claims(self.wp), edges=self._edges(),
            )  # fmt: skip
        self._maybe_release()

    def _edges(self) -> tuple[tuple[int, int], ...]:
        return self.tree.edges()

    def _check_complete(self) -> None:
        """Convergecast: report my subtree once every neighbour answered and every child
        reported; the root then knows the tree is complete and floods start."""
        gone = self.faulty | self.members.faulty() | self.waypoints
        for c in [c for c in self.children if c in gone and c not in self.reports]:
            self.tree.acked(c, False)  # broke before it reported: not my child after all
        if not self.alive or self.tree.convergecast(self.discovered) is None:
            return  # (a crashed UUV's pending timers change nothing)
        if self.is_root:
            if not self.tree_complete:
                self.tree_complete = True
                members = self.descendants | {self.id}
                self.telemetry.emit(
                    "tree_built",
                    self.id,
                    epoch=self.epoch,
                    root=self.id,
                    size=len(members),
                    spanning=members >= set(self.params.fleet) - self.faulty,
                )
                self._start()
        elif self.descendants != self._reported:
            self._reported = self.descendants
            self._send_report()
        self._maybe_release()

    def _send_report(self, retries_left: int | None = None) -> None:
        """Subtree report to the parent; on an unreliable channel, repeated every
        ack_timeout until the start flood shows the root has the tree."""
        self._send(
            SubtreeReport, to=self.parent, descendants=self.descendants,
            waypoints=self._wp_claims(self.wp), edges=self._edges(),
        )  # fmt: skip
        left = self.params.max_retries if retries_left is None else retries_left
        if self.params.unreliable_channel and left > 0:
            epoch, parent = self.epoch, self.parent

            def again(epoch=epoch, parent=parent, left=left):
                if epoch == self.epoch and parent == self.parent and not self.started.triggered:
                    self._send_report(left - 1)

            self.effects.after(self.params.ack_timeout_s, again)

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
        if msg.epoch == self.epoch and self.discovered and self.hops < INF:
            if self.is_root or self.started.triggered:
                return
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

        Lost target (model §4): when a target heard on this visit goes silent (behind an
        obstacle), retrace this visit's commanded moves in reverse until it is heard again.
        When it was never heard (a hand-over point in the shadow of an obstacle) or the
        moves are used up, search locally: short out-and-back probes along body axes.
        Silence is never proof of a fault: a target still silent is probed (docs/model.md
        §8) while the search goes on.
        """
        p = self.params
        self.body.target = target
        moves = Backtrack(p.backtrack_memory)
        wanted = (target,) if after is None else (target, after)
        heard = False  # heard on this visit
        unanswered = 0  # encounter requests in a row with no reply
        reply: Signal | None = None
        asked_at = 0.0
        carried, self._carry = self._carry, None
        while True:
            if carried is not None and target in carried:
                readings, carried = carried[target], None
            elif reply is None:
                readings, seen = yield from self._follow(target, moves)
                heard = heard or seen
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
            if readings is None and target in self.waypoints:
                self.body.halt()  # a known static faulty UUV I cannot hear: go on (4.3.2)
                return
            if readings is None:
                back = moves.undo()
                if back is not None:
                    self.body.command(*back)
                    continue
                self.body.halt()
                if heard:
                    # back where it was last heard: silent for lost_signal_s, probe it
                    readings = yield from self._listen(target, p.lost_signal_s)
                    if readings is None:
                        if p.detect_faults:
                            self._raise_suspicion(target, "lost_signal", probe=True)
                        heard = False
                        continue
                else:
                    if p.detect_faults:  # never heard on this visit: probe it as I search
                        self._raise_suspicion(target, "lost_signal", probe=True)
                    readings = yield from self._search(target)
                    if readings is None:
                        continue
            heard = True
            st = self.steering.steer(readings, self.p_e_for(target))  # eqs 6, 10-17
            if st.above and target in self.waypoints:
                self.body.halt()  # a static faulty UUV: reached as a waypoint (4.3.2)
                # one request, no wait: a UUV wrongly named a waypoint still counts me
                self._request_encounter(target)
                self._encounter_reply = None
                self.met_waypoints = self.met_waypoints | {target}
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
        heard at all). The onboard autopilot (:mod:`uuvnet.robot.autopilot`, eqs 10-17)
        runs the per-tick loop while this process sleeps; its moves feed the backtrack."""
        wake = yield self.body.autopilot(target, self.p_e_for(target), self.autopilot_law)
        for direction, speed in wake.moves:
            moves.record(direction, speed)
        seen = wake.readings is not None
        if wake.reason == "lost":
            return None, seen
        return wake.readings, seen

    def _search(self, target: int):
        """Out-and-back probes of growing length along the six body axes until the target
        is heard; returns its readings, or None after one full round (then try again)."""
        for direction, speed, ticks in self.steering.search_plan:  # out, then back
            self.body.command(direction, speed)
            for _ in range(ticks):
                yield self.body.sense((target,))
                readings = self.body.latest.get(target)
                if readings is not None:
                    self.body.halt()
                    return readings
                if target in self.waypoints:
                    self.body.halt()
                    return None
        self.body.halt()
        return None

    def _request_encounter(self, target: int) -> Signal:
        """One request "I measure you above P_e"; the signal fires with the reply."""
        self._encounter_reply = reply = Signal(self.effects)
        self.encounter_requests += 1
        self._send(
            EncounterRequest, to=target, waypoints=self._wp_claims(self.met_waypoints),
            claims=self._claims_about(target) + self._own_claims(),
        )  # fmt: skip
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
        self._heard_from(mover)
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
        self._send(
            EncounterReply, to=mover, confirmed=ok, waypoints=self._wp_claims(self.wp),
            incarnation=self.members.incarnation,
        )  # fmt: skip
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
    def _claims_about(self, member: int) -> tuple[tuple[int, int, int], ...]:
        u = self.members.claim(member)
        return () if u is None else ((u.member, u.incarnation, int(u.status)),)

    def _own_claims(self) -> tuple[tuple[int, int, int], ...]:
        """Piggybacked on my encounter requests: my alive claim once I refuted something,
        and the descendants of mine that probes confirmed faulty (so the UUVs above me
        stop waiting for them: "named in an arriving UUV's report")."""
        rows = [
            (m, self.members.incarnation_of(m), int(Status.FAULTY))
            for m in sorted(self.reported_faulty)
            if self.members.status(m) == Status.FAULTY
        ]
        if self.members.incarnation > 0:
            rows.append((self.id, self.members.incarnation, int(Status.ALIVE)))
        return tuple(rows)  # fmt: skip

    def _heard_from(self, member: int) -> None:
        """A message from ``member`` itself: it is alive, whatever I was told. If I hold it
        faulty or a waypoint, tell it (a ping carrying the claim), so that it refutes."""
        if not self.params.detect_faults:
            return
        claim = None
        if self.members.status(member) == Status.FAULTY:
            claim = self._claims_about(member)
        elif member in self.waypoints:
            claim = ((member, self.wp[member], int(Status.FAULTY)),)
        if claim:
            self._send(Ping, to=member, seq=0, claims=claim)

    def _merge_claims(self, claims, sender: int = -1) -> bool:
        """Merge claims carried by a message; a claim against me is refuted at once. A
        suspicion of another UUV is not taken over (only its raiser confirms it); one I
        hold too counts as ``sender``'s independent confirmation (Lifeguard). True when
        another member is now held faulty (my wait list may have shrunk)."""
        faulty = False
        for c in self.members.receive(claims, sender, self.clock.now):
            if c.member == self.id:
                self.telemetry.emit("refuted", self.id, incarnation=c.incarnation)
                self._announce((c,))
            elif c.status == Status.ALIVE:
                self._suspect_how.pop(c.member, None)
            elif c.status == Status.FAULTY:
                faulty = True
        return faulty

    def _local_evidence(self, member: int) -> None:
        """A direct answer from ``member`` clears a suspicion I raised myself."""
        if member in self._suspect_how and self.members.clear_suspicion(member, self.clock.now):
            self._suspect_how.pop(member, None)
            self.telemetry.emit("suspicion_refuted", self.id, member=member)

    def _raise_suspicion(self, member: int, how: str, probe: bool = False) -> None:
        """Suspect ``member`` (a missing encounter reply), or first probe it (a lost
        signal: silence alone is never proof)."""
        if member in self.waypoints or member in self.faulty:
            return
        if probe:
            if self.members.can_probe(member):
                self._suspect_how.setdefault(member, how)
                self._probe(member, self._helpers(member))
            return
        if self.members.suspect(member, self.clock.now) is not None:
            self._nudge()
            self._failed_heard.add(member)  # heard above P_e, my requests unanswered
            self._suspect_how[member] = how
            self.telemetry.emit("suspected", self.id, member=member, how=how)

    def _route_child(self, member: int) -> int | None:
        return self.tree.route_child(member)

    def _helpers(self, member: int) -> list[int]:
        """Indirect probe paths to ``member``: for a descendant, down the tree (my child
        on its branch relays hop by hop: they stand and wait for it); then neighbours
        that heard it at their discovery (their hop counts said so), then the UUVs I
        heard loudest in my last sample (no ranking of the whole fleet)."""
        near = [n for n, h in sorted(self.neighbour_heard.items()) if member in h]
        route = self._route_child(member)
        down = [] if route is None or route == member else [route]
        skip = self.waypoints | self.faulty | {member}
        return self.members.helpers(down + near, exclude=skip)

    def _probe(
        self, member: int, helpers: list[int], timeout_s: float | None = None, heard: bool = False
    ) -> None:
        """SWIM: a direct ping; after a round trip (twice ack_timeout), ping-req through
        helpers (two round trips). ``heard``: I hear it above P_thres as I probe (if it
        fails, that is evidence of a beacon that does not answer)."""
        pr = self.members.probe(member, self.clock.now, timeout_s, heard=heard)
        self._failed_heard.discard(member)
        if heard:
            self._probe_heard.add(pr.seq)
        self._send(Ping, to=member, seq=pr.seq, claims=self._claims_about(member))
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
            claims = self._claims_about(member)
            for h in value:
                self._send(PingReq, to=h, seq=seq, target=member, claims=claims)
            self.effects.after(
                self.members.indirect_wait_s, lambda: self._probe_timeout(seq, member, helpers)
            )
        else:
            if seq in self._probe_heard:
                self._failed_heard.add(member)
            if value is not None:
                self._nudge()
                how = self._suspect_how.setdefault(member, "probe")
                self.telemetry.emit("suspected", self.id, member=member, how=how)
        if kind != "indirect":
            self._probe_heard.discard(seq)

    def _on_ping(self, msg: Ping) -> None:
        if msg.to != self.id:
            return
        self._merge_claims(msg.claims)
        self._send(
            PingAck, to=msg.sender, seq=msg.seq, origin=msg.origin, subject=self.id,
            incarnation=self.members.incarnation, standing=not self._released.triggered,
        )  # fmt: skip

    def _on_ping_req(self, msg: PingReq) -> None:
        """Probe ``target`` for the sender: directly, or (a descendant I did not hear at
        discovery) one hop further down the tree, remembering whom to answer."""
        if msg.to != self.id or msg.target == self.id:
            return
        down = self._route_child(msg.target)
        if down is not None and down != msg.target and msg.target not in self.heard:
            self._relays[(msg.seq, msg.target)] = msg.sender
            self._send(PingReq, to=down, seq=msg.seq, target=msg.target, claims=msg.claims)
            return
        self._send(Ping, to=msg.target, seq=msg.seq, origin=msg.sender, claims=msg.claims)

    def _on_ping_ack(self, msg: PingAck) -> None:
        if msg.to != self.id:
            return
        if msg.origin >= 0 and msg.origin != self.id:  # relay an indirect probe's answer
            self._send(
                PingAck, to=msg.origin, seq=msg.seq, subject=msg.subject,
                incarnation=msg.incarnation, standing=msg.standing,
            )  # fmt: skip
            return
        up = self._relays.pop((msg.seq, msg.subject), None)
        if up is not None:  # a tree-routed indirect probe: one hop back up
            self._send(
                PingAck, to=up, seq=msg.seq, subject=msg.subject,
                incarnation=msg.incarnation, standing=msg.standing,
            )  # fmt: skip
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
        elif msg.subject in self._cut and self.members.can_probe(msg.subject):
            # a link in question is checked again at once, while both still stand
            self._probe(msg.subject, self._helpers(msg.subject))

    def _revived(self, member: int) -> None:
        """A UUV confirmed faulty answered at a higher incarnation: it is healthy. If the
        tree I am in left it out (it is not below me, above me or my root: discarded, or
        in the other part of a split fleet), a stop and rebuild takes it back (model §8)."""
        self._recheck.pop(member, None)
        self.telemetry.emit("suspicion_refuted", self.id, member=member)
        mine = member == self.root or member in self.descendants or member in self.path
        if not mine and self.alive:
            self.initiate_stop(f"u{member} alive")

    def _link_evidence(self, member: int, indirect: bool, standing: bool) -> None:
        """A tree link cut while both ends are alive (Algorithm 2, lines 13-18; model §8):
        my standing child answers only through a helper, ``missed_acks`` probes in a
        row, while I stand too. Both are healthy, so nobody is faulty: stop and rebuild
        the tree from where the fleet is (the rebuild finds another path)."""
        if not indirect or not standing or member not in self.children:
            self._cut.pop(member, None)
            return
        if not self.started.triggered or self._released.triggered:
            return
        self._cut[member] = self._cut.get(member, 0) + 1
        # on a channel that loses packets (the fleet's own protocol.repeat_reports), a
        # lost direct ping is no rare event: ask for three times the evidence
        need = self.params.missed_acks * (3 if self.params.unreliable_channel else 1)
        if self._cut[member] >= need:
            self._cut.clear()
            self.telemetry.emit("link_lost", self.id, peer=member)
            self.initiate_stop(f"lost_link u{member}")

    def _announce(self, claims, waypoints: frozenset[int] = frozenset()) -> None:
        """Tell the UUVs around of a membership change (refutation, fault, waypoint)."""
        rows = tuple((u.member, u.incarnation, int(u.status)) for u in claims)
        self._send(Announce, claims=rows, waypoints=self._wp_claims(waypoints))

    def _on_announce(self, msg: Announce) -> None:
        self._merge_claims(msg.claims)
        self._learn_waypoints(msg.waypoints)

    def _membership_loop(self):
        """Every probe interval (stretched by Lifeguard's health multiplier): confirm the
        suspicions that timed out (woken at the earliest expiry too), and, while I stand
        and someone depends on a member, probe one member whose evidence is old. During
        the build: my children that accepted me and have not reported. While I wait for
        my descendants (Algorithm 2, line 8): a sample of every signal gives motion
        evidence and silences; see :meth:`_watched`."""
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
            if self._released.triggered or not self.discovered:
                continue
            now = self.clock.now
            if not self.started.triggered:
                # building the tree: a child that accepted me but broke before its
                # report would hold the convergecast (and the whole fleet) for good
                for m in self.members.next_probes(now, self.children - set(self.reports)):
                    self._probe(m, self._helpers(m))
                continue
            pending = self.wait_list - self.encountered
            if not pending and not self.members.faulty():
                continue  # nobody to wait for, nobody to recheck: no sample needed
            yield self.body.sense(None)
            if self.epoch != epoch or not self.alive or self._released.triggered:
                continue
            means = self._means()
            p_thres = self.params.p_thres_db
            self.members.observe(means, self.clock.now, p_thres)
            silenced = set(self.members.silent)  # fell silent, not heard nor answered since
            # heard above P_thres: a detection near the floor may be noise (model §2),
            # not a UUV the modem can reach
            heard = _above(means, p_thres)
            need = self._watched(heard, pending, silenced)
            for m in self.members.next_probes(self.clock.now, need, silenced, links=self._cut):
                timeout = self._suspicion_timeout(m, heard)
                self._probe(m, self._helpers(m), timeout, heard=m in heard)
            self._recheck_faulty(heard)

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
        """Suspicions that timed out: confirm them, or probe afresh one heard again."""
        for m in self.members.expired(self.clock.now):
            yield self.body.sense((m,))  # is its beacon still on?
            if not self.alive:
                return
            # still within the modem's range (detected at all: a reading at the edge of
            # P_thres is a coin toss of the noise, its detection is not)
            detected = self.body.latest.get(m) is not None
            # a beacon heard above P_thres when probed that answered no probe
            beacon = detected and m in self._failed_heard
            how = self._suspect_how.pop(m, "probe")
            self.members.drop_suspicion(m)
            if detected and not beacon:
                # it failed out of my range and is detected now: probe it afresh
                self.members.reprobe(m, self.clock.now)
                self._probe(m, self._helpers(m), None, heard=True)
                continue
            if not beacon and self._is_far_descendant(m):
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

    def _means(self) -> dict[int, float]:
        """Every emitter's mean reading (eq 6) in my last sample, in one numpy pass."""
        latest = self.body.latest
        if not latest:
            return {}
        ids = list(latest)
        means = np.stack([latest[e] for e in ids]).mean(axis=1)
        return dict(zip(ids, means.tolist(), strict=True))

    def _recheck_faulty(self, heard: set[int]) -> None:
        """A UUV I hold faulty whose beacon I hear may be healthy after all (a confirmation
        made while an obstacle cut us apart, or by the other side of a split fleet): ping
        it directly, with my claim about it, so that it refutes; each unanswered recheck
        doubles the wait before the next (a static faulty beacon never answers)."""
        now = self.clock.now
        for m in sorted(heard & self.members.faulty() - self.waypoints):
            due, gap = self._recheck.get(m, (now, self.params.ping_interval_s))
            if due > now + 1e-9 or self.members.probing(m):
                continue
            self._recheck[m] = (now + gap, 2 * gap)
            self._probe(m, [], None, heard=True)  # direct only: its answer is the proof

    def _heard_above(self, p_db: float) -> set[int]:
        """Emitters of the last sample whose mean reading (eq 6) exceeds ``p_db``; one
        numpy pass over all of them (a mean per 6-vector costs more than the test)."""
        return _above(self._means(), p_db)

    def _listen_outside(self):
        """Outside the tree at full power, or hidden at the first build (Algorithm 2, lines
        13-18; model §8): every
        probe period, listen; a UUV heard above P_thres that I did not hear at discovery
        (an obstacle moved, or it came nearer) means the tree can take me in now: flood
        a stop, so that the rebuild does."""
        epoch = self.epoch
        if self.hops < INF:
            self._outside = None  # a hop count reached me after all: I am in the tree
            return
        yield self.body.sense(None)
        if not self.alive or epoch != self.epoch or self._outside is None:
            return
        p_thres = self.params.p_thres_db
        heard = self._heard_above(p_thres)
        gone = self.faulty | self.members.faulty() | self.waypoints
        news = heard - self._outside - gone
        if news:
            self._outside = None
            self.telemetry.emit("newly_visible", self.id, heard=sorted(news))
            self.initiate_stop("newly_visible")

    def _watched(self, heard: set[int], pending: frozenset[int], silenced) -> set[int]:
        """Members of my wait list I depend on, so that I watch them: the deepest pending
        ones (none of their own descendants still pending: a member with a pending
        descendant is vouched for by that descendant's trip, which will meet it, or name
        it a waypoint). Discard approach: among my children only (a rebuild after any
        detection leaves every dead UUV out, a dead one falls silent, and a mover is
        watched by the ancestor it waits at); waypoint approach: all of them (nobody else
        finds a static UUV below a static one). Also any pending member that just went
        silent, and a child whose link is in question."""
        covered = self.tree.covered(pending)
        deepest = pending - covered
        if self.params.approach != "waypoint":
            deepest = deepest & self.children
        else:  # and the members I hear or wait for directly: a static one fails its probe
            deepest = deepest | (pending & (self.children | heard))  # while I hear it
        return deepest | (pending & silenced) | (pending & set(self._cut))

    def _suspicion_timeout(self, m: int, heard: set[int]) -> float | None:
        """Lifeguard: a member I cannot hear, k tree hops below me, has longer probe paths
        and may still be on its way: k suspicion timeouts before confirmation."""
        if m in heard or m in self.children:
            return None
        return self.tree.depth_below(m) * self.params.suspicion_timeout_s

    def _is_far_descendant(self, m: int) -> bool:
        """Waypoint approach: a descendant below my children that I cannot hear."""
        return (
            self.params.approach == "waypoint"
            and m in self.descendants
            and m not in self.children
            and m not in self.heard
        )

    def _isolation_delay(self) -> float:
        """How long to wait for a hop count after discovery (model §8): none if I heard
        nobody; else a per-hop bound times the rebuild's hops (stop to me, me to the
        old root, and back)."""
        return isolation_delay(
            bool(self.heard), self.prev_hops, self.stop_hops, len(self.params.fleet),
            self.params.rebuild_hop_s, rebuilding=self.epoch > 0,
        )  # fmt: skip

    def _check_isolated(self, epoch: int) -> None:
        """No hop count within the isolation delay of discovery: I am not in the tree.
        Raise my power one step and flood a stop at that power, so the whole fleet
        rebuilds with a longer range (section 4.3; the merge keeps the highest power)."""
        if epoch != self.epoch or self.hops < INF or not self.alive:
            return
        p = self.params
        power = min(self.p0_db + p.power_step_db, p.power_max_db)
        if power <= self.p0_db:
            self._outside = frozenset(self.heard)  # at the maximum: stay, and listen
            self._nudge()
            return
        self.telemetry.emit("power_raised", self.id, p0_db=power, epoch=self.epoch + 1)
        self.initiate_stop("not in the tree", power_db=power)

    def _fault_detected(self, faulty: int, how: str, beacon: bool) -> None:
        """Local detection (4.3): use a static faulty UUV as a waypoint (4.3.2), or
        discard it and rebuild the tree without it (4.3.1)."""
        if faulty in self.faulty or faulty in self.waypoints or faulty == self.id:
            return
        if self.params.approach == "waypoint" and beacon and faulty != self.root:
            self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how, waypoint=True)
            self.wp[faulty] = max(self.wp.get(faulty, -1), self.members.incarnation_of(faulty))
            self._announce((), waypoints=frozenset({faulty}))
            self._name_waypoints((faulty,))
            self._check_complete()  # a child that broke before its report is dropped
            return
        self.members.confirm(faulty, self.clock.now)
        self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how)
        in_tree = faulty == self.root or faulty in self.heard or faulty in self.descendants
        if not in_tree and faulty not in self.path:
            self._check_complete()  # (it may have been a child that never reported)
            return  # not in the tree I am in (a suspicion of an older tree): no rebuild;
            # the confirmation travels in the next stop's membership table
        new_root = self.id if faulty == self.root else None
        self.initiate_stop(f"{how} of u{faulty}", root=new_root)

    # ------------------------------------------------------------ rebuild and faults
    def initiate_stop(
        self,
        reason: str,
        faulty: frozenset[int] = frozenset(),
        root: int | None = None,
        power_db: float | None = None,
    ) -> None:
        """Flood stop and rebuild the tree (section 4.3): a new epoch begins here."""
        for f in sorted(faulty):
            self.members.confirm(f, self.clock.now)
        stop = Stop(
            sender=self.id,
            epoch=self.epoch + 1,
            p0_db=self.p0_db,
            root=self.root if root is None else root,
            members=self._table(),
            waypoints=self._wp_claims(self.wp),
            power_db=self.p0_db if power_db is None else power_db,
            reason=reason,
        )
        if stop.root in stop.faulty:
            stop = replace(stop, root=self.id)
        self.telemetry.emit("stop", self.id, epoch=stop.epoch, reason=reason)
        self._adopt(stop)

    def _table(self) -> tuple[tuple[int, int, int], ...]:
        return tuple((u.member, u.incarnation, int(u.status)) for u in self.members.table())

    def _on_stop(self, msg: Stop) -> None:
        """Adopt a newer stop; merge one that knows something I do not (two UUVs may flood
        stops at once): the larger membership claim per UUV, union of waypoints, the
        higher power, the lowest proposed healthy root, under a new epoch. A stop that
        names me faulty is refuted (a higher incarnation) and so takes me back. Merging
        only grows, so it converges."""
        before = (self._table(), self._wp_claims(self.wp), self.p0_db, self.root)
        self._merge_claims(msg.members)
        self._learn_waypoints(msg.waypoints)
        table = self._table()
        faulty = frozenset(m for m, _i, st in table if st == int(Status.FAULTY))
        waypoints = self._wp_claims(self.wp)
        power = max(self.p0_db, msg.power_db)
        roots = [r for r in (self.root, msg.root) if r not in faulty]
        root = min(roots) if roots else self.id
        merged = (table, waypoints, power, root)
        if merged == (tuple(sorted(msg.members)), msg.waypoints, msg.power_db, msg.root):
            if msg.epoch > self.epoch:
                self._adopt(msg)  # newer, and nothing of mine is missing from it
            return
        if merged == before and msg.epoch <= self.epoch:
            if msg.epoch < self.epoch:
                self._resend_stop(msg.sender)  # its sender is behind: it gets mine
            return  # old news
        epoch = max(self.epoch, msg.epoch) + 1
        self.telemetry.emit("stop", self.id, epoch=epoch, reason="merge")
        self._adopt(replace(msg, epoch=epoch, root=root, members=table, waypoints=waypoints,
                            power_db=power, hops=0))  # fmt: skip

    def _resend_stop(self, to: int) -> None:
        """Anti-entropy: a UUV still in an older epoch (it missed a stop flood while
        occluded) gets my current stop, once per epoch."""
        if self.last_stop is None or (to, self.epoch) in self._anti_entropy or not self.alive:
            return
        self._anti_entropy.add((to, self.epoch))
        self.modem.send(replace(self.last_stop, sender=self.id, p0_db=self.p0_db, to=to))

    def _adopt(self, stop: Stop) -> None:
        """Join the new epoch: forward the stop, halt, and restart Algorithm 1."""
        self.prev_hops = self.hops if self.hops < INF else self.prev_hops
        self.epoch = stop.epoch
        self.root = stop.root
        self.faulty = stop.faulty - {self.id}
        self.stop_hops = stop.hops
        self._merge_claims(stop.members)
        self._learn_waypoints(stop.waypoints, notify=False)  # naming me (wrongly): refuted
        if stop.power_db != self.p0_db:
            self.p0_db = stop.power_db
            self.body.set_power(stop.power_db)
        self.last_stop = replace(stop, to=None, hops=stop.hops + 1)
        if self.alive:  # forward the flood as my own message
            self.modem.send(replace(self.last_stop, sender=self.id, p0_db=self.p0_db))
        self.body.halt()
        self.body.target = None
        self.members.forget_probes()
        self._relays.clear()
        self._probe_heard.clear()
        self._carry = None
        self._reset_tree()
        self._nudge()
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "rebuild")

    def crash(self) -> None:
        """Hardware failure: the software stops (no motion, no messages, no replies)."""
        self.alive = False
        self.body.halt()
        self.body.target = None
        if self.journey is not self.active:
            self.effects.interrupt(self.journey, "crash")


def _above(means: dict[int, float], p_db: float) -> set[int]:
    """The emitters whose mean reading (eq 6) exceeds ``p_db``."""
    return {e for e, v in means.items() if v > p_db}
