"""The agent's only view of its own body: a sensor and actuator port (Mesa-style split).

A :class:`Body` is owned by the world but holds none of the world's state: it queues
sense requests for the world's next tick and exposes the latest commanded body-frame
direction, speed and emission power. The agent sees intensity readings in its body frame
and nothing else; the world rotates commands by the true attitude (eq 16).
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
import simpy

Readings = dict[int, np.ndarray]  # emitter id -> six sensor intensities (dB), body frame


class SenseClock:
    """The world's next sampling instant, shared by every body: one SimPy event per tick
    for all the UUVs that asked to sense (not one event each)."""

    __slots__ = ("event",)

    def __init__(self, env: simpy.Environment) -> None:
        self.event = env.event()


class Body:
    """Sensor and actuator port of one UUV.

    ``sense`` queues a request for the world's next tick and returns the event of that
    tick; once it has fired, :attr:`latest` holds the readings of the requested emitters
    that the UUV can hear (line of sight clear, above the detection floor). ``None`` asks
    for every emitter it can hear (neighbour discovery). Several requests made before one
    tick share that tick's sample.
    """

    __slots__ = ("uuv_id", "_clock", "_requests", "direction", "speed", "p0_db", "target", "latest")

    def __init__(self, clock: SenseClock, uuv_id: int, requests: list, p0_db: float) -> None:
        self.uuv_id = uuv_id
        self._clock = clock
        self._requests = requests  # shared queue of (uuv_id, emitters)
        self.direction: tuple[float, float, float] | np.ndarray = (0.0, 0.0, 0.0)
        self.speed = 0.0
        self.p0_db = p0_db
        self.target: int | None = None  # telemetry only: what the pilot is tracking
        self.latest: Readings = {}

    def sense(self, emitters: Iterable[int] | None = None) -> simpy.Event:
        """Ask for one sample of the six sensors for ``emitters`` at the next tick."""
        self._requests.append((self.uuv_id, None if emitters is None else tuple(emitters)))
        return self._clock.event

    def reading(self, emitter: int) -> np.ndarray | None:
        """The six readings of ``emitter`` from the last sample, or None if not heard."""
        return self.latest.get(emitter)

    def command(self, direction_body, speed: float) -> None:
        """Move along a body-frame direction at ``speed`` m/s from the next tick on (eq 8)."""
        self.direction = direction_body  # any 3-sequence; the world reads it each tick
        self.speed = float(speed)

    def halt(self) -> None:
        """Stand still."""
        self.speed = 0.0

    def set_power(self, p0_db: float) -> None:
        """Change the emission power P0 of this UUV's beacon (section 4.3)."""
        self.p0_db = float(p0_db)


class Telemetry:
    """What an agent reports about itself (events), queued for the simulation to read.

    It holds a list and a wake-up event, not a callback, so an agent that reports
    events still holds no reference to anything outside its own ports.
    """

    __slots__ = ("_env", "pending", "_wake")

    def __init__(self, env: simpy.Environment) -> None:
        self._env = env
        self.pending: list[tuple[float, str, int | None, dict]] = []
        self._wake = env.event()

    def emit(self, kind: str, uuv: int | None, **data) -> None:
        """Queue one event at the current simulation time."""
        self.pending.append((self._env.now, kind, uuv, data))
        if not self._wake.triggered:
            self._wake.succeed()

    def wait(self) -> simpy.Event:
        """Event that fires when something has been emitted (for the simulation)."""
        return self._wake

    def drain(self) -> list[tuple[float, str, int | None, dict]]:
        out, self.pending = self.pending, []
        self._wake = self._env.event()
        return out
