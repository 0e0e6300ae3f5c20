"""What a UUV's program asks of whatever runs it: plain request objects, no runtime.

An agent's activities (its journey, its receiver, its membership loop, ...) are generators
that ``yield`` one of these and resume with its answer; a driver (``uuvnet.sim.drivers``:
SimPy in simulated time, asyncio in virtual or real time) carries the requests out. The
agent never holds the driver, its clock or its queue: what it cannot yield (a timer, a new
activity, an interrupt, a fired :class:`Signal`) it appends to its own :class:`Effects`,
which the driver takes after each step, as it takes the modem's outbox
(docs/architecture.md, "One program, two drivers").

The vocabulary:

=====================  ==================================================  ===============
request                what the activity waits for                          resumes with
=====================  ==================================================  ===============
``Sleep(s)``           ``s`` seconds                                        None
``SENSE``              the next sample of the sensors (``Body.sense``)      None (read
                                                                            ``Body.latest``)
``AUTOPILOT``             the onboard autopilot's wake (``Body.autopilot``)     its ``Wake``
``Receive(kinds, s)``  a message of these kinds (any: None), at most ``s``   the message, or
                       seconds (None: for ever)                             None on timeout
a :class:`Signal`      the signal to fire (at once if it has)               its value
``FirstOf(a, b, ..)``  the first of several of the above                    (index, value)
=====================  ==================================================  ===============
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from typing import Any

__all__ = [
    "AUTOPILOT",
    "RECEIVE",
    "SENSE",
    "Activity",
    "Clock",
    "Effects",
    "FirstOf",
    "Interrupted",
    "Receive",
    "Signal",
    "Sleep",
]


class Sleep(float):
    """Wait this many seconds (a float: making one costs no Python call)."""

    __slots__ = ()


class _Marker:
    """A request without parameters (its parameters live on the body)."""

    __slots__ = ("name",)

    def __init__(self, name: str) -> None:
        self.name = name

    def __repr__(self) -> str:
        return self.name


#: Wait for the next sample of the sensors asked for with ``Body.sense``.
SENSE = _Marker("SENSE")
#: Wait for the onboard autopilot handed over with ``Body.autopilot`` to wake me.
AUTOPILOT = _Marker("AUTOPILOT")


class Receive:
    """Wait for the next message of ``kinds`` (message classes; None: any) for at most
    ``timeout_s`` seconds (None: for ever); resumes with the message, or None."""

    __slots__ = ("kinds", "timeout_s")

    def __init__(self, kinds: tuple[type, ...] | None = None, timeout_s: float | None = None):
        self.kinds = kinds
        self.timeout_s = timeout_s

    def wants(self, msg: object) -> bool:
        return self.kinds is None or isinstance(msg, self.kinds)


#: Wait for the next message of any kind, for ever.
RECEIVE = Receive()


class FirstOf:
    """Wait for the first of several requests; resumes with (its index, its answer)."""

    __slots__ = ("requests",)

    def __init__(self, *requests: object) -> None:
        self.requests = requests


class Clock:
    """The time as the agent last saw it (s): the driver sets it before each step."""

    __slots__ = ("now",)

    def __init__(self, now: float = 0.0) -> None:
        self.now = now


Activity = Generator[Any, Any, Any]

# what an agent asks the driver to do after its step, in the order asked
AFTER, SPAWN, FIRE, INTERRUPT = range(4)


class Effects(list):
    """An agent's own list of what it asked for during a step (the driver takes them).

    ``after(s, fn)`` calls ``fn()`` ``s`` seconds from now; ``spawn(gen)`` starts an
    activity; ``interrupt(gen, cause)`` throws :class:`Interrupted` into a waiting
    activity; a :class:`Signal` fired appends itself. Only this agent's objects are here.
    """

    __slots__ = ()

    def after(self, seconds: float, fn: Callable[[], object]) -> None:
        self.append((AFTER, seconds, fn))

    def spawn(self, activity: Activity) -> None:
        self.append((SPAWN, activity, None))

    def interrupt(self, activity: Activity, cause: str) -> None:
        self.append((INTERRUPT, activity, cause))


class Signal:
    """A one-shot flag of the agent's own (the tree started, the wait list cleared, a
    reply arrived); an activity that yields it resumes once it has fired."""

    __slots__ = ("triggered", "value", "_effects")

    def __init__(self, effects: Effects) -> None:
        self.triggered = False
        self.value: Any = None
        self._effects = effects

    def succeed(self, value: Any = None) -> None:
        """Fire (once): every activity waiting on it resumes with ``value``."""
        if self.triggered:
            raise RuntimeError("a Signal fires once")
        self.triggered = True
        self.value = value
        self._effects.append((FIRE, self, None))


class Interrupted(Exception):  # noqa: N818 (the paper's event, as SimPy names it)
    """Thrown into an activity that another part of the agent interrupted."""

    @property
    def cause(self) -> object:
        return self.args[0] if self.args else None
