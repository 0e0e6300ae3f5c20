"""The fleet-wide autopilot pass: every engaged UUV's onboard autopilot, one row each.

A UUV hands its body an autopilot (:meth:`~uuvnet.robot.ports.Body.autopilot`); the world
copies it into a row here (:meth:`Autopilots.engage`) and each tick runs
:func:`~uuvnet.robot.autopilot.step_rows` over the engaged rows at once
(:meth:`Autopilots.tick`): it commands the followers in the world's arrays and halts and
wakes the others. The rows are truth's side, like positions: no body holds any of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

from uuvnet.robot.autopilot import FOLLOW, LOST, REASONS, Wake, step_rows
from uuvnet.robot.ports import Body, Engagement

#: move-log slots of the autopilots at the start (the pool doubles when they are taken)
INITIAL_LOG_SLOTS = 64


class Fleet(Protocol):
    """What the autopilot pass reads and commands of the world: the tick, each UUV's
    commanded speed and body-frame direction, and the bodies it hands control back to."""

    ticks: int
    speed: np.ndarray
    direction: np.ndarray
    bodies: Sequence[Body]


class Autopilots:
    """Truth's copy of every engaged UUV's onboard autopilot, one row per UUV.

    A row holds what that UUV handed its body (target, P_e, law, budget) and the
    autopilot's own state (moves commanded since engaging, in a log slot held while it
    is engaged, and last readings); the tick runs
    :func:`~uuvnet.robot.autopilot.step_rows` over the engaged rows at once. No body holds
    any of these arrays: a wake hands back copies.
    """

    def __init__(self, n: int, k: int, memory: int) -> None:
        self.on = np.zeros(n, dtype=bool)
        self.target = np.zeros(n, dtype=np.int64)
        self.p_e = np.zeros(n)
        self.pinv = np.zeros((n, 3, k))
        self.row_sums = np.zeros((n, 3))
        self.beta = np.zeros(n)
        self.s_max = np.zeros(n)
        self.budget = np.full(n, -1, dtype=np.int64)  # moves left; -1 unlimited
        self.memory = np.ones(n, dtype=np.int64)
        self.ticks = np.zeros(n, dtype=np.int64)
        self.last = np.zeros((n, k))
        self.has_last = np.zeros(n, dtype=bool)
        self.last_tick = np.full(n, -1, dtype=np.int64)  # tick of ``last`` (instrumentation)
        self.size = max(int(memory), 1)  # ring length of the move logs
        # Move logs live in slots held only while a UUV is engaged (a ring of
        # backtrack_memory moves is 64 kB: one per UUV was 640 MB at 10,000 UUVs);
        # the pool doubles when every slot is taken.
        self.slot = np.full(n, -1, dtype=np.int64)
        self._free: list[int] = list(range(min(n, INITIAL_LOG_SLOTS)))[::-1]
        self.log_dir = np.zeros((len(self._free), self.size, 3))
        self.log_speed = np.zeros((len(self._free), self.size))
        self.log_count = np.zeros(n, dtype=np.int64)
        self.log_head = np.zeros(n, dtype=np.int64)

    def engaged(self) -> np.ndarray:
        return np.flatnonzero(self.on)

    def engage(self, uuv: int, e: Engagement) -> None:
        law = e.law
        if law.memory > self.size:
            self._grow(law.memory)
        self.on[uuv] = True
        if self.slot[uuv] < 0:
            self._take_slot(uuv)
        self.target[uuv] = e.target
        self.p_e[uuv] = e.p_e_db
        self.pinv[uuv] = law.pinv
        self.row_sums[uuv] = law.row_sums
        self.beta[uuv] = law.beta
        self.s_max[uuv] = law.s_max
        self.budget[uuv] = -1 if e.budget is None else max(int(e.budget), 0)
        self.memory[uuv] = law.memory
        self.ticks[uuv] = 0
        self.has_last[uuv] = False
        self.log_count[uuv] = 0
        self.log_head[uuv] = 0

    def disengage(self, uuv: int) -> None:
        if self.on[uuv]:
            self.on[uuv] = False
            self._release_slot(uuv)

    def _take_slot(self, uuv: int) -> None:
        if not self._free:  # every slot taken: double the pool (at most one per UUV)
            k = len(self.log_dir)
            more = min(k, len(self.on) - k)
            self.log_dir = np.concatenate([self.log_dir, np.zeros((more, self.size, 3))])
            self.log_speed = np.concatenate([self.log_speed, np.zeros((more, self.size))])
            self._free = list(range(k + more - 1, k - 1, -1))
        self.slot[uuv] = self._free.pop()

    def _release_slot(self, uuv: int) -> None:
        self._free.append(int(self.slot[uuv]))
        self.slot[uuv] = -1

    def _grow(self, size: int) -> None:
        """Longer move logs: re-lay every log oldest first."""
        k = len(self.log_dir)
        log_dir, log_speed = np.zeros((k, size, 3)), np.zeros((k, size))
        for uuv in np.flatnonzero((self.slot >= 0) & (self.log_count > 0)).tolist():
            idx = self._log_index(uuv)
            slot = int(self.slot[uuv])
            log_dir[slot, : idx.size] = self.log_dir[slot, idx]
            log_speed[slot, : idx.size] = self.log_speed[slot, idx]
            self.log_head[uuv] = idx.size % size
        self.size, self.log_dir, self.log_speed = size, log_dir, log_speed

    def _log_index(self, uuv: int) -> np.ndarray:
        c = int(self.log_count[uuv])
        return (int(self.log_head[uuv]) - c + np.arange(c)) % self.size

    def tick(
        self, world: Fleet, rows: np.ndarray, at: np.ndarray, readings: np.ndarray,
        detected: np.ndarray,
    ) -> list[tuple[int, Wake]]:  # fmt: skip
        """One autopilot pass: ``rows`` engaged UUVs, ``at`` their target's sample row in
        ``readings`` (-1: not sampled). Commands the followers, logs their moves, halts
        the others and returns their (uuv, Wake)."""
        seen = at >= 0
        det = seen.copy()
        det[seen] = detected[at[seen]]
        r = np.zeros((rows.size, readings.shape[1]))
        r[seen] = readings[at[seen]]
        code, heading, s, _ = step_rows(
            r, det, self.p_e[rows], self.pinv[rows], self.row_sums[rows], self.beta[rows],
            self.s_max[rows], self.budget[rows],
        )  # fmt: skip
        self.last[rows[det]] = r[det]
        self.has_last[rows[det]] = True
        self.last_tick[rows[det]] = world.ticks
        follow = code == FOLLOW
        f = rows[follow]
        world.direction[f] = heading[follow]
        world.speed[f] = s[follow]
        head = self.log_head[f]
        slots = self.slot[f]
        self.log_dir[slots, head] = heading[follow]
        self.log_speed[slots, head] = s[follow]
        self.log_head[f] = (head + 1) % self.size
        self.log_count[f] = np.minimum(self.log_count[f] + 1, self.memory[f])
        self.ticks[f] += 1
        self.budget[f] -= self.budget[f] > 0
        out: list[tuple[int, Wake]] = []
        if follow.all():
            return out
        for k in np.flatnonzero(~follow).tolist():
            uuv = int(rows[k])
            idx = self._log_index(uuv)
            slot = int(self.slot[uuv])
            dirs, speeds = self.log_dir[slot, idx].tolist(), self.log_speed[slot, idx].tolist()
            moves = tuple((tuple(d), v) for d, v in zip(dirs, speeds, strict=True))
            c = int(code[k])
            last = r[k].copy() if c != LOST else (
                self.last[uuv].copy() if self.has_last[uuv] else None
            )  # fmt: skip
            wake = Wake(REASONS[c], last, moves, int(self.ticks[uuv]))
            self.on[uuv] = False
            self._release_slot(uuv)
            world.bodies[uuv].woken()
            world.speed[uuv] = 0.0
            out.append((uuv, wake))
        return out
