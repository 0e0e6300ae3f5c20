"""An agent's only handles on the outside: its body (sensors, actuators) and its telemetry.

Every handle belongs to one UUV and holds nothing shared with other UUVs or with the
world. A :class:`Body` queues this UUV's own sense request for the world's next tick,
exposes the latest commanded body-frame direction, speed and emission power, and takes
this UUV's onboard autopilot; the world reads the bodies that changed (an agent never
sees another UUV's request) and rotates commands by the true attitude (eq 16). A
:class:`Telemetry` handle only appends this UUV's events; the simulation reads them through a
:class:`TelemetryFeed` that no agent holds.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable
from typing import NamedTuple

import numpy as np

from uuvnet.robot.autopilot import AutopilotLaw
from uuvnet.robot.requests import AUTOPILOT, SENSE, Clock, _Marker

Readings = dict[int, np.ndarray]  # emitter id -> six sensor intensities (dB), body frame

TelemetryRecord = tuple[float, str, int, dict]  # (time, kind, uuv, data)


class Body:
    """Sensor and actuator port of one UUV.

    ``sense`` queues a request for the world's next tick and returns the request to yield
    (:data:`~uuvnet.robot.requests.SENSE`); once the activity resumes, :attr:`latest`
    holds the readings of the requested emitters that the UUV detected.
    ``None`` asks for every emitter it can detect (neighbour discovery). Requests made
    before one tick are merged and share that tick's sample.

    ``autopilot`` hands the body this UUV's onboard autopilot (:mod:`uuvnet.robot.autopilot`)
    and returns the request to yield for its wake
    (:data:`~uuvnet.robot.requests.AUTOPILOT`); a later ``command`` or ``halt`` takes
    control back.
    Every change marks the body for the world's next look (:meth:`World.sync_body`), so
    the world reads only bodies that changed.
    """

    __slots__ = (
        "uuv_id", "_wanted", "_asked", "direction", "speed", "p0_db", "_target",
        "latest", "engaged", "_engage", "_following", "changed",
    )  # fmt: skip

    def __init__(self, uuv_id: int, p0_db: float) -> None:
        self.uuv_id = uuv_id
        self._wanted: set[int] | None = set()  # emitters asked for; None = all
        self._asked = False  # a sample is asked for the next tick
        self.direction: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
        self.speed = 0.0
        self.p0_db = float(p0_db)
        self._target: int | None = None
        self.latest: Readings = {}
        self.engaged = False  # the autopilot has control
        self._engage: Engagement | None = None  # handed over, not yet taken by the world
        self._following: int | None = None  # the engaged autopilot's target
        self.changed = True  # something above changed since the world last looked

    @property
    def target(self) -> int | None:
        """Telemetry only: the target of the current visit (what the UUV heads for)."""
        return self._target

    @target.setter
    def target(self, value: int | None) -> None:
        self._target = value
        self.changed = True

    def sense(self, emitters: Iterable[int] | None = None) -> _Marker:
        """Ask for one sample of the six sensors for ``emitters`` at the next tick;
        yield the returned request to wait for it."""
        if not self._asked:
            self._asked = True
            self._wanted = set()
            self.changed = True
        if emitters is None:
            self._wanted = None
        elif self._wanted is not None:
            self._wanted.update(emitters)
        return SENSE

    def reading(self, emitter: int) -> np.ndarray | None:
        """The six readings of ``emitter`` from the last sample, or None if not detected."""
        return self.latest.get(emitter)

    def command(self, direction_body, speed: float) -> None:
        """Move along a body-frame direction at ``speed`` m/s from the next tick on (eq 8)."""
        self._take_back()
        self.direction = direction_body  # any 3-sequence; the world copies it
        self.speed = float(speed)
        self.changed = True

    def halt(self) -> None:
        """Stand still (and take control back from the autopilot)."""
        self._take_back()
        self.speed = 0.0
        self.changed = True

    def _take_back(self) -> None:
        """Disengage the autopilot: the sample of its target it already asked for at the
        next tick is still taken (as a sense request; nobody need read it)."""
        if self.engaged:
            self.engaged = False
            self._engage = None
            if self._following is not None:
                self.sense((self._following,))
        self._following = None

    def autopilot(
        self, target: int, p_e_db: float, law: AutopilotLaw, budget: int | None = None
    ) -> _Marker:
        """From the next tick on, follow ``target``'s gradient with this UUV's ``law``
        (eqs 10-17) until its mean reading exceeds ``p_e_db``, it is not detected in a
        tick, or ``budget`` moves have been made; yield the returned request to sleep
        until then: the activity resumes with the :class:`~uuvnet.robot.autopilot.Wake`.
        The current command stays in force until the first tick's sample."""
        self._engage = Engagement(int(target), float(p_e_db), law, budget)
        self.engaged = True
        self._following = int(target)
        self.changed = True
        return AUTOPILOT

    def set_power(self, p0_db: float) -> None:
        """Change the emission power P0 of this UUV's beacon (section 4.3); the world
        reads it as the emitter's physical state (``Medium.power_db``)."""
        self.p0_db = float(p0_db)
        self.changed = True

    # ------------------------------------------------------------ world side
    def take_request(self) -> tuple[bool, set[int] | None] | None:
        """For the world: this body's pending request (True, emitters or None = all),
        cleared; None when it asked for nothing since the last tick."""
        if not self._asked:
            return None
        self._asked = False
        return True, self._wanted

    def woken(self) -> None:
        """For the world: the autopilot woke the agent and handed control back, halted."""
        self.engaged = False
        self._following = None
        self.speed = 0.0

    def take_engagement(self) -> Engagement | None:
        """For the world: the autopilot handed over since it last looked, cleared."""
        engage, self._engage = self._engage, None
        return engage


class Engagement(NamedTuple):
    """What :meth:`Body.autopilot` hands the world: target, P_e, law, budget."""

    target: int
    p_e_db: float
    law: AutopilotLaw
    budget: int | None


class Telemetry:
    """One UUV's event log: it can only append events about itself.

    It holds its UUV id, its agent's :class:`~uuvnet.robot.requests.Clock` (for the
    time stamp) and its own queue; no callback, no reference to the simulation or to
    other UUVs' events.
    """

    __slots__ = ("uuv_id", "_clock", "_queue")

    def __init__(self, clock: Clock, uuv_id: int) -> None:
        self.uuv_id = uuv_id
        self._clock = clock
        self._queue: deque[TelemetryRecord] = deque()

    def emit(self, kind: str, uuv: int, **data) -> None:
        """Queue one event about this UUV at the current simulation time."""
        if uuv != self.uuv_id:
            raise ValueError(f"telemetry of u{self.uuv_id} cannot report for u{uuv}")
        self._queue.append((self._clock.now, kind, uuv, data))


class TelemetryFeed:
    """The simulation's side of every UUV's telemetry: makes the handles, drains them."""

    __slots__ = ("_handles",)

    def __init__(self) -> None:
        self._handles: dict[int, Telemetry] = {}

    def handle(self, clock: Clock, uuv_id: int) -> Telemetry:
        """A new handle for ``uuv_id`` (give it to that UUV's agent only)."""
        h = self._handles[uuv_id] = Telemetry(clock, uuv_id)
        return h

    def drain(self, uuv_id: int) -> list[TelemetryRecord]:
        """Events ``uuv_id`` emitted since the last drain, oldest first."""
        queue = self._handles[uuv_id]._queue
        if not queue:
            return []
        out = list(queue)
        queue.clear()
        return out
