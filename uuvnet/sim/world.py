"""The world process: owns truth (positions, attitudes, health, obstacles) and ticks it.

Every ``dt`` the world moves each UUV along its commanded body-frame direction rotated by
its true attitude (eqs 8, 16), keeps it out of obstacles with a reactive push-out (section
4.4) and answers every pending sense request in one vectorised pass (eq 5 per sensor,
line-of-sight occlusion; an emitter is detected in a sample when the mean of its six
noisy readings, eq 6, reaches the detection floor), and runs the onboard autopilot of
every engaged UUV in one vectorised pass (:mod:`uuvnet.sim.autopilots`). It copies a
body's commands, power and requests into its own arrays only when that body changed
(:meth:`World.sync_body`, called after each step of the agent), so a tick
has no Python loop over the fleet. It also implements the channel's
:class:`Medium` through its own (:attr:`World.medium`, :mod:`uuvnet.sim.medium`: who
can hear whom, and each beacon's power); the medium holds no truth. Agents reach the world only
through their own :class:`~uuvnet.robot.ports.Body` ports, which hold nothing of it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from uuvnet.core.config import Scenario
from uuvnet.core.observe import UUVStatus
from uuvnet.physics.frames import drift_attitudes, rotation, sensor_offsets
from uuvnet.physics.links import heard_range
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel
from uuvnet.robot.autopilot import Wake
from uuvnet.robot.ports import Body
from uuvnet.sim.agenda import Agenda
from uuvnet.sim.autopilots import Autopilots
from uuvnet.sim.medium import Medium

TickHook = Callable[[float], None]

#: below this clearance bound (m) a moved UUV's distance to the obstacles is recomputed
CLEARANCE_REFRESH_M = 3.0

#: sensing candidates: noise-free power at the UUV's centre within this many standard
#: deviations of the six-sensor mean (sigma / sqrt 6), plus DETECT_CULL_SPREAD_DB, below
#: the detection floor; farther emitters are detected with probability < 3e-7 per
#: sample and are not sampled at all
DETECT_CULL_SIGMAS = 5.0
#: room for the six sensors' noise-free mean to differ from the centre's (dr = 1 m:
#: a few hundredths of a dB at the paper's ranges)
DETECT_CULL_SPREAD_DB = 1.0

#: sensor positions are computed once per receiver when a sense batch has at least this
#: many pairs per receiver on average (below it, once per pair costs less)
SENSOR_GROUPING_PAIRS = 4


class World:
    """Truth of one run and the per-tick physics."""

    def __init__(
        self,
        env: Agenda,
        scenario: Scenario,
        positions: np.ndarray,
        attitudes: np.ndarray,
        obstacles: ObstacleField,
        signal: SignalModel,
        detect_floor_db: float,
        rng: np.random.Generator,
        wake: Callable[[int, Wake | None], None] | None = None,
    ) -> None:
        """``env``: the run's agenda (``now``, ``timeout``: a SimPy environment or the
        asyncio driver's); ``wake(i, value)`` is called for each UUV whose sample was
        taken (``None``) or whose autopilot woke it (its ``Wake``), in UUV order."""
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
        self.bodies = [Body(i, scenario.signal.p0_db) for i in range(self.n)]
        self._wake = wake
        # the bodies' commands as the world last read them (sync_body)
        self.speed = np.zeros(self.n)
        self.direction = np.zeros((self.n, 3))
        self.target = np.full(self.n, -1, dtype=np.int64)  # telemetry: the visit's target
        #: True when every body change is reported through sync_body (the simulation's
        #: after-step hook); False: the world reads every body at each tick
        self.tracked = False
        self._asking: set[int] = set()  # bodies with a pending sense request
        self.sensed_tick = np.full(self.n, -1, dtype=np.int64)  # last tick a body asked
        self._autopilots = Autopilots(self.n, len(self.offsets), scenario.motion.backtrack_memory)
        sample_sigma = float(signal.sigma_db) / np.sqrt(len(self.offsets))
        cull = DETECT_CULL_SIGMAS * sample_sigma + DETECT_CULL_SPREAD_DB
        self.cull_floor_db = self.detect_floor_db - cull
        self.path_length = np.zeros(self.n)
        self.contacts = np.zeros(self.n, dtype=int)
        self.penetrations = 0
        self.tick_hooks: list[TickHook] = []
        self.ticks = 0
        self._tree: cKDTree | None = None
        self.last_moved = np.full(self.n, -1, dtype=np.int64)  # tick each UUV last moved
        # clearance: distance to the nearest obstacle surface, a free ball around each UUV
        # (spheres only: a mesh distance query per tick would cost more than it saves)
        self._moving_obstacles = bool(obstacles.moving)
        self._use_clearance = all(isinstance(p, SphereSet) for p in obstacles.parts)
        self.clearance = np.zeros(self.n)
        if self._use_clearance and not obstacles.moving:
            self.clearance = np.maximum(obstacles.signed_distance(self.positions), 0.0)
        #: who hears whom in this truth: the channel's medium (its caches are forgotten
        #: after each motion step)
        self.medium = Medium(self)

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

    def autopilot_reading(self, uuv: int) -> np.ndarray | None:
        """Instrumentation: the target readings UUV ``uuv``'s autopilot used at this tick
        (None if it did not sample one)."""
        aps = self._autopilots
        return aps.last[uuv].copy() if aps.last_tick[uuv] == self.ticks else None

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
        self.sync_body(uuv)

    # ----------------------------------------------------------------- the tick
    def start(self) -> None:
        """Tick every dt from now on, for ever (the simulation bounds the run)."""
        self.env.timeout(self.dt).callbacks.append(self._tick)

    def _tick(self, _entry: object) -> None:
        self.tick()
        self.env.timeout(self.dt).callbacks.append(self._tick)

    def tick(self) -> None:
        """Advance truth by one dt and answer the pending sense requests."""
        self.ticks += 1
        t = self.env.now
        if self._moving_obstacles:
            self.obstacles.advance(t)
        if not self.tracked:
            for i in range(self.n):
                self.sync_body(i)
        self._move()
        if self.drift_rad_s > 0:
            self.attitudes = drift_attitudes(self.attitudes, self.drift_rad_s, self.dt, self.rng)
            self.rot = rotation(*self.attitudes.T)
        self._serve_requests()
        for hook in self.tick_hooks:
            hook(t)

    def sync_body(self, uuv: int) -> None:
        """Read body ``uuv`` if it changed: command, power, target, sense request and a
        handed-over or withdrawn autopilot (copies; the body holds nothing of the world)."""
        body = self.bodies[uuv]
        if not body.changed:
            return
        body.changed = False
        self.p0[uuv] = body.p0_db
        target = body.target
        self.target[uuv] = -1 if target is None else target
        if body._asked:
            self._asking.add(uuv)
        engage = body.take_engagement()
        if engage is not None:  # its command stays in force until the first sample
            self._autopilots.engage(uuv, engage)
        elif body.engaged:
            return  # the autopilot commands (a request or a power change only)
        else:
            self._autopilots.disengage(uuv)
        self.speed[uuv] = body.speed
        self.direction[uuv] = body.direction

    def _move(self) -> None:
        """Eq 8 with eq 16's rotation; reactive avoidance; box clip.

        With static spheres every UUV keeps a lower bound of its clearance (distance to
        the nearest surface): a move of length L lowers it by at most L, so a mover whose
        bound exceeds its step plus the margin needs no avoidance or tunnelling test, and
        the bound is recomputed exactly only when it gets small (``CLEARANCE_REFRESH_M``).
        """
        speeds = self.speed
        movers = np.flatnonzero((speeds > 0) & self.healthy)
        self.moving[:] = False
        if movers.size == 0 and not self._moving_obstacles:
            return
        bounded = self._use_clearance and not self._moving_obstacles
        if movers.size:
            self.moving[movers] = True
            dirs = self.direction[movers]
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
        self.medium.moved()

    def _serve_requests(self) -> None:
        """One vectorised measurement pass for every body that asked since the last tick
        and every engaged autopilot (its target), then the autopilot pass, then each
        asking or waking UUV is handed to ``wake`` (in UUV order).

        Candidates are culled cheaply (emitting, decreasing-branch range at the cull floor,
        line of sight clear: occluded means not detected at all, model §2); each candidate
        is then sampled at the six rotated sensors (eq 5) and detected in this sample when
        the mean of its six readings (eq 6) reaches the detection floor. A UUV that both
        asked and follows its autopilot gets one sample of the target for both.
        """
        aps = self._autopilots
        engaged = aps.engaged()
        if not self._asking and not engaged.size:
            return
        asking = sorted(self._asking)
        self._asking.clear()
        asked: list[int] = []
        recv: list[int] = []
        emit: list[int] = []
        shared: dict[int, int] = {}  # engaged UUV that also asked -> its target's row
        on = aps.on
        requests = [(uuv, self.bodies[uuv].take_request()) for uuv in asking]
        # every discovery request of this tick in one k-d tree query
        everyone = [uuv for uuv, req in requests if req is not None and req[1] is None]
        if everyone:
            r = self.medium.hearing_range(self.cull_floor_db, float(self.p0.max()))
            near = iter(
                self.kdtree().query_ball_point(self.positions[everyone], r, return_sorted=False)
            )  # unsorted, as a single-point query
        for uuv, request in requests:
            if request is None:
                continue
            wanted = request[1]
            asked.append(uuv)
            self.bodies[uuv].latest = {}
            if wanted is None:
                wanted = next(near)
            elif on[uuv]:
                wanted = wanted | {int(aps.target[uuv])}
            start = len(recv)
            recv.extend([uuv] * len(wanted))
            emit.extend(wanted)
            if on[uuv]:
                t = int(aps.target[uuv])
                shared[uuv] = next((start + k for k, e in enumerate(wanted) if e == t), -1)
        if asked:
            self.sensed_tick[asked] = self.ticks
        solo = engaged
        if shared:
            solo = engaged[~np.isin(engaged, np.fromiter(shared, np.int64, len(shared)))]
        n_asked = len(recv)
        recv_asked = np.fromiter(recv, np.int64, n_asked)
        emit_asked = np.fromiter(emit, np.int64, n_asked)
        recv_a = np.concatenate([recv_asked, solo])
        emit_a = np.concatenate([emit_asked, aps.target[solo]])
        order = np.argsort(recv_a, kind="stable")  # UUV order, as one request each
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        readings, detected = self._sample(recv_a[order], emit_a[order])
        # the askers' own readings: one array per asker, its rows handed out as views of
        # that array only (never of the batch, which holds other UUVs' readings)
        rows = np.flatnonzero(detected[rank[:n_asked]])
        if rows.size:
            bodies = self.bodies
            got = readings[rank[rows]]
            who = recv_asked[rows]
            cuts = np.flatnonzero(who[1:] != who[:-1]) + 1
            emitters = emit_asked[rows].tolist()
            starts = [0, *cuts.tolist()]
            ends = [*cuts.tolist(), rows.size]
            for a, b in zip(starts, ends, strict=True):
                own = got[a:b].copy()
                bodies[int(who[a])].latest.update(zip(emitters[a:b], own, strict=True))
        woken: list[tuple[int, Wake | None]] = []
        if engaged.size:
            where = np.empty(self.n, dtype=np.int64)
            where[solo] = rank[n_asked + np.arange(solo.size)]
            for uuv, row in shared.items():
                where[uuv] = rank[row] if row >= 0 else -1
            woken = aps.tick(self, engaged, where[engaged], readings, detected)
        woken.extend((uuv, None) for uuv in asked)
        woken.sort(key=lambda item: item[0])  # stable: a wake before that UUV's sense
        wake = self._wake
        if wake is not None:
            for uuv, value in woken:
                wake(uuv, value)

    def _sample(self, recv_a: np.ndarray, emit_a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Readings (B, 6) and detection (B,) of the (receiver, emitter) pairs; rows culled
        before sampling are not detected (their readings are zeros)."""
        b = recv_a.size
        readings = np.zeros((b, len(self.offsets)))
        detected = np.zeros(b, dtype=bool)
        if not b:
            return readings, detected
        ok = (recv_a != emit_a) & self.emitting[emit_a]
        d = np.linalg.norm(self.positions[emit_a] - self.positions[recv_a], axis=1)
        p0 = self.p0[emit_a]
        ok &= d <= heard_range(self.signal, self.cull_floor_db, p0)
        ok &= self.signal.mean_power(d, p0) >= self.cull_floor_db
        idx = np.flatnonzero(ok)
        if idx.size:
            clear = ~self.medium.los_blocked(recv_a[idx], emit_a[idx])
            idx = idx[clear]
        if not idx.size:
            return readings, detected
        r, e = recv_a[idx], emit_a[idx]
        # sensor positions once per receiver (rows come grouped by receiver, each
        # receiver asking about many emitters), then one row per pair
        cuts = np.flatnonzero(r[1:] != r[:-1])
        if cuts.size * SENSOR_GROUPING_PAIRS < r.size:
            first = np.concatenate(([0], cuts + 1))
            own = r[first]
            sensors_own = self.positions[own][:, None, :] + np.einsum(
                "nij,sj->nsi", self.rot[own], self.offsets
            )
            runs = np.diff(np.append(first, r.size))
            sensors = sensors_own[np.repeat(np.arange(first.size), runs)]
        else:  # few pairs per receiver: grouping would cost more than it saves
            sensors = self.positions[r][:, None, :] + np.einsum(
                "nij,sj->nsi", self.rot[r], self.offsets
            )
        ds = np.linalg.norm(sensors - self.positions[e][:, None, :], axis=2)
        sample = self.signal.sample(ds, self.p0[e][:, None], self.rng)
        readings[idx] = sample
        detected[idx] = sample.mean(axis=1) >= self.detect_floor_db  # eq 6, per sample
        return readings, detected
