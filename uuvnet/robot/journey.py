"""Algorithm 2's motion (section 4.4): the walk up the path, the visit of each ancestor
(follow its gradient, backtrack, listen, search, ask for the encounter) and the target's
side of an encounter (watch the mover, confirm).

A :class:`Journey` holds a narrow handle on its agent (:class:`JourneyHost`: the state
the tree and the epoch decide, the sends, the waypoint book) and on its
:class:`~uuvnet.robot.detector.Detector` (suspicions, claims). Its activities are
generators of requests (:mod:`uuvnet.robot.requests`), as the agent's are; timers and
spawns go through the agent's own :class:`~uuvnet.robot.requests.Effects`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from uuvnet.robot.detector import Detector
from uuvnet.robot.membership import Membership
from uuvnet.robot.messages import EncounterReply, EncounterRequest
from uuvnet.robot.params import AgentParams
from uuvnet.robot.ports import Body, Telemetry
from uuvnet.robot.requests import Clock, Effects, FirstOf, Signal
from uuvnet.robot.steering import Backtrack, Steering
from uuvnet.robot.tree import TreeState
from uuvnet.robot.waypoints import WaypointBook

__all__ = ["Journey", "JourneyHost"]


class JourneyHost(Protocol):
    """What the journey reads of its agent (``UUVAgent`` satisfies it)."""

    id: int
    params: AgentParams
    body: Body
    telemetry: Telemetry
    clock: Clock
    effects: Effects
    steering: Steering
    autopilot_law: Any  # handed to Body.autopilot as it is
    members: Membership
    loss: Any  # LossMeter: what my exchanges showed of the channel's losses
    book: WaypointBook
    tree: TreeState
    epoch: int
    root: int
    alive: bool
    encounters: int
    encounter_requests: int
    encountered: set[int]
    reported_faulty: frozenset[int]

    def p_e_for(self, emitter: int) -> float: ...
    def _send(self, cls: type, to: int | None = None, **fields: Any) -> None: ...
    def _is_waypoint(self, member: int) -> bool: ...
    def _wp_claims(self, members: Any) -> frozenset[tuple[int, int]]: ...
    def _learn_waypoints(self, claims: Any, notify: bool = True) -> None: ...
    def _maybe_release(self) -> None: ...


class Journey:
    """The moves of Algorithm 2 and the encounters, on behalf of ``host``."""

    def __init__(self, host: JourneyHost, detector: Detector) -> None:
        self.host = host
        self.detector = detector
        self.params = host.params
        self.body = host.body
        self.telemetry = host.telemetry
        self.clock = host.clock
        self.effects = host.effects
        self.steering = host.steering
        self.autopilot_law = host.autopilot_law
        self.members = host.members
        self.book = host.book
        self.p_e_for: Callable[[int], float] = host.p_e_for
        self._send = host._send
        self._is_waypoint = host._is_waypoint
        self.carry = None  # next target's readings from the tick that confirmed the last
        self.reply: Signal | None = None  # my pending encounter request's reply
        self.watching: set[int] = set()  # movers whose encounter I am confirming

    def new_tree(self) -> None:
        """A new epoch: no request pending, nobody watched, nothing carried."""
        self.reply = None
        self.watching = set()

    def walk(self):
        """Visit every ancestor on my path to the root, then report my arrival."""
        host = self.host
        epoch = host.epoch
        path = host.tree.path
        for k, target in enumerate(path):
            after = path[k + 1] if k + 1 < len(path) else None
            yield from self._visit(target, after)
            if host.epoch != epoch:
                return  # I flooded a stop myself: start over
        self.body.target = None
        self.telemetry.emit("arrived", host.id, root=host.root, epoch=host.epoch)

    def _visit(self, target: int, after: int | None = None):
        """Follow the gradient of ``target``'s signal until a confirmed encounter (4.4).

        The mutual test (model §3: both measurements above ``P_e``, one each): when the
        mover measures ``P > P_e`` (eq 6 against its ``P_e`` for the target, scaled by
        the target's power) it sends one request and keeps applying the gradient law
        (eq 17 gives zero speed above ``P_e``); the target answers from its own next
        reading of the mover (:meth:`_watch_encounter`). On "not yet" the mover asks
        again from its next reading above ``P_e``, a fresh one, never the one it already
        asked from: its latest reading if taken since it asked (while it waited, usually
        in the tick of the target's own reading) and above ``P_e``, else the first one
        above ``P_e`` the autopilot finds. Nothing else enters the decision: the encounter
        timeout only decides when an unanswered request is asked again or counts as
        missed. While waiting the mover also senses
        the next ancestor ``after``, so it steers towards it as soon as the reply arrives.
        The first reading above ``P_e`` of the visit is reported (``encounter_above``):
        the start of ``encounter_ticks`` (model §10).

        Lost target (model §4): when a target detected on this visit goes silent (behind
        an obstacle), retrace this visit's commanded moves in reverse until it is heard
        again. When it was never detected (a hand-over point in the shadow of an
        obstacle) or the moves are used up, search locally (``Steering.search_plan``).
        Silence is never proof of a fault: a target still silent is probed (docs/model.md
        §8) while the search goes on.
        """
        p, host, body, detector = self.params, self.host, self.body, self.detector
        body.target = target
        moves = Backtrack(p.backtrack_memory)
        wanted = (target,) if after is None else (target, after)
        contact = False  # the target's signal was detected on this visit
        unanswered = 0  # encounter requests in a row with no reply
        reply: Signal | None = None
        asked_at = 0.0
        above_seen = False  # a reading above P_e on this visit (reported once)
        asked_in = None  # the sample (Body.latest) current when I last asked
        steered = None  # the readings I last steered from
        fresh = None  # the same, if taken while my request waited and above P_e
        carried, self.carry = self.carry, None
        while True:
            if carried is not None and target in carried:
                readings, carried = carried[target], None
            elif reply is None:
                readings, detected = yield from self._follow(target, moves)
                contact = contact or detected
            else:
                tick = body.sense(wanted)
                sensed = True
                if reply.triggered:
                    yield tick
                else:  # the reply, or the next sample, whichever comes first
                    first, _ = yield FirstOf(tick, reply)
                    sensed = first == 0
                readings = body.latest.get(target)
                if reply.triggered:
                    if reply.value:  # confirmed: my readings of `after` are one tick old
                        got = body.latest.get(after) if after is not None else None
                        self.carry = None if got is None else {after: got}
                        body.halt()  # the next visit commands from the carried reading
                        host.encounters += 1
                        self.telemetry.emit("encounter", host.id, target=target)
                        return
                    reply = None  # "not yet": ask again from my next reading above P_e
                    if not sensed:
                        # my last reading, if taken since I asked and above P_e (or not
                        # steered yet: a sample of this very instant); else the autopilot
                        # takes me to the next one (as the window baseline always did)
                        unseen = body.latest is not asked_in and readings is not steered
                        if (
                            p.encounter_test == "window"
                            or readings is None
                            or not (readings is fresh or unseen)
                        ):
                            continue
                elif self.clock.now - asked_at >= p.encounter_timeout_s:
                    reply = None  # no reply at all
                    self.reply = None
                    unanswered += 1
                    host.loss.unanswered(target)
                    if p.detect_faults and unanswered >= host.loss.need(p.missed_acks):
                        if p.approach == "waypoint" and target != host.root:
                            # the evidence itself: heard above P_e, never answers (4.3.2)
                            detector.fault_detected(target, "encounter", beacon=True)
                        else:
                            detector.raise_suspicion(target, "encounter")
            if readings is None and self._is_waypoint(target):
                body.halt()  # a known static faulty UUV I cannot hear: go on (4.3.2)
                return
            if readings is None:
                back = moves.undo()
                if back is not None:
                    body.command(*back)
                    continue
                body.halt()
                if contact:
                    # back where it was last heard: silent for lost_signal_s, probe it
                    readings = yield from self._listen(target, p.lost_signal_s)
                    if readings is None:
                        if p.detect_faults:
                            detector.raise_suspicion(target, "lost_signal", probe=True)
                        contact = False
                        continue
                else:
                    if p.detect_faults:  # never detected on this visit: probe it as I search
                        detector.raise_suspicion(target, "lost_signal", probe=True)
                    readings = yield from self._search(target)
                    if readings is None:
                        continue
            contact = True
            st = self.steering.steer(readings, self.p_e_for(target))  # eqs 6, 10-17
            if st.above and self._is_waypoint(target):
                body.halt()  # a static faulty UUV: reached as a waypoint (4.3.2)
                # one request, no wait: a UUV wrongly named a waypoint still counts me
                self._request_encounter(target)
                self.reply = None
                self.book.meet((target,), self.members.claim)
                self.telemetry.emit("encounter", host.id, target=target, waypoint=True)
                return
            if st.above and not above_seen:
                above_seen = True  # telemetry only: where encounter_ticks starts
                self.telemetry.emit("encounter_above", host.id, target=target)
            # a reading above P_e taken while my request waits is the one a "not yet"
            # asks again from (fresh: a request never reuses the reading it came from)
            steered, fresh = readings, readings if st.above and reply is not None else None
            if st.above and reply is None:
                reply = self._request_encounter(target)
                asked_at, asked_in = self.clock.now, body.latest
            body.command(st.direction, st.speed)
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
        body = self.body
        for direction, speed, ticks in self.steering.search_plan:  # out, then back
            body.command(direction, speed)
            for _ in range(ticks):
                yield body.sense((target,))
                readings = body.latest.get(target)
                if readings is not None:
                    body.halt()
                    return readings
                if self._is_waypoint(target):
                    body.halt()
                    return None
        body.halt()
        return None

    def _request_encounter(self, target: int) -> Signal:
        """One request "I measure you above P_e"; the signal fires with the reply."""
        host, members = self.host, self.members
        self.reply = reply = Signal(self.effects)
        host.encounter_requests += 1
        claims = members.rows_about(target) + members.own_rows(host.reported_faulty)
        self._send(EncounterRequest, to=target, waypoints=host._wp_claims(self.book.met),
                   claims=claims)  # fmt: skip
        return reply

    def _listen(self, target: int, seconds: float):
        """Stand still and sense ``target`` for ``seconds``; its readings or None."""
        body = self.body
        for _ in range(max(1, round(seconds / self.params.dt_s))):
            yield body.sense((target,))
            readings = body.latest.get(target)
            if readings is not None:
                return readings
        return None

    # ------------------------------------------------------------ the target's side
    def on_encounter_request(self, msg: EncounterRequest) -> None:
        host = self.host
        if msg.to != host.id:
            return
        mover = msg.sender
        self.detector.merge_claims(msg.claims)
        host._learn_waypoints(msg.waypoints)
        self.detector.tell_if_accused(mover)
        if mover not in self.watching:
            self.watching.add(mover)
            self.effects.spawn(self._watch_encounter(mover, host.epoch))

    def _watch_encounter(self, mover: int, epoch: int):
        """The target's half of the mutual test (model §3, §7): my reading of the mover,
        its six-sensor mean (eq 6) against my ``P_e`` for it (scaled by its power).

        ``protocol.encounter_test = "one_reading"`` (the default): my first reading after
        the request arrives decides, above ``P_e`` -> confirmed, below or not detected ->
        "not yet" (the mover asks again from a fresh reading of its own). Nothing in the
        decision depends on timeouts, bit rate or MAC. ``"window"`` (the old baseline):
        sample the mover every tick for up to 3/4 of an encounter timeout and confirm at
        the first reading above ``P_e``, so a longer timeout makes the test looser.
        Either way one answer per request: a repeat of the same mover's request while I
        watch it starts no second watch (:meth:`on_encounter_request`). A confirming
        reading is reported (``encounter_confirmed``), the end of ``encounter_ticks``.
        """
        p, host, body = self.params, self.host, self.body
        ok = False
        if p.encounter_test == "window":
            readings_allowed = max(1, int(0.75 * p.encounter_timeout_s / p.dt_s))
        else:
            readings_allowed = 1
        for _ in range(readings_allowed):
            yield body.sense((mover,))
            if not host.alive or epoch != host.epoch:
                break
            readings = body.latest.get(mover)
            if readings is not None and float(readings.mean()) > self.p_e_for(mover):
                ok = True
                self.telemetry.emit("encounter_confirmed", host.id, mover=mover)
                break
        self.watching.discard(mover)
        if not host.alive or epoch != host.epoch:
            return
        claims = host._wp_claims(self.book.named)
        self._send(EncounterReply, to=mover, confirmed=ok, waypoints=claims,
                   incarnation=self.members.incarnation)  # fmt: skip
        if ok:
            host.encountered.add(mover)
            host._maybe_release()

    def on_encounter_reply(self, msg: EncounterReply) -> None:
        host = self.host
        if msg.to != host.id:
            return
        self.members.alive(msg.sender, msg.incarnation, self.clock.now)
        host.loss.answered(msg.sender)
        self.detector.local_evidence(msg.sender)
        host._learn_waypoints(msg.waypoints)
        reply = self.reply
        if reply is not None and not reply.triggered:
            reply.succeed(msg.confirmed)
