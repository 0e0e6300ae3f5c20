"""One UUV's shell: carries out its program's requests (uuvnet.robot.requests) on an agenda.

The agent is a set of activities (generators) that yield plain requests; the shell steps
them and turns each request into an agenda entry whose callback resumes the activity
(a ``Timeout`` with a callback on SimPy: cheaper than resuming a SimPy process), or
parks the activity until the world samples its sensors, its autopilot wakes it, a
message arrives or one of its signals fires. After each step it carries out the
agent's :class:`~uuvnet.robot.requests.Effects` and calls the simulation's hook (body
read, outbox drained, telemetry read) when there is something to read.

Every resumption is an agenda entry, made at the instant its cause happened: an
arrival or a sample does not resume the agent inside the world's or the channel's
callback, so one rule orders everything of one instant, on both drivers. The shell
holds the agent; the agent holds nothing of the shell (its effects are its own list).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from typing import Any

from uuvnet.robot.requests import (
    AFTER,
    AUTOPILOT,
    FIRE,
    INTERRUPT,
    SENSE,
    SPAWN,
    Activity,
    FirstOf,
    Interrupted,
    Receive,
    Signal,
    Sleep,
)
from uuvnet.sim.agenda import Agenda, Entry


class _Throw:
    """An answer that is an interrupt: thrown into the activity as :class:`Interrupted`."""

    __slots__ = ("cause",)

    def __init__(self, cause: object) -> None:
        self.cause = cause


class _Act:
    """One running activity: its generator and the token of its current wait (a wake
    carrying another token is stale: the activity was resumed or interrupted since)."""

    __slots__ = ("gen", "token", "done", "started")

    def __init__(self, gen: Activity) -> None:
        self.gen = gen
        self.token = 0
        self.done = False
        self.started = False


class Shell:
    """Runs one agent's activities on ``agenda``; ``timeout`` makes that UUV's entries
    (``agenda.timeout`` on SimPy; on asyncio, entries run in the UUV's own task)."""

    __slots__ = (
        "uuv", "agent", "_agenda", "timeout", "_after", "_body", "_outbox", "_telemetry",
        "_acts", "_sense", "_follow", "_inbox", "_receivers", "_signals",
    )  # fmt: skip

    def __init__(
        self,
        uuv: int,
        agent: Any,
        agenda: Agenda,
        timeout: Callable[..., Entry],
        after: Callable[[], None],
        outbox: Any,
        telemetry: Any,
    ) -> None:
        self.uuv = uuv
        self.agent = agent
        self._agenda = agenda
        self.timeout = timeout
        self._after = after  # the simulation's hook: read the body, drain outbox, telemetry
        self._body = agent.body
        self._outbox = outbox.items
        self._telemetry = telemetry._queue
        self._acts: dict[Activity, _Act] = {}
        self._sense: list[tuple[_Act, int, int]] = []  # waiting for the next sample
        self._follow: tuple[_Act, int, int] | None = None  # waiting for the autopilot
        self._inbox: deque = deque()  # messages nobody waited for yet
        self._receivers: list[tuple[_Act, int, int, Receive]] = []
        self._signals: dict[Signal, list[tuple[_Act, int, int]]] = {}

    # ------------------------------------------------------------ driver side
    def start(self) -> None:
        """Start every activity the agent declares."""
        for gen in self.agent.activities:
            self._spawn(gen)

    def sensed(self, wake: Any) -> None:
        """The world took this UUV's sample (``wake`` None) or its autopilot woke it."""
        if wake is None:
            waiting, self._sense = self._sense, []
            for act, token, index in waiting:
                if act.token == token:
                    self._resume_at_once(act, token, index, None)
        else:
            waiting = self._follow
            self._follow = None
            if waiting is not None and waiting[0].token == waiting[1]:
                self._resume_at_once(*waiting, wake)

    def deliver(self, msg: Any) -> None:
        """A message arrived: to the first activity waiting for its kind, else queued."""
        receivers = self._receivers
        for k, (act, token, index, req) in enumerate(receivers):
            # Receive.wants, inlined: a delivery's calls are counted (tools/event_costs.py)
            if act.token == token and (req.kinds is None or isinstance(msg, req.kinds)):
                del receivers[k]
                value = msg if index < 0 else (index, msg)
                self.timeout(0.0, (act, token, value)).callbacks.append(self._wake)
                return
        self._inbox.append(msg)

    def call(self, fn: Callable[[], object]) -> None:
        """Run ``fn`` on board now (truth breaking the UUV, a test's trigger), then carry
        out what the agent asked for."""
        self.agent.clock.now = self._agenda.now
        fn()
        self._settle()

    # ------------------------------------------------------------ stepping
    def _resume_at_once(self, act: _Act, token: int, index: int, value: Any) -> None:
        """Resume ``act`` now with ``value`` (as ``(index, value)`` inside a FirstOf)."""
        answer = value if index < 0 else (index, value)
        self.timeout(0.0, (act, token, answer)).callbacks.append(self._wake)

    def _wake(self, entry: Any) -> None:
        """Resume an activity (an entry's value: activity, token, answer) until it waits
        for something that has not happened yet; then carry out what it asked for."""
        act, token, value = entry._value
        if act.token != token:
            return  # stale: resumed by another branch, or interrupted, since
        act.token = token + 1
        agent = self.agent
        agent.clock.now = self._agenda._now
        agent.active = gen = act.gen
        act.started = True
        try:
            while True:
                if value.__class__ is _Throw:
                    req = gen.throw(Interrupted(value.cause))
                else:
                    req = gen.send(value)
                if req.__class__ is Sleep:
                    self.timeout(req, (act, act.token, None)).callbacks.append(self._wake)
                    break
                done, value = self._wait(act, req, -1)
                if not done:
                    break
        except StopIteration:
            act.done = True
            self._acts.pop(gen, None)
        finally:
            agent.active = None
        if agent.effects:
            self._carry_out()
        if self._body.changed or self._outbox or self._telemetry:
            self._after()

    def _timer(self, entry: Any) -> None:
        self.agent.clock.now = self._agenda._now
        entry._value()
        self._settle()

    def _wait(self, act: _Act, req: Any, index: int) -> tuple[bool, Any]:
        """Park ``act`` on ``req``; (True, answer) when the answer is already there."""
        token = act.token
        if req is SENSE:
            self._sense.append((act, token, index))
        elif req is AUTOPILOT:
            self._follow = (act, token, index)
        elif req.__class__ is Signal:
            if req.triggered:
                return True, req.value
            self._signals.setdefault(req, []).append((act, token, index))
        elif req.__class__ is Receive:
            inbox = self._inbox
            for k, msg in enumerate(inbox):
                if req.wants(msg):
                    del inbox[k]
                    return True, msg
            receivers = self._receivers
            if len(receivers) > 4:  # drop the waits that went stale
                receivers[:] = [r for r in receivers if r[0].token == r[1]]
            receivers.append((act, token, index, req))
            if req.timeout_s is not None:
                value = None if index < 0 else (index, None)
                self.timeout(req.timeout_s, (act, token, value)).callbacks.append(self._wake)
        elif req.__class__ is Sleep:  # inside a FirstOf
            self.timeout(req, (act, token, (index, None))).callbacks.append(self._wake)
        elif req.__class__ is FirstOf:
            if index >= 0:
                raise TypeError(f"u{self.uuv}: a FirstOf inside a FirstOf")
            for k, sub in enumerate(req.requests):
                done, value = self._wait(act, sub, k)
                if done:
                    act.token += 1  # the other branches are stale now
                    return True, (k, value)
        else:
            raise TypeError(f"u{self.uuv}: {req!r} is not a request (uuvnet.robot.requests)")
        return False, None

    def _spawn(self, gen: Activity) -> None:
        act = self._acts[gen] = _Act(gen)
        self.timeout(0.0, (act, 0, None)).callbacks.append(self._wake)

    def _settle(self) -> None:
        if self.agent.effects:
            self._carry_out()
        if self._body.changed or self._outbox or self._telemetry:
            self._after()

    def _carry_out(self) -> None:
        """The agent's effects, in the order it asked for them."""
        effects = self.agent.effects
        items = effects[:]
        effects.clear()
        timeout = self.timeout
        for kind, a, b in items:
            if kind == AFTER:
                timeout(a, b).callbacks.append(self._timer)
            elif kind == FIRE:
                for act, token, index in self._signals.pop(a, ()):
                    if act.token == token:
                        self._resume_at_once(act, token, index, a.value)
            elif kind == SPAWN:
                self._spawn(a)
            elif kind == INTERRUPT:
                act = self._acts.get(a)
                if act is not None and not act.done:
                    act.token += 1  # whatever it waited for no longer resumes it
                    # interrupted before its first step: it starts afresh (nothing to undo)
                    value = _Throw(b) if act.started else None
                    timeout(0.0, (act, act.token, value)).callbacks.append(self._wake)
