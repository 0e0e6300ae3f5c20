"""An agent's only handles on the outside: its body (sensors, actuators) and its telemetry.

Every handle belongs to one UUV and holds nothing shared with other UUVs or with the
world. A :class:`Body` queues this UUV's own sense request for the world's next tick and
exposes the latest commanded body-frame direction, speed and emission power; the world
collects the requests by visiting the bodies it owns (an agent never sees another UUV's
request) and rotates commands by the true attitude (eq 16). A :class:`Telemetry` handle
only appends this UUV's events; the simulation reads them through a
:class:`TelemetryFeed` that no agent holds.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterable

import numpy as np
import simpy

Readings = dict[int, np.ndarray]  # emitter id -> six sensor intensities (dB), body frame

TelemetryRecord = tuple[float, str, int, dict]  # (time, kind, uuv, data)


class Body:
    """Sensor and actuator port of one UUV.

    ``sense`` queues a request for the world's next tick and returns that tick's event
    (this UUV's own event, created in its own environment); once it has fired,
    :attr:`latest` holds the readings of the requested emitters that the UUV detected.
    ``None`` asks for every emitter it can detect (neighbour discovery). Requests made
    before one tick are merged and share that tick's sample.
    """

    __slots__ = (
        "uuv_id", "_env", "_wanted", "_event", "direction", "speed", "p0_db", "target", "latest",
    )  # fmt: skip

    def __init__(self, env: simpy.Environment, uuv_id: int, p0_db: float) -> None:
        self.uuv_id = uuv_id
        self._env = env  # this UUV's own environment (its own event queue)
        self._wanted: set[int] | None = set()  # emitters asked for; None = all
        self._event: simpy.Event | None = None  # the pending tick's event, if asked
        self.direction: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
        self.speed = 0.0
        self.p0_db = float(p0_db)
        self.target: int | None = None  # telemetry only: what the pilot is tracking
        self.latest: Readings = {}

    def sense(self, emitters: Iterable[int] | None = None) -> simpy.Event:
        """Ask for one sample of the six sensors for ``emitters`` at the next tick."""
        if self._event is None:
            self._event = self._env.event()
            self._wanted = set()
        if emitters is None:
            self._wanted = None
        elif self._wanted is not None:
            self._wanted.update(emitters)
        return self._event

    def reading(self, emitter: int) -> np.ndarray | None:
        """The six readings of ``emitter`` from the last sample, or None if not detected."""
        return self.latest.get(emitter)

    def command(self, direction_body, speed: float) -> None:
        """Move along a body-frame direction at ``speed`` m/s from the next tick on (eq 8)."""
        self.direction = direction_body  # any 3-sequence; the world reads it each tick
        self.speed = float(speed)

    def halt(self) -> None:
        """Stand still."""
        self.speed = 0.0

    def set_power(self, p0_db: float) -> None:
        """Change the emission power P0 of this UUV's beacon (section 4.3); the world
        reads it as the emitter's physical state (``Medium.power_db``)."""
        self.p0_db = float(p0_db)

    # ------------------------------------------------------------ world side
    def take_request(self) -> tuple[simpy.Event, set[int] | None] | None:
        """For the world: this body's pending request (event, emitters or None = all),
        cleared; None when it asked for nothing since the last tick."""
        event = self._event
        if event is None:
            return None
        self._event = None
        return event, self._wanted


class Telemetry:
    """One UUV's event log: it can only append events about itself.

    It holds its UUV id, its own environment (for the time stamp) and its own queue;
    no callback, no reference to the simulation or to other UUVs' events.
    """

    __slots__ = ("uuv_id", "_env", "_queue")

    def __init__(self, env: simpy.Environment, uuv_id: int) -> None:
        self.uuv_id = uuv_id
        self._env = env
        self._queue: deque[TelemetryRecord] = deque()

    def emit(self, kind: str, uuv: int, **data) -> None:
        """Queue one event about this UUV at the current simulation time."""
        if uuv != self.uuv_id:
            raise ValueError(f"telemetry of u{self.uuv_id} cannot report for u{uuv}")
        self._queue.append((self._env.now, kind, uuv, data))


class TelemetryFeed:
    """The simulation's side of every UUV's telemetry: makes the handles, drains them."""

    __slots__ = ("_handles",)

    def __init__(self) -> None:
        self._handles: dict[int, Telemetry] = {}

    def handle(self, env: simpy.Environment, uuv_id: int) -> Telemetry:
        """A new handle for ``uuv_id`` (give it to that UUV's agent only)."""
        h = self._handles[uuv_id] = Telemetry(env, uuv_id)
        return h

    def drain(self, uuv_id: int) -> list[TelemetryRecord]:
        """Events ``uuv_id`` emitted since the last drain, oldest first."""
        queue = self._handles[uuv_id]._queue
        if not queue:
            return []
        out = list(queue)
        queue.clear()
        return out
