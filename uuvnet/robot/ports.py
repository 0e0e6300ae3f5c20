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


class Actuators:
    """The fleet's commands in arrays, one row per UUV: what the body handles write and
    the world reads each tick in one vectorised pass (no per-UUV loop)."""

    __slots__ = ("speed", "direction", "p0_db", "target")

    def __init__(self, n: int, p0_db: float) -> None:
        self.speed = np.zeros(n)
        self.direction = np.zeros((n, 3))
        self.p0_db = np.full(n, float(p0_db))
        self.target = np.full(n, -1, dtype=np.int64)  # telemetry: pilot's target, -1 none


class Body:
    """Sensor and actuator port of one UUV.

    ``sense`` queues a request for the world's next tick and returns the event of that
    tick; once it has fired, :attr:`latest` holds the readings of the requested emitters
    that the UUV can hear (line of sight clear, above the detection floor). ``None`` asks
    for every emitter it can hear (neighbour discovery). Several requests made before one
    tick share that tick's sample.
    """

    __slots__ = ("uuv_id", "_clock", "_requests", "_act", "latest")

    def __init__(
        self,
        clock: SenseClock,
        uuv_id: int,
        requests: list,
        p0_db: float,
        actuators: Actuators | None = None,
    ) -> None:
        self.uuv_id = uuv_id
        self._clock = clock
        self._requests = requests  # shared queue of (uuv_id, emitters)
        # this UUV's row of the fleet's command arrays (its own one-row set if alone)
        self._act = Actuators(uuv_id + 1, p0_db) if actuators is None else actuators
        self._act.p0_db[uuv_id] = p0_db
        self.latest: Readings = {}

    @property
    def speed(self) -> float:
        return float(self._act.speed[self.uuv_id])

    @property
    def direction(self) -> np.ndarray:
        return self._act.direction[self.uuv_id]

    @property
    def p0_db(self) -> float:
        return float(self._act.p0_db[self.uuv_id])

    @property
    def target(self) -> int | None:
        """Telemetry only: the path node the pilot is tracking (None: none)."""
        t = int(self._act.target[self.uuv_id])
        return None if t < 0 else t

    @target.setter
    def target(self, value: int | None) -> None:
        self._act.target[self.uuv_id] = -1 if value is None else int(value)

    def sense(self, emitters: Iterable[int] | None = None) -> simpy.Event:
        """Ask for one sample of the six sensors for ``emitters`` at the next tick."""
        self._requests.append((self.uuv_id, None if emitters is None else tuple(emitters)))
        return self._clock.event

    def reading(self, emitter: int) -> np.ndarray | None:
        """The six readings of ``emitter`` from the last sample, or None if not heard."""
        return self.latest.get(emitter)

    def command(self, direction_body, speed: float) -> None:
        """Move along a body-frame direction at ``speed`` m/s from the next tick on (eq 8)."""
        self._act.direction[self.uuv_id] = direction_body  # the world reads it each tick
        self._act.speed[self.uuv_id] = float(speed)

    def halt(self) -> None:
        """Stand still."""
        self._act.speed[self.uuv_id] = 0.0

    def set_power(self, p0_db: float) -> None:
        """Change the emission power P0 of this UUV's beacon (section 4.3)."""
        self._act.p0_db[self.uuv_id] = float(p0_db)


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
