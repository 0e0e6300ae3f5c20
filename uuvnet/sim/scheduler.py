"""One clock, several event queues: every agent runs in its own SimPy environment.

A SimPy environment's queue holds every scheduled event and, through their callbacks,
every process waiting on them; an agent holding a shared environment could walk from it
to the world, the channel and the other agents. So each UUV gets its own
:class:`LocalEnvironment` (its queue holds only its own events), truth (world, channel,
simulation) gets another, and a :class:`Scheduler` steps them in time order on one
shared :class:`Clock` (docs/architecture.md, "Sealed ports").

Truth code that schedules into an agent's environment (a sense tick, a delivery, a
crash) calls :meth:`Scheduler.wake` for it; after each step of an agent's environment the
scheduler runs that UUV's hook (the simulation drains its outbox and telemetry there,
at the instant of the send).
"""

from __future__ import annotations

from collections.abc import Callable
from heapq import heappop, heappush
from itertools import count

import simpy


class Clock:
    """The simulated time shared by all environments of one run (a float, nothing else)."""

    __slots__ = ("now",)

    def __init__(self, now: float = 0.0) -> None:
        self.now = now


class LocalEnvironment(simpy.Environment):
    """A SimPy environment with its own event queue whose ``now`` is a shared clock."""

    def __init__(self, clock: Clock) -> None:
        self._clock = clock
        super().__init__(clock.now)

    @property
    def _now(self) -> float:  # type: ignore[override]
        return self._clock.now

    @_now.setter
    def _now(self, t: float) -> None:
        self._clock.now = t


class Scheduler:
    """Steps several :class:`LocalEnvironment` in global time order.

    Environment 0 is truth's; :meth:`environment` adds one per agent. At equal times the
    environments are stepped in the order they were woken (deterministic for a seed);
    inside one environment SimPy's own order (priority, then scheduling order) holds.
    """

    def __init__(self) -> None:
        self.clock = Clock()
        self.envs: list[LocalEnvironment] = [LocalEnvironment(self.clock)]
        self.hooks: list[Callable[[], None] | None] = [None]
        self._heap: list[tuple[float, int, int]] = []
        self._seq = count()

    @property
    def truth(self) -> LocalEnvironment:
        """The environment of the world, the channel and the simulation."""
        return self.envs[0]

    def environment(self, after_step: Callable[[], None] | None = None) -> LocalEnvironment:
        """A new environment (for one agent); ``after_step`` runs after each of its steps."""
        env = LocalEnvironment(self.clock)
        self.envs.append(env)
        self.hooks.append(after_step)
        return env

    def wake(self, index: int) -> None:
        """Environment ``index`` may have a new earliest event: enter it in the order."""
        queue = self.envs[index]._queue
        if queue:
            heappush(self._heap, (queue[0][0], next(self._seq), index))

    def waker(self, offset: int) -> Callable[[int], None]:
        """A function ``f(i)`` doing ``wake(i + offset)`` with no call in between (the
        world and the channel wake agents hundreds of thousands of times a run)."""
        heap, envs, seq = self._heap, self.envs, self._seq

        def wake(i: int) -> None:
            index = i + offset
            queue = envs[index]._queue
            if queue:
                heappush(heap, (queue[0][0], next(seq), index))

        return wake

    def run(self, until: float, stop: simpy.Event | None = None) -> None:
        """Step every environment in time order up to ``until`` (s), or until ``stop``
        has been triggered; the clock ends at ``until`` when the run went that far."""
        heap = self._heap
        envs = self.envs
        hooks = self.hooks
        for index in range(len(envs)):
            self.wake(index)
        while heap:
            t, _, index = heappop(heap)
            queue = envs[index]._queue
            if not queue or queue[0][0] != t:
                continue  # stale: this environment's earliest event changed since
            if t > until:
                heappush(heap, (t, next(self._seq), index))
                break
            envs[index].step()
            hook = hooks[index]
            if hook is not None:
                hook()
            if queue:
                heappush(heap, (queue[0][0], next(self._seq), index))
            if stop is not None and stop.triggered:
                return
        if self.clock.now < until:
            self.clock.now = until
