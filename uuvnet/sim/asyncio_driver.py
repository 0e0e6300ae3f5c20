"""The asyncio driver: every UUV an asyncio task, in virtual or in real time.

The run's :class:`AsyncAgenda` keeps the entries that world, channel, simulation and the
UUVs' shells make (``timeout(delay, value).callbacks``, the subset of SimPy that truth
uses, :mod:`uuvnet.sim.agenda`) in the same order as SimPy does: by time, then by the
order they were made. Its dispatcher takes them one at a time:

* an entry made by UUV ``i``'s shell runs in UUV ``i``'s own task (its program's steps,
  timers and deliveries), an entry of the world in the world's task; the dispatcher
  waits until that task has run it, so the tasks see the instants in the same order
  as the SimPy driver, and the two give the same run;
* the channel's entries (arrivals) and the simulation's run in the dispatcher.

Two clocks: *virtual* (the next entry's time is the time: as fast as the machine
allows, the same result as SimPy), and *real time* scaled by ``speed`` (simulated
seconds per wall second): the dispatcher sleeps on the event loop's timers until an
entry is due. Cancelling the run (Ctrl-C) stops it between two entries.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from heapq import heappop, heappush
from itertools import count
from typing import Any


class _Entry:
    """A timer of the agenda: its value, its callbacks and who runs them."""

    __slots__ = ("_value", "callbacks", "owner")

    def __init__(self, value: Any, owner: Any) -> None:
        self._value = value
        self.callbacks: list[Callable[[Any], None]] = []
        self.owner = owner

    @property
    def value(self) -> Any:
        return self._value


class _Done(_Entry):
    """The end of the run: due at the instant it is triggered (as a SimPy event is)."""

    __slots__ = ("_agenda", "triggered")

    def __init__(self, agenda: AsyncAgenda) -> None:
        super().__init__(None, None)
        self._agenda = agenda
        self.triggered = False

    def succeed(self, value: Any = None) -> None:
        if self.triggered:
            raise RuntimeError("the run has already ended")
        self.triggered = True
        self._value = value
        self._agenda._push(0.0, self)


class _View:
    """The agenda as one owner sees it: its entries run in that owner's task."""

    __slots__ = ("_agenda", "owner")

    def __init__(self, agenda: AsyncAgenda, owner: Any) -> None:
        self._agenda = agenda
        self.owner = owner

    @property
    def now(self) -> float:
        return self._agenda._now

    def timeout(self, delay: float, value: Any = None) -> _Entry:
        entry = _Entry(value, self.owner)
        self._agenda._push(delay, entry)
        return entry


class AsyncAgenda:
    """Timers in (time, order made) order, run by :meth:`run` on an asyncio loop."""

    def __init__(self) -> None:
        self._now = 0.0
        self._heap: list[tuple[float, int, _Entry]] = []
        self._seq = count()
        self._tasks: dict[Any, _OwnerTask] = {}

    @property
    def now(self) -> float:
        return self._now

    def _push(self, delay: float, entry: _Entry) -> None:
        if delay < 0:
            raise ValueError(f"negative delay {delay}")
        heappush(self._heap, (self._now + delay, next(self._seq), entry))

    def timeout(self, delay: float, value: Any = None) -> _Entry:
        """An entry ``delay`` seconds from now, run by the dispatcher itself."""
        entry = _Entry(value, None)
        self._push(delay, entry)
        return entry

    def view(self, owner: Any) -> _View:
        """The agenda for ``owner`` (a UUV id, ``"world"``): its entries run in its task."""
        return _View(self, owner)

    def event(self) -> _Done:
        """An entry that is due when it is triggered (the end of the run)."""
        return _Done(self)

    async def run(self, until: _Done, realtime: bool = False, speed: float = 1.0) -> None:
        """Run entries in order until ``until`` is due, in virtual time or (``realtime``)
        at ``speed`` simulated seconds per wall second."""
        if not speed > 0:
            raise ValueError(f"speed must be > 0, got {speed}")
        loop = asyncio.get_running_loop()
        heap = self._heap
        tasks = self._tasks
        wall0, sim0 = loop.time(), self._now
        try:
            while heap:
                t, _, entry = heap[0]
                if realtime and t > self._now:
                    delay = wall0 + (t - sim0) / speed - loop.time()
                    if delay > 0:
                        await asyncio.sleep(delay)  # the loop's timer
                        continue  # (nothing else schedules meanwhile, but look again)
                heappop(heap)
                self._now = t
                owner = entry.owner
                if owner is None:
                    for callback in entry.callbacks:
                        callback(entry)
                else:
                    task = tasks.get(owner)
                    if task is None:
                        task = tasks[owner] = _OwnerTask(loop, owner)
                    await task.run(entry)
                if entry is until:
                    return
        finally:
            for task in tasks.values():
                task.close()
            tasks.clear()


class _OwnerTask:
    """One owner's task (a UUV, the world): runs its entries' callbacks when handed one."""

    __slots__ = ("_loop", "_job", "_done", "task")

    def __init__(self, loop: asyncio.AbstractEventLoop, owner: Any) -> None:
        self._loop = loop
        self._job: asyncio.Future = loop.create_future()
        self._done: asyncio.Future | None = None
        name = f"uuv {owner}" if isinstance(owner, int) else str(owner)
        self.task = loop.create_task(self._main(), name=name)

    async def _main(self) -> None:
        while True:
            entry = await self._job
            self._job = self._loop.create_future()
            done = self._done
            try:
                for callback in entry.callbacks:
                    callback(entry)
            except BaseException as e:  # handed to the dispatcher, which raises it
                done.set_exception(e)
            else:
                done.set_result(None)

    async def run(self, entry: _Entry) -> None:
        """Have the task run ``entry``; return once it has."""
        self._done = done = self._loop.create_future()
        self._job.set_result(entry)
        await done

    def close(self) -> None:
        self.task.cancel()
