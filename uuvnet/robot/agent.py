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
from collections import deque
from dataclasses import dataclass, replace

import numpy as np
import simpy

from uuvnet.acoustics.messages import (
    EncounterReply,
    EncounterRequest,
    HopCount,
    Message,
    ParentAck,
    Ping,
    PingAck,
    Start,
    Stop,
    SubtreeReport,
)
from uuvnet.acoustics.modem import Modem
from uuvnet.core.config import Scenario
from uuvnet.physics.gradient import GradientEstimator
from uuvnet.robot.autopilot import AutopilotLaw
from uuvnet.robot.ports import Body, Telemetry

INF = math.inf


@dataclass(frozen=True, slots=True)
class AgentParams:
    """What a UUV knows a priori: its id, the fleet's ids, thresholds and gains."""

    uuv_id: int
    fleet: range  # every UUV's id is known to all (section 4.1); a range, not N ints each
    root: int
    p0_db: float
    p_thres_db: float
    p_e_db: float
    sensor_offsets: np.ndarray
    s_max_m_s: float
    beta: float
    neighbour_samples: int
    encounter_timeout_s: float
    ack_timeout_s: float
    max_retries: int
    backtrack_memory: int
    unreliable_channel: bool = False  # protocol.repeat_reports: repeat reports and floods
    detect_faults: bool = False  # pings, missing encounter replies, lost signal (4.3)
    approach: str = "discard"  # or "waypoint" (4.3.2)
    ping_interval_s: float = 2.0
    missed_acks: int = 2
    lost_signal_s: float = 3.0
    waypoint_patience_s: float = 60.0
    bfs_timeout_s: float = 10.0
    power_step_db: float = 10.0
    power_max_db: float = 120.0
    dt_s: float = 0.3

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        uuv_id: int,
        p_thres_db: float,
        p_e_db: float,
        sensor_offsets: np.ndarray,
    ) -> AgentParams:
        m, c, f = scenario.motion, scenario.channel, scenario.faults
        offsets = np.array(sensor_offsets, dtype=float)  # this agent's own copy, read-only
        offsets.flags.writeable = False
        return cls(
            uuv_id=uuv_id,
            fleet=range(scenario.fleet.n_uuvs),
            root=scenario.fleet.root_id,
            p0_db=scenario.signal.p0_db,
            p_thres_db=p_thres_db,
            p_e_db=p_e_db,
            sensor_offsets=offsets,
            s_max_m_s=m.s_max_m_s,
            beta=m.beta,
            neighbour_samples=scenario.fleet.neighbour_samples,
            encounter_timeout_s=m.encounter_timeout_s,
            ack_timeout_s=c.ack_timeout_s,
            max_retries=c.max_retries,
            backtrack_memory=m.backtrack_memory,
            unreliable_channel=scenario.protocol.repeat_reports,
            detect_faults=f.detection,
            approach=f.approach,
            ping_interval_s=f.ping_interval_s,
            missed_acks=f.missed_acks,
            lost_signal_s=f.lost_signal_s,
            waypoint_patience_s=f.waypoint_patience_s,
            bfs_timeout_s=f.bfs_timeout_s,
            power_step_db=f.power_step_db,
            power_max_db=f.power_max_db,
            dt_s=m.dt_s,
        )


