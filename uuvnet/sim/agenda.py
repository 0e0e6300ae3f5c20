"""The one thing truth asks of a driver: a clock and timers, ordered the same way by both.

World, channel and simulation use only ``agenda.now`` and
``agenda.timeout(delay, value).callbacks.append(fn)`` (``fn(entry)`` runs at ``now +
delay``; ``entry.value`` is ``value``; hot paths read the attributes ``entry._value`` and
``agenda._now``, as SimPy keeps them, to save a property call per event). A
:class:`simpy.Environment` is such an agenda
(a ``Timeout`` with a callback, SimPy's cheapest event); so is the asyncio driver's
(:class:`uuvnet.sim.asyncio_driver.AsyncAgenda`). Both run entries in time order and
entries of one instant in the order they were made, which is why the two drivers give
the same run (docs/architecture.md, "One program, two drivers"): no entry is ever made
with another priority (no SimPy process, condition or triggered event in truth code).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol


class Entry(Protocol):
    """A scheduled timer: its value and the callbacks run with it when it is due."""

    callbacks: list[Callable[[Any], None]]

    @property
    def value(self) -> Any: ...


class Agenda(Protocol):
    """A clock with timers (a SimPy environment, or the asyncio driver's agenda)."""

    @property
    def now(self) -> float: ...

    def timeout(self, delay: float, value: Any = None) -> Entry: ...
