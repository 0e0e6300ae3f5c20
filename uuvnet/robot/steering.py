"""Algorithm 2's steering for one UUV: the gradient law towards the current target, the
lost-target memory and the local search for a target never heard (section 4.4;
docs/model.md §4, §7).

Runtime-free: no body, no clock. The agent senses, commands the body and decides about
encounters; it asks its :class:`Steering` where to go from a target's readings. (The same
law run by the body, tick by tick, is the onboard autopilot: :mod:`uuvnet.robot.autopilot`.)
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from uuvnet.physics.gradient import GradientEstimator

Direction = tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Steer:
    """One tick of the gradient law: where to go, how fast, and the target's mean power."""

    direction: Direction
    speed: float
    p_mean: float
    above: bool  # p_mean > P_e: stand still and ask for the encounter (eq 17)


class Backtrack:
    """The lost-target rule's memory (model §4): the last commanded moves of this visit,
    to be retraced in reverse when the target goes silent behind an obstacle."""

    def __init__(self, memory: int) -> None:
        self.moves: deque[tuple[Direction, float]] = deque(maxlen=max(memory, 1))

    def record(self, direction: Direction, speed: float) -> None:
        if speed > 0:
            self.moves.append((direction, speed))

    def undo(self) -> tuple[Direction, float] | None:
        """The most recent move not yet undone, reversed; None once used up."""
        if not self.moves:
            return None
        direction, speed = self.moves.pop()
        return tuple(-x for x in direction), speed

    def __len__(self) -> int:
        return len(self.moves)


def search_plan(
    sensor_offsets: np.ndarray, s_max: float, lengths: tuple[int, ...] = (2, 4, 8)
) -> list[tuple[Direction, float, int]]:
    """The local search: out-and-back sweeps of growing length (ticks) along the six body
    axes at half the top speed, as (direction, speed, ticks) legs; each out leg is followed
    by its way back, so a full round ends where it started."""
    axes = sensor_offsets / np.linalg.norm(sensor_offsets, axis=1, keepdims=True)
    speed = 0.5 * s_max
    legs = []
    for ticks in lengths:
        for axis in axes.tolist():
            out = tuple(axis)
            legs.append((out, speed, ticks))
            legs.append((tuple(-x for x in out), speed, ticks))
    return legs


class Steering:
    """Steering from readings: the gradient estimate and speed law (eqs 6, 10-17)."""

    def __init__(self, sensor_offsets: np.ndarray, beta: float, s_max: float) -> None:
        self.gradient = GradientEstimator(sensor_offsets, beta, s_max)
        self.search_plan = search_plan(sensor_offsets, s_max)

    def steer(self, readings: np.ndarray, p_e_db: float) -> Steer:
        """One tick towards the emitter whose six readings these are."""
        direction, speed, p_mean = self.gradient.step(readings, p_e_db)
        return Steer(tuple(direction), float(speed), float(p_mean), p_mean > p_e_db)