class UUVAgent:
    """A UUV's onboard software (Algorithms 1 and 2 of the paper)."""

    def __init__(
        self,
        env: simpy.Environment,
        params: AgentParams,
        body: Body,
        modem: Modem,
        telemetry: Telemetry,
    ) -> None:
        """``env`` is this UUV's own SimPy environment (in a simulation its queue holds
        only this agent's events); ``body``, ``modem`` and ``telemetry`` are its own
        handles (docs/architecture.md, "Sealed ports")."""
        self.env = env
        self.params = params
        self.id = params.uuv_id
        self.body = body
        self.modem = modem
        self.telemetry = telemetry
        self.epoch = 0
        self.root = params.root
        self.p0_db = params.p0_db
        self.faulty: frozenset[int] = frozenset()
        self.waypoints: frozenset[int] = frozenset()
        self.p0_of: dict[int, float] = {}  # last emission power heard from each UUV
        self.gradient = GradientEstimator(params.sensor_offsets, params.beta, params.s_max_m_s)
        self.bfs_broadcasts = 0
        self.encounter_retries = 0
        self._last_request_unanswered = False
        self.probe_rounds = 0
        self.alive = True
        self._reset_tree()
        self.receiver = env.process(self._receive())
        self.pilot = env.process(self._pilot())

    # ------------------------------------------------------------ tree state
    def _reset_tree(self) -> None:
        """Forget the tree of the previous epoch (Algorithm 1 starts over)."""
        self.heard: dict[int, float] = {}  # neighbour candidates: mean P above P_thres
        self.discovered = False
        self.buffer: list[Message] = []  # messages that arrived during discovery
        self.hops: float = 0 if self.is_root else INF
        self.parent: int | None = None
        self.path: tuple[int, ...] = ()  # ancestors from the parent up to the root
        self.children: set[int] = set()
        self.pending: set[int] = set()  # neighbours yet to answer my hop count
        self.reports: dict[int, frozenset[int]] = {}
        self.descendants: frozenset[int] = frozenset()
        self._reported: frozenset[int] | None = None
        self._broadcast_version = 0
        self._retries_left = 0
        self.tree_complete = False
        self.started = self.env.event()
        self.encountered: set[int] = set()  # descendants that have encountered me
        self._released = self.env.event()
        self._encounter_reply: simpy.Event | None = None
        self.arrived = False
        self._ping_missed: dict[int, int] = {}
        self._ping_seq = 0
        self.met_waypoints: frozenset[int] = frozenset()  # static faulty UUVs I passed

    @property
    def is_root(self) -> bool:
        return self.id == self.root

    @property
    def is_leaf(self) -> bool:
        return not self.children

    @property
    def wait_list(self) -> frozenset[int]:
        """Descendants that must encounter me before I move (waypoints excluded, 4.3.2)."""
        return self.descendants - self.waypoints - self.faulty

    def p_e_for(self, emitter: int) -> float:
        """Encounter threshold for an emitter at its current power (section 4.3)."""
        return self.params.p_e_db + self.p0_of.get(emitter, self.params.p0_db) - self.params.p0_db

    def _msg(self, cls, to: int | None = None, **fields) -> Message:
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
        }
        while True:
            msg = yield self.modem.inbox.get()
            if not self.alive:
                continue
            self.p0_of[msg.sender] = msg.p0_db
            if msg.epoch < self.epoch and not isinstance(msg, Stop):
                continue  # a message of an abandoned tree
            handlers[type(msg)](msg)

    def _pilot(self):
        """Pilot process: discovery, tree, wait for descendants, visit the path."""
        while True:
            try:
                epoch = self.epoch
                yield from self._one_epoch()
                if self.epoch == epoch:
                    yield self.env.event()  # done: stand still until a rebuild interrupts
            except simpy.Interrupt:
                self.body.halt()
                if not self.alive:
                    return

    def _one_epoch(self):
        yield from self._discover()
        if self.params.detect_faults and not self.is_root:
            timer = self.env.timeout(self.params.bfs_timeout_s)
            epoch = self.epoch
            timer.callbacks.append(lambda _ev: self._check_isolated(epoch))
        yield self.started
        if self.params.detect_faults:
            self.env.process(self._ping_children(self.epoch))
        if not self.wait_list <= self.encountered:
            yield self._released
        if self.is_root:
            self.telemetry.emit("rendezvous", self.id, epoch=self.epoch)
            return
        epoch = self.epoch
        for target in self.path:
            yield from self._visit(target)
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
        }
        self.discovered = True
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
            timer = self.env.timeout(self.params.ack_timeout_s)
            timer.callbacks.append(lambda _ev: self._retry_hops(version, epoch))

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
        if not self.discovered:
            self.buffer.append(msg)
            return
        n = msg.sender
        mutual = n in self.heard and self.id in msg.heard
        if not mutual:
            if self.id in msg.heard:
                self._send(ParentAck, to=n, accept=False)  # n waits for my answer
            return
        if msg.path and msg.path[0] == self.id:
            return  # my child's own flood: its parent acknowledgement already answered
        if msg.hops + 1 < self.hops:  # eq 9 improves: n becomes my parent
            old = self.parent
            self.hops = msg.hops + 1
            self.parent = n
            self.path = (n, *msg.path)
            if old is not None and old != n:
                self._send(ParentAck, to=old, accept=False)  # leave the old parent
            self._send(ParentAck, to=n, accept=True)
            self._reported = None
            self._broadcast_hops()
        elif n == self.parent:
            self._send(ParentAck, to=n, accept=True)  # a repeated flood from my parent
        else:
            self._send(ParentAck, to=n, accept=False)
        self._check_complete()

    def _on_parent_ack(self, msg: ParentAck) -> None:
        if msg.to != self.id:
            return
        n = msg.sender
        self.pending.discard(n)
        if msg.accept:
            self.children.add(n)
        else:
            self.children.discard(n)
            self.reports.pop(n, None)
        self._check_complete()

    def _on_subtree_report(self, msg: SubtreeReport) -> None:
        if msg.to != self.id:
            return
        self.children.add(msg.sender)
        self.reports[msg.sender] = msg.descendants
        if not msg.waypoints <= self.waypoints:  # a static faulty descendant (4.3.2)
            self._add_waypoints(msg.waypoints)
        self._check_complete()

    def _add_waypoints(self, waypoints: frozenset[int]) -> None:
        """Static faulty UUVs in my subtree: not waited for, and my ancestors told, so
        that no one above waits for a UUV that cannot move (4.3.2)."""
        new_children = (waypoints - self.waypoints) & self.children
        self.waypoints = self.waypoints | waypoints
        for child in sorted(new_children):
            self._watch_waypoint_subtree(child, self.epoch)
        if self.parent is not None and self.started.triggered:
            self._send(
                SubtreeReport, to=self.parent, descendants=self.descendants,
                waypoints=self.waypoints,
            )  # fmt: skip
        self._maybe_release()

    def _check_complete(self) -> None:
        """Convergecast: report my subtree once every neighbour answered and every child
        reported; the root then knows the tree is complete and floods start."""
        if not self.discovered or self.hops == INF or self.pending:
            return
        if any(c not in self.reports for c in self.children):
            return
        desc = set(self.children)
        for sub in self.reports.values():
            desc |= sub
        self.descendants = frozenset(desc)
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
        self._send(SubtreeReport, to=self.parent, descendants=self.descendants)
        left = self.params.max_retries if retries_left is None else retries_left
        if self.params.unreliable_channel and left > 0:
            epoch, parent = self.epoch, self.parent
            timer = self.env.timeout(self.params.ack_timeout_s)

            def again(_ev, epoch=epoch, parent=parent, left=left):
                if epoch == self.epoch and parent == self.parent and not self.started.triggered:
                    self._send_report(left - 1)

            timer.callbacks.append(again)

    # ------------------------------------------------------------ Algorithm 2
    def _start(self) -> None:
        if not self.started.triggered:
            self.started.succeed()
            self._send(Start)
            if self.params.unreliable_channel:  # no acks for a flood: repeat it
                epoch = self.epoch
                for k in range(1, self.params.max_retries + 1):
                    timer = self.env.timeout(k * self.params.ack_timeout_s)
                    timer.callbacks.append(
                        lambda _ev, epoch=epoch: self._send(Start) if epoch == self.epoch else None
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

    def _visit(self, target: int):
        """Follow the gradient of ``target``'s signal until a confirmed encounter (4.4).

        The onboard autopilot (:mod:`uuvnet.robot.autopilot`) follows it, eqs 10-17,
        while the pilot sleeps; it wakes the pilot when the target's reading exceeds P_e
        (ask for the encounter) or when the target is lost. Lost target (model §4): when a
        target heard on this visit goes silent (behind an obstacle), retrace this visit's
        commanded moves in reverse until it is heard again. When it was never heard (a
        hand-over point in the shadow of an obstacle) or the moves are used up, search
        locally: short out-and-back probes along body axes.
        """
        p = self.params
        self.body.target = target
        law = AutopilotLaw.from_offsets(p.sensor_offsets, p.beta, p.s_max_m_s, p.backtrack_memory)
        moves: deque[tuple[tuple[float, ...], float]] = deque(maxlen=law.memory)
        wanted = (target,)
        step = self.gradient.step
        heard = False  # heard on this visit
        unanswered = 0  # encounter requests in a row with no reply
        follow = True  # hand the autopilot control until its next wake
        while True:
            if follow:
                wake = yield self.body.autopilot(target, self.p_e_for(target), law)
                moves.extend(wake.moves)
                heard = heard or wake.readings is not None
                readings = None if wake.reason == "lost" else wake.readings
                follow = False
            else:
                yield self.body.sense(wanted)
                readings = self.body.latest.get(target)
            if readings is None:
                if moves:
                    (dx, dy, dz), s = moves.pop()
                    self.body.command((-dx, -dy, -dz), s)
                    continue
                self.body.halt()
                if heard and p.detect_faults:
                    # back where it was last heard: silent for lost_signal_s means dead
                    readings = yield from self._listen(target, p.lost_signal_s)
                    if readings is None:
                        self._fault_detected(target, "lost_signal", beacon=False)
                        return
                else:
                    readings = yield from self._probe_search(target)
                    if readings is None:
                        if p.detect_faults and self.probe_rounds >= 2:
                            self._fault_detected(target, "lost_signal", beacon=False)
                            return
                        continue
            heard = True
            p_e = self.p_e_for(target)
            direction, s, p_mean = step(readings, p_e)  # eqs 6, 10-17
            if p_mean > p_e and target in self.waypoints:
                self.body.halt()  # a static faulty UUV: reached as a waypoint (4.3.2)
                self.met_waypoints = self.met_waypoints | {target}
                self.telemetry.emit("encounter", self.id, target=target, waypoint=True)
                return
            if p_mean > p_e:
                self.body.halt()
                confirmed = yield from self._request_encounter(target)
                if confirmed:
                    self.telemetry.emit("encounter", self.id, target=target)
                    return
                unanswered = unanswered + 1 if self._last_request_unanswered else 0
                if p.detect_faults and unanswered >= p.missed_acks:
                    # its beacon is on but it does not answer: a static faulty UUV
                    self._fault_detected(target, "no_encounter_reply", beacon=True)
                    return
                follow = True
                continue
            self.body.command(direction, s)
            moves.append((direction, s))
            follow = True

    def _probe_search(self, target: int):
        """Out-and-back probes of growing length along the six body axes until the target
        is heard; returns its readings, or None after one full round (then try again)."""
        offsets = self.params.sensor_offsets
        axes = offsets / np.linalg.norm(offsets, axis=1, keepdims=True)
        probe_speed = 0.5 * self.params.s_max_m_s
        for ticks in (2, 4, 8):
            for axis in axes.tolist():
                back = tuple(-x for x in axis)
                for direction in (tuple(axis), back):  # out, then back to where we were
                    self.body.command(direction, probe_speed)
                    for _ in range(ticks):
                        yield self.body.sense((target,))
                        readings = self.body.latest.get(target)
                        if readings is not None:
                            self.body.halt()
                            return readings
        self.body.halt()
        self.probe_rounds += 1
        return None

    def _request_encounter(self, target: int):
        """Ask the target to confirm the encounter (both sides above P_e)."""
        self._encounter_reply = reply = self.env.event()
        self._send(EncounterRequest, to=target, waypoints=self.met_waypoints)
        timeout = self.env.timeout(self.params.encounter_timeout_s)
        yield reply | timeout
        self._encounter_reply = None
        self._last_request_unanswered = not reply.triggered
        if reply.triggered:
            return bool(reply.value)
        self.encounter_retries += 1
        return False

    def _listen(self, target: int, seconds: float):
        """Stand still and sense ``target`` for ``seconds``; its readings or None."""
        for _ in range(max(1, round(seconds / self.params.dt_s))):
            yield self.body.sense((target,))
            readings = self.body.latest.get(target)
            if readings is not None:
                return readings
        return None

    # ------------------------------------------------------------ fault detection
    def _ping_children(self, epoch: int):
        """Ping the descendants I still wait for (children, and others I can hear);
        ``missed_acks`` pings in a row without an acknowledgement mean faulty (4.3.1)."""
        p = self.params
        while self.epoch == epoch and self.alive and not self._released.triggered:
            # my children, and any descendant I still wait for whose beacon I hear (one
            # that broke after it passed a UUV below me sits where it broke)
            yield self.body.sense(None)
            if self.epoch != epoch:
                return
            # heard above P_thres: a detection near the floor may be noise (model §2),
            # not a UUV the modem can reach
            p_thres = self.params.p_thres_db
            heard = {e for e, v in self.body.latest.items() if float(v.mean()) > p_thres}
            pending = self.wait_list - self.encountered
            waiting = sorted((pending & self.children) | (pending & heard))
            for c in waiting:
                missed = self._ping_missed.get(c, -1) + 1  # -1: nothing outstanding yet
                self._ping_missed[c] = missed
                if missed >= p.missed_acks:
                    yield self.body.sense((c,))  # is its beacon still on?
                    if self.epoch != epoch:
                        return
                    beacon = c in self.body.latest
                    self._fault_detected(c, "missed_ping_acks", beacon=beacon)
                    if self.epoch != epoch:
                        return
                    continue
                self._ping_seq += 1
                self._send(Ping, to=c, seq=self._ping_seq)
            yield self.env.timeout(p.ping_interval_s)

    def _on_ping_ack(self, msg: PingAck) -> None:
        if msg.to == self.id:
            self._ping_missed[msg.sender] = -1

    def _watch_waypoint_subtree(self, child: int, epoch: int):
        """Decision (the paper is silent): the healthy UUVs below a static faulty child
        come through it, but a faulty UUV below it whose own parent is faulty is detected
        by no one. Wait for the child's subtree while its members keep arriving; after
        ``waypoint_patience_s`` without an arrival from it, stop waiting for the rest."""
        members = set(self.reports.get(child, frozenset()))
        patience = self.params.waypoint_patience_s

        def watch():
            seen = len(members & self.encountered)
            while self.epoch == epoch and not self._released.triggered:
                yield self.env.timeout(patience)
                now = len(members & self.encountered)
                if self.epoch != epoch or self._released.triggered:
                    return
                if now == seen:  # no one from that subtree for patience seconds
                    missing = frozenset(members - self.encountered - self.waypoints)
                    if missing:
                        self.telemetry.emit(
                            "fault_detected", self.id, faulty=sorted(missing), how="patience"
                        )
                        self._add_waypoints(missing)
                    return
                seen = now

        self.env.process(watch())

    def _check_isolated(self, epoch: int) -> None:
        """No hop count within ``bfs_timeout_s`` of discovery: I am not in the tree. Raise
        my power one step and flood a stop at that power, so the whole fleet rebuilds
        with a longer range (section 4.3; the merge keeps the highest power)."""
        if epoch != self.epoch or self.hops < INF or not self.alive:
            return
        p = self.params
        power = min(self.p0_db + p.power_step_db, p.power_max_db)
        if power <= self.p0_db:
            return  # already at the maximum: stay where I am
        self.telemetry.emit("power_raised", self.id, p0_db=power, epoch=self.epoch + 1)
        self.initiate_stop("not in the tree", power_db=power)

    def _fault_detected(self, faulty: int, how: str, beacon: bool) -> None:
        """Local detection (4.3): use a static faulty UUV as a waypoint (4.3.2), or
        discard it and rebuild the tree without it (4.3.1)."""
        if faulty in self.faulty or faulty in self.waypoints:
            return
        self.telemetry.emit("fault_detected", self.id, faulty=faulty, how=how)
        if self.params.approach == "waypoint" and beacon and faulty != self.root:
            self.met_waypoints = self.met_waypoints | {faulty}
            self._add_waypoints(frozenset({faulty}))
            return
        new_root = self.id if faulty == self.root else None
        self.initiate_stop(f"{how} of u{faulty}", faulty=frozenset({faulty}), root=new_root)

    def _on_encounter_request(self, msg: EncounterRequest) -> None:
        if msg.to == self.id:  # measure the mover at the next tick, then answer
            mover = msg.sender
            news = msg.waypoints - self.waypoints - {self.id}
            if news and self.params.detect_faults:
                self._add_waypoints(frozenset(news))
            self.body.sense((mover,)).callbacks.append(lambda _ev: self._confirm_encounter(mover))

    def _confirm_encounter(self, mover: int) -> None:
        if not self.alive:
            return
        readings = self.body.latest.get(mover)
        ok = readings is not None and float(readings.mean()) > self.p_e_for(mover)
        self._send(EncounterReply, to=mover, confirmed=ok)
        if ok:
            self.encountered.add(mover)
            self._maybe_release()

    def _on_encounter_reply(self, msg: EncounterReply) -> None:
        reply = self._encounter_reply
        if msg.to == self.id and reply is not None and not reply.triggered:
            reply.succeed(msg.confirmed)

    # ------------------------------------------------------------ rebuild and faults
    def initiate_stop(
        self,
        reason: str,
        faulty: frozenset[int] = frozenset(),
        root: int | None = None,
        power_db: float | None = None,
    ) -> None:
        """Flood stop and rebuild the tree (section 4.3): a new epoch begins here."""
        stop = Stop(
            sender=self.id,
            epoch=self.epoch + 1,
            p0_db=self.p0_db,
            root=self.root if root is None else root,
            faulty=self.faulty | faulty,
            waypoints=self.waypoints,
            power_db=self.p0_db if power_db is None else power_db,
            reason=reason,
        )
        self.telemetry.emit("stop", self.id, epoch=stop.epoch, reason=reason)
        self._adopt(stop)

    def _on_stop(self, msg: Stop) -> None:
        """Adopt a newer stop; merge one that knows something I do not (two UUVs may flood
        stops at once): union of faulty UUVs and waypoints, the higher power, the lowest
        proposed healthy root, under a new epoch. Merging only grows, so it converges."""
        faulty = self.faulty | msg.faulty
        waypoints = self.waypoints | msg.waypoints
        power = max(self.p0_db, msg.power_db)
        roots = [r for r in (self.root, msg.root) if r not in faulty]
        root = min(roots) if roots else min(msg.root, self.root)
        merged = (faulty, waypoints, power, root)
        if merged == (msg.faulty, msg.waypoints, msg.power_db, msg.root):
            if msg.epoch > self.epoch:
                self._adopt(msg)  # newer, and nothing of mine is missing from it
            return
        mine = (self.faulty, self.waypoints, self.p0_db, self.root)
        if merged == mine and msg.epoch <= self.epoch:
            return  # old news: its sender will get mine from my own flood
        epoch = max(self.epoch, msg.epoch) + 1
        self._adopt(replace(msg, epoch=epoch, root=root, faulty=faulty, waypoints=waypoints,
                            power_db=power))  # fmt: skip

    def _adopt(self, stop: Stop) -> None:
        """Join the new epoch: forward the stop, halt, and restart Algorithm 1."""
        self.epoch = stop.epoch
        self.root = stop.root
        self.faulty = stop.faulty
        self.waypoints = stop.waypoints
        if stop.power_db != self.p0_db:
            self.p0_db = stop.power_db
            self.body.set_power(stop.power_db)
        if self.alive:  # forward the flood as my own message
            self.modem.send(replace(stop, sender=self.id, p0_db=self.p0_db))
        self.body.halt()
        self.body.target = None
        self._reset_tree()
        if self.pilot.is_alive and self.pilot is not self.env.active_process:
            self.pilot.interrupt("rebuild")

    def _on_ping(self, msg: Ping) -> None:
        if msg.to == self.id:
            self._send(PingAck, to=msg.sender, seq=msg.seq)

    def crash(self) -> None:
        """Hardware failure: the software stops (no motion, no messages, no replies)."""
        self.alive = False
        self.body.halt()
        self.body.target = None
        if self.pilot.is_alive and self.pilot is not self.env.active_process:
            self.pilot.interrupt("crash")
