"""A UUV's onboard autopilot: follow one emitter's gradient (eqs 10-17) until a wake condition.

The agent engages it through its own :meth:`~uuvnet.robot.ports.Body.autopilot` port with
its target, its P_e and its :class:`AutopilotLaw` (its gains), then sleeps. Every tick the
autopilot takes this UUV's six readings of the target and either commands the eq 16-17
move or wakes the agent with a :class:`Wake`: the target's mean reading exceeds P_e
(``reached``), the target was not detected this tick (``lost``) or the tick budget is
spent (``budget``). The world runs the autopilots of all engaged UUVs in one vectorised
pass (:func:`step_rows`), where row r is computed from UUV r's own readings, P_e, gains
and budget only (tests/robot/test_autopilot.py perturbs the other rows).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuvnet.physics.gradient import follow_rows, pseudo_inverse

__all__ = ["BUDGET", "FOLLOW", "LOST", "REACHED", "REASONS", "AutopilotLaw", "Wake", "step_rows"]

#: per-row outcome codes of :func:`step_rows`
FOLLOW, REACHED, LOST, BUDGET = 0, 1, 2, 3
#: the wake reason of each code (FOLLOW does not wake)
REASONS = {REACHED: "reached", LOST: "lost", BUDGET: "budget"}

Move = tuple[tuple[float, float, float], float]  # (unit body-frame direction, speed m/s)


@dataclass(frozen=True, slots=True, eq=False)
class AutopilotLaw:
    """One UUV's controller constants: its sensor layout's pseudo-inverse (eq 15), the
    eq 17 gain and top speed, and how many commanded moves it remembers for backtracking."""

    pinv: NDArray[np.float64]  # (3, K), this UUV's own read-only copy
    row_sums: NDArray[np.float64]  # (3,)
    beta: float
    s_max: float
    memory: int

    @classmethod
    def from_offsets(
        cls, offsets: ArrayLike, beta: float, s_max: float, memory: int
    ) -> AutopilotLaw:
        pinv = np.array(pseudo_inverse(offsets), dtype=float)  # a copy, not the cache's
        sums = pinv.sum(axis=1)
        for a in (pinv, sums):
            a.flags.writeable = False
        return cls(pinv, sums, float(beta), float(s_max), max(int(memory), 1))


@dataclass(frozen=True, slots=True)
class Wake:
    """Why the autopilot handed control back, and what the agent needs to go on.

    ``readings``: the target's six readings of this tick (reached, budget) or of the last
    tick it was detected (lost; None if never); ``moves``: the moves commanded since
    engaging, oldest first, at most ``memory`` of them; ``ticks``: ticks followed.
    """

    reason: str
    readings: NDArray[np.float64] | None
    moves: tuple[Move, ...]
    ticks: int


def step_rows(
    readings: ArrayLike,
    detected: ArrayLike,
    p_e_db: ArrayLike,
    pinv: ArrayLike,
    row_sums: ArrayLike,
    beta: ArrayLike,
    s_max: ArrayLike,
    budget_left: ArrayLike,
) -> tuple[NDArray[np.int8], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """One tick of k autopilots: outcome code, heading (k, 3), speed (k,), P(u_i) (k,).

    Row r: not ``detected`` -> LOST; mean reading above P_e -> REACHED; no budget left
    (``budget_left`` 0; negative means unlimited) -> BUDGET; else FOLLOW with the eq 16-17
    command. Rows of undetected targets may hold any readings; they are ignored.
    """
    detected = np.asarray(detected, dtype=bool)
    heading, s, p_mean = follow_rows(readings, pinv, row_sums, p_e_db, beta, s_max)
    code = np.full(len(detected), FOLLOW, dtype=np.int8)
    code[np.asarray(budget_left) == 0] = BUDGET
    code[p_mean > np.asarray(p_e_db, dtype=float)] = REACHED
    code[~detected] = LOST
    return code, heading, s, p_mean
