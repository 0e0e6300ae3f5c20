"""The medium: who hears whom in the world now, and how loud each beacon is (model §2-3, 5).

A :class:`Medium` holds no truth of its own: it reads the world's (positions, each UUV's
clearance and last move, the beacon powers set through the bodies, the obstacles, the
signal model and the detection floor) and answers the channel's
:class:`~uuvnet.acoustics.channel.Medium` protocol: ``audience`` (cached until the world
next moves, :meth:`Medium.moved`), ``reach`` (the same rule for one pair, the unicast
fast path), ``power_db`` and ``positions``. Its line-of-sight test (``los_blocked``) is
the one the world's sensing pass, the audience and the run's checks all ask; with static
obstacles it caches each pair until either end moves (a pair whose segment lies in an
obstacle-free ball around one end is not tested at all).
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import repeat
from typing import Protocol

import numpy as np
from scipy.spatial import cKDTree

from uuvnet.physics.links import heard
from uuvnet.physics.obstacles import ObstacleField
from uuvnet.physics.signal import SignalModel
from uuvnet.robot.ports import Body

#: line-of-sight cache code of a pair never tested (tick -2: older than any move)
_LOS_MISSING = -4


class Truth(Protocol):
    """What the medium reads of the world. It writes only ``p0``: the beacon power it
    reads from a body (:meth:`Medium.power_db`)."""

    n: int
    ticks: int
    positions: np.ndarray
    clearance: np.ndarray  # a lower bound of each UUV's distance to the obstacles
    last_moved: np.ndarray  # tick each UUV last moved
    p0: np.ndarray
    bodies: Sequence[Body]
    box: np.ndarray
    obstacles: ObstacleField
    signal: SignalModel
    detect_floor_db: float

    def kdtree(self) -> cKDTree: ...


class Medium:
    """Who hears whom in ``world``: the channel's medium."""

    def __init__(self, world: Truth) -> None:
        self._world = world
        self._moving_obstacles = bool(world.obstacles.moving)
        self._audience: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}
        self._los: dict[int, int] = {}  # pair key -> 2 * tick tested + blocked
        self._diagonal = float(np.linalg.norm(world.box)) + 1.0
        self._ranges: dict[tuple[float, float], float] = {}  # hearing_range per (floor, p0)

    @property
    def positions(self) -> np.ndarray:
        """Medium protocol: the world's positions (N, 3) now."""
        return self._world.positions

    def moved(self) -> None:
        """The world moved (its motion step): every audience is forgotten. Line-of-sight
        entries need no clearing: each is checked against the ends' last moves."""
        self._audience.clear()

    # ------------------------------------------------------------ line of sight
    def los_blocked(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Is the segment between UUVs i and j blocked? Cached for pairs that have not
        moved since they were last tested (static obstacles only)."""
        w = self._world
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        if self._moving_obstacles:
            return w.obstacles.segment_blocked(w.positions[i], w.positions[j])
        out = np.zeros(len(i), dtype=bool)
        # a segment shorter than either end's clearance lies in an obstacle-free ball
        d = np.linalg.norm(w.positions[i] - w.positions[j], axis=1)
        need = d > np.maximum(w.clearance[i], w.clearance[j])
        if need.all():
            return self._los_cached(i, j)
        if need.any():
            out[need] = self._los_cached(i[need], j[need])
        return out

    def _los_cached(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Cache lookups by pair; an entry is valid if neither end moved since it was made.

        An entry is one int, ``2 * tick tested + blocked``, so a whole batch is looked up
        and checked without a Python loop (a missing pair reads as tick -2, never valid:
        ``last_moved`` starts at -1)."""
        w = self._world
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        keys = (lo * w.n + hi).tolist()
        since = np.maximum(w.last_moved[lo], w.last_moved[hi])
        cache = self._los
        codes = np.fromiter(map(cache.get, keys, repeat(_LOS_MISSING)), np.int64, len(keys))
        out = (codes & 1).astype(bool)
        todo = np.flatnonzero((codes >> 1) < since)
        if todo.size:
            pos = w.positions
            fresh = w.obstacles.segment_blocked(pos[lo[todo]], pos[hi[todo]])
            out[todo] = fresh
            codes = (2 * w.ticks + fresh.astype(np.int64)).tolist()
            cache.update(zip([keys[k] for k in todo.tolist()], codes, strict=True))
        return out

    def _los_pair(self, i: int, j: int) -> bool:
        """:meth:`_los_cached` for one pair of distinct UUVs, on plain ints (the same
        cache entries, tested and stored the same way)."""
        w = self._world
        lo, hi = (i, j) if i < j else (j, i)
        key = lo * w.n + hi
        moved = max(int(w.last_moved[lo]), int(w.last_moved[hi]))
        code = self._los.get(key, _LOS_MISSING)
        if code >> 1 >= moved:
            return bool(code & 1)
        p = w.positions
        fresh = bool(w.obstacles.segment_blocked(p[lo : lo + 1], p[hi : hi + 1])[0])
        self._los[key] = 2 * w.ticks + fresh
        return fresh

    # ------------------------------------------------------------ hearing
    def hearing_range(self, floor_db: float, p0_db: float) -> float:
        """Largest distance at which an emitter of power p0 is above ``floor_db``, capped
        at the box diagonal (SignalModel.range_for_power caches the solve)."""
        key = (floor_db, p0_db)
        r = self._ranges.get(key)
        if r is None:
            r = min(self._world.signal.range_for_power(floor_db, p0_db), self._diagonal)
            self._ranges[key] = r
        return r

    def power_db(self, sender: int) -> float:
        """Medium protocol: ``sender``'s beacon power now, from its body (set_power)."""
        w = self._world
        p = w.bodies[sender].p0_db
        if p != w.p0[sender]:
            w.p0[sender] = p
        return float(w.p0[sender])

    def audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        """Medium protocol: who hears ``sender`` now (LOS clear, above the detection floor).

        Cached until the next motion: a UUV answering several messages between two
        ticks is heard by the same UUVs each time.
        """
        key = (sender, p0_db)
        hit = self._audience.get(key)
        if hit is None:
            hit = self._audience[key] = self._compute_audience(sender, p0_db)
        return hit

    def reach(self, sender: int, receiver: int, p0_db: float) -> float | None:
        """Distance from sender to receiver if the receiver is in the sender's audience.

        The same rule as :meth:`audience` for one pair (the channel's unicast fast path).
        """
        if receiver == sender:
            return None
        w = self._world
        a, b = w.positions[sender].tolist(), w.positions[receiver].tolist()
        d = ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2) ** 0.5
        # physics.links.heard for one pair: the range (cached per power; no distance in
        # the box exceeds the diagonal cap), then the noise-free power
        floor = w.detect_floor_db
        if d > self.hearing_range(floor, p0_db) or w.signal.mean_power(d, p0_db) < floor:
            return None
        free = max(w.clearance[sender], w.clearance[receiver])
        if d <= free:
            return d  # the segment lies in an obstacle-free ball
        if self._moving_obstacles or d - free < 1e-9:
            # los_blocked's own distance may round to the other side of the ball test
            blocked = self.los_blocked(np.array([sender]), np.array([receiver]))[0]
        else:
            blocked = self._los_pair(sender, receiver)
        return None if blocked else d

    def _compute_audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        w = self._world
        floor = w.detect_floor_db
        r = self.hearing_range(floor, p0_db)
        ids = np.asarray(w.kdtree().query_ball_point(w.positions[sender], r), dtype=int)
        ids = ids[ids != sender]
        if ids.size == 0:
            return ids, np.zeros(0)
        ids.sort()
        d = np.linalg.norm(w.positions[ids] - w.positions[sender], axis=1)
        ok = heard(w.signal, d, p0_db, floor)
        ids, d = ids[ok], d[ok]
        if ids.size:
            clear = ~self.los_blocked(np.full(ids.size, sender), ids)
            ids, d = ids[clear], d[clear]
        return ids, d
