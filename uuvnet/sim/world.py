"""The world process: owns truth (positions, attitudes, health, obstacles) and ticks it.

Every ``dt`` the world moves each UUV along its commanded body-frame direction rotated by
its true attitude (eqs 8, 16), keeps it out of obstacles with a reactive push-out (section
4.4) and answers every pending sense request in one vectorised pass (eq 5 per sensor,
line-of-sight occlusion). It also implements the channel's :class:`Medium` (who can hear
whom). Agents reach it only through their :class:`~uuvnet.robot.ports.Body` ports.
"""

from __future__ import annotations

from collections.abc import Callable
from itertools import chain

import numpy as np
import simpy
from scipy.spatial import cKDTree

from uuvnet.core.config import Scenario
from uuvnet.core.observe import UUVStatus
from uuvnet.physics.frames import drift_attitudes, rotation, sensor_offsets
from uuvnet.physics.links import heard
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel
from uuvnet.robot.ports import Actuators, Body, SenseClock

TickHook = Callable[[float], None]

#: below this clearance bound (m) a moved UUV's distance to the obstacles is recomputed
CLEARANCE_REFRESH_M = 3.0


class World:
    """Truth of one run and the per-tick physics."""

    def __init__(
        self,
        env: simpy.Environment,
        scenario: Scenario,
        positions: np.ndarray,
        attitudes: np.ndarray,
        obstacles: ObstacleField,
        signal: SignalModel,
        detect_floor_db: float,
        rng: np.random.Generator,
    ) -> None:
        self.env = env
        self.scenario = scenario
        self.n = len(positions)
        self.positions = np.array(positions, dtype=float)
        self.attitudes = np.array(attitudes, dtype=float)
        self.rot = rotation(*self.attitudes.T)
        self.obstacles = obstacles
        self.signal = signal
        self.detect_floor_db = float(detect_floor_db)
        self.rng = rng
        self.dt = scenario.motion.dt_s
        self.s_max = scenario.motion.s_max_m_s
        self.margin = scenario.motion.avoidance_margin_m
        self.box = np.asarray(scenario.workspace.size_m, dtype=float)
        self.offsets = sensor_offsets(scenario.fleet.sensor_dr_m)
        self.drift_rad_s = np.deg2rad(scenario.fleet.attitude_drift_deg_s)
        self.health = np.full(self.n, int(UUVStatus.IDLE))  # IDLE = healthy
        self.moving = np.zeros(self.n, dtype=bool)
        self.p0 = np.full(self.n, scenario.signal.p0_db)
        self.requests: list = []
        self.clock = SenseClock(env)
        # the bodies write their commands into these arrays; the world reads them per tick
        self.actuators = Actuators(self.n, scenario.signal.p0_db)
        self.bodies = [
            Body(self.clock, i, self.requests, scenario.signal.p0_db, self.actuators)
            for i in range(self.n)
        ]
        self.path_length = np.zeros(self.n)
        self.contacts = np.zeros(self.n, dtype=int)
        self.penetrations = 0
        self.tick_hooks: list[TickHook] = []
        self.ticks = 0
        self._tree: cKDTree | None = None
        self.last_moved = np.full(self.n, -1, dtype=np.int64)  # tick each UUV last moved
        self._audience: dict[tuple[int, float], tuple[np.ndarray, np.ndarray]] = {}
        # clearance: distance to the nearest obstacle surface, a free ball around each UUV
        # (spheres only: a mesh distance query per tick would cost more than it saves)
        self._moving_obstacles = bool(obstacles.moving)
        self._use_clearance = all(isinstance(p, SphereSet) for p in obstacles.parts)
        self.clearance = np.zeros(self.n)
        if self._use_clearance and not obstacles.moving:
            self.clearance = np.maximum(obstacles.signed_distance(self.positions), 0.0)
        self._los: dict[int, tuple[bool, int]] = {}  # pair key -> (blocked, tick tested)
        self._diagonal = float(np.linalg.norm(self.box)) + 1.0

    # ----------------------------------------------------------------- queries
    @property
    def emitting(self) -> np.ndarray:
        """UUVs whose beacon is on (healthy or static beacon)."""
        return self.health != int(UUVStatus.DEAD)

    @property
    def healthy(self) -> np.ndarray:
        return self.health == int(UUVStatus.IDLE)

    def kdtree(self) -> cKDTree:
        """k-d tree of current positions, rebuilt lazily after motion."""
        if self._tree is None:
            self._tree = cKDTree(self.positions)
        return self._tree

    def los_blocked(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Is the segment between UUVs i and j blocked? Cached for pairs that have not
        moved since they were last tested (static obstacles only)."""
        i = np.asarray(i, dtype=np.int64)
        j = np.asarray(j, dtype=np.int64)
        if self._moving_obstacles:
            return self.obstacles.segment_blocked(self.positions[i], self.positions[j])
        out = np.zeros(len(i), dtype=bool)
        # a segment shorter than either end's clearance lies in an obstacle-free ball
        d = np.linalg.norm(self.positions[i] - self.positions[j], axis=1)
        need = d > np.maximum(self.clearance[i], self.clearance[j])
        if need.all():
            return self._los_cached(i, j)
        if need.any():
            out[need] = self._los_cached(i[need], j[need])
        return out

    def _los_cached(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """Cache lookups by pair; an entry is valid if neither end moved since it was made."""
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        keys = (lo * self.n + hi).tolist()
        since = np.maximum(self.last_moved[lo], self.last_moved[hi]).tolist()
        cache = self._los
        out = np.empty(len(keys), dtype=bool)
        todo = []
        for k, (key, moved) in enumerate(zip(keys, since, strict=True)):
            entry = cache.get(key)
            if entry is not None and entry[1] >= moved:
                out[k] = entry[0]
            else:
                todo.append(k)
        if todo:
            idx = np.asarray(todo)
            fresh = self.obstacles.segment_blocked(self.positions[lo[idx]], self.positions[hi[idx]])
            out[idx] = fresh
            tick = self.ticks
            for k, value in zip(todo, fresh.tolist(), strict=True):
                cache[keys[k]] = (value, tick)
        return out

    def hearing_range(self, floor_db: float, p0_db: float) -> float:
        """Largest distance at which an emitter of power p0 is above ``floor_db``, capped
        at the box diagonal (SignalModel.range_for_power caches the solve)."""
        return min(self.signal.range_for_power(floor_db, p0_db), self._diagonal)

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
        a, b = self.positions[sender].tolist(), self.positions[receiver].tolist()
        d = ((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2) ** 0.5
        if not heard(self.signal, d, p0_db, self.detect_floor_db):
            return None
        if d <= max(self.clearance[sender], self.clearance[receiver]):
            return d  # the segment lies in an obstacle-free ball
        if self.los_blocked(np.array([sender]), np.array([receiver]))[0]:
            return None
        return d

    def _compute_audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        r = self.hearing_range(self.detect_floor_db, p0_db)
        ids = np.asarray(self.kdtree().query_ball_point(self.positions[sender], r), dtype=int)
        ids = ids[ids != sender]
        if ids.size == 0:
            return ids, np.zeros(0)
        ids.sort()
        d = np.linalg.norm(self.positions[ids] - self.positions[sender], axis=1)
        ok = heard(self.signal, d, p0_db, self.detect_floor_db)
        ids, d = ids[ok], d[ok]
        if ids.size:
            clear = ~self.los_blocked(np.full(ids.size, sender), ids)
            ids, d = ids[clear], d[clear]
        return ids, d

    def status(self) -> np.ndarray:
        """UUVStatus per UUV from the world's point of view (no protocol knowledge)."""
        st = self.health.copy()
        st[(st == int(UUVStatus.IDLE)) & self.moving] = int(UUVStatus.MOVING)
        return st

    # ----------------------------------------------------------------- events
    def break_uuv(self, uuv: int, kind: str) -> None:
        """Inject a fault: ``dead`` (no beacon) or ``static_beacon`` (beacon stays on)."""
        self.health[uuv] = int(UUVStatus.DEAD if kind == "dead" else UUVStatus.BEACON)
        self.bodies[uuv].halt()

    # ----------------------------------------------------------------- the tick
    def run(self):
        """SimPy process: tick every dt forever (the simulation bounds the run)."""
        while True:
            yield self.env.timeout(self.dt)
            self.tick()

    def tick(self) -> None:
        """Advance truth by one dt and answer the pending sense requests."""
        self.ticks += 1
        t = self.env.now
        if self._moving_obstacles:
            self.obstacles.advance(t)
        self._sync_power()
        self._move()
        if self.drift_rad_s > 0:
            self.attitudes = drift_attitudes(self.attitudes, self.drift_rad_s, self.dt, self.rng)
            self.rot = rotation(*self.attitudes.T)
        self._serve_requests()
        for hook in self.tick_hooks:
            hook(t)

    def _sync_power(self) -> None:
        """Adopt the powers the bodies set since the last tick (``p0`` holds still between
        ticks, so a tick's sensing and checks see one power per UUV)."""
        np.copyto(self.p0, self.actuators.p0_db)

    def _move(self) -> None:
        """Eq 8 with eq 16's rotation; reactive avoidance; box clip.

        With static spheres every UUV keeps a lower bound of its clearance (distance to
        the nearest surface): a move of length L lowers it by at most L, so a mover whose
        bound exceeds its step plus the margin needs no avoidance or tunnelling test, and
        the bound is recomputed exactly only when it gets small (``CLEARANCE_REFRESH_M``).
        """
        speeds = self.actuators.speed
        movers = np.flatnonzero((speeds > 0) & self.healthy)
        self.moving[:] = False
        if movers.size == 0 and not self._moving_obstacles:
            return
        bounded = self._use_clearance and not self._moving_obstacles
        if movers.size:
            self.moving[movers] = True
            dirs = self.actuators.direction[movers]
            norms = np.linalg.norm(dirs, axis=1, keepdims=True)
            dirs = np.divide(dirs, norms, out=np.zeros_like(dirs), where=norms > 0)
            world_dirs = np.einsum("nij,nj->ni", self.rot[movers], dirs)
            length = np.minimum(speeds[movers], self.s_max) * self.dt
            old = self.positions[movers]
            new = np.clip(old + world_dirs * length[:, None], 0.0, self.box)
            touched = np.zeros(movers.size, dtype=bool)
            near = self.clearance[movers] <= length + self.margin if bounded else ~touched
            if near.any():
                sub = np.flatnonzero(near)
                pushed, hit = self.obstacles.push_out(new[sub], self.margin)
                tunnel = self.obstacles.segment_blocked(old[sub], pushed)
                pushed[tunnel] = old[sub][tunnel]  # never pass through a thin obstacle
                new[sub] = np.clip(pushed, 0.0, self.box)
                touched[sub] = hit | tunnel
            self.contacts[movers] += touched
            moved_by = np.linalg.norm(new - old, axis=1)
            self.path_length[movers] += moved_by
            self.positions[movers] = new
            self.last_moved[movers] = self.ticks
            if bounded:
                self.clearance[movers] = np.maximum(self.clearance[movers] - moved_by, 0.0)
        if self._moving_obstacles:  # a moving sphere may sweep over anyone
            pushed, touched = self.obstacles.push_out(self.positions, self.margin)
            if touched.any():
                self.contacts += touched
                self.last_moved[touched] = self.ticks
                self.positions = np.clip(pushed, 0.0, self.box)
        moved = np.flatnonzero(self.last_moved == self.ticks)
        if bounded and moved.size:
            moved = moved[self.clearance[moved] < CLEARANCE_REFRESH_M]
            if moved.size:
                sd = self.obstacles.signed_distance(self.positions[moved])
                self.clearance[moved] = np.maximum(sd, 0.0)
                self.penetrations += int((sd < 0).sum())
        elif moved.size:  # only those that changed place can have entered anything
            self.penetrations += int(self.obstacles.contains(self.positions[moved]).sum())
        self._tree = None
        self._audience.clear()

    def _serve_requests(self) -> None:
        """One vectorised measurement pass for every request queued since the last tick,
        then one event wakes every UUV that asked."""
        if not self.requests:
            return
        requests = self.requests[:]
        self.requests.clear()
        bodies = self.bodies
        askers, wanted = zip(*requests, strict=True)
        for uuv in askers:
            bodies[uuv].latest = {}
        # neighbour discovery (None: every emitter in hearing range), one k-d tree query
        lists = list(wanted)
        wide = [k for k, w in enumerate(lists) if w is None]
        if wide:
            r = self.hearing_range(self.detect_floor_db, float(self.p0.max()))
            found = self.kdtree().query_ball_point(
                self.positions[[askers[k] for k in wide]], r, return_sorted=False
            )
            for k, ids in zip(wide, found, strict=True):
                lists[k] = ids
        counts = [len(x) for x in lists]
        recv = np.repeat(np.asarray(askers, dtype=np.int64), counts)
        emit = np.fromiter(chain.from_iterable(lists), dtype=np.int64, count=len(recv))
        if recv.size:
            recv_a, emit_a = recv, emit
            ok = (recv_a != emit_a) & self.emitting[emit_a]
            d = np.linalg.norm(self.positions[emit_a] - self.positions[recv_a], axis=1)
            ok &= self.signal.mean_power(d, self.p0[emit_a]) >= self.detect_floor_db
            recv_a, emit_a = recv_a[ok], emit_a[ok]
            if recv_a.size:
                clear = ~self.los_blocked(recv_a, emit_a)
                recv_a, emit_a = recv_a[clear], emit_a[clear]
            if recv_a.size:
                sensors = self.positions[recv_a][:, None, :] + np.einsum(
                    "nij,sj->nsi", self.rot[recv_a], self.offsets
                )
                ds = np.linalg.norm(sensors - self.positions[emit_a][:, None, :], axis=2)
                readings = self.signal.sample(ds, self.p0[emit_a][:, None], self.rng)
                for u, e, row in zip(recv_a.tolist(), emit_a.tolist(), readings, strict=True):
                    bodies[u].latest[e] = row
        event, self.clock.event = self.clock.event, self.env.event()
        event.succeed()
