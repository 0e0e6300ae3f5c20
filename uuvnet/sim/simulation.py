"""Wires one run together: world, acoustic channel and one agent per UUV on one agenda.

The agenda (:mod:`uuvnet.sim.agenda`) is a SimPy environment (``driver="simpy"``, the
default: :meth:`Simulation.run`) or the asyncio driver's (``driver="asyncio"``:
:meth:`Simulation.arun`, in virtual or real time); both order every instant the same
way, so they give the same run. Each agent is a program of plain requests
(:mod:`uuvnet.robot.requests`) that its :class:`~uuvnet.sim.shell.Shell` carries out; it
holds nothing that leads to truth or to another UUV (docs/architecture.md, "Sealed ports").

The simulation is the only place that sees both truth and the agents: it injects the
fault schedule, turns agent telemetry into :class:`~uuvnet.core.observe.Event` objects for the
observers, checks Theorem 1 and the BFS tree against references, and builds the
:class:`~uuvnet.sim.results.RunResult`.
"""

from __future__ import annotations

import asyncio
import time
from collections import Counter
from collections.abc import Sequence
from functools import partial
from pathlib import Path

import numpy as np
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.acoustics.modem import Modem, Outbox
from uuvnet.core.config import Scenario, config_hash
from uuvnet.core.observe import TRANSIENT_KINDS, Event, Observer, RunSetup, UUVStatus
from uuvnet.core.version import __version__
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.robot.agent import UUVAgent
from uuvnet.robot.params import AgentParams
from uuvnet.robot.ports import TelemetryFeed
from uuvnet.robot.requests import Clock
from uuvnet.sim.asyncio_driver import AsyncAgenda
from uuvnet.sim.checks import (
    Theorem1Monitor,
    bfs_check,
    connected_at_raised_power,
    connected_to,
    discovered_graph,
    healthy_connectable,
    link_pairs,
)
from uuvnet.sim.gcpolicy import tuned_gc
from uuvnet.sim.handshakes import HandshakeClock
from uuvnet.sim.results import RunResult
from uuvnet.sim.shell import Shell
from uuvnet.sim.timeouts import protocol_timeouts
from uuvnet.sim.trajectory import STREAM_ABOVE_BYTES, TrajectoryStore, projected_bytes
from uuvnet.sim.world import World
from uuvnet.sim.world_file import (
    RNG_STREAMS,
    DeployedWorld,
    deploy_world,
    rng_streams,
    world_hash,
)

__all__ = ["DRIVERS", "RNG_STREAMS", "Simulation", "rng_streams"]

#: The drivers a run can be carried out by (docs/architecture.md, "One program, two drivers").
DRIVERS = ("simpy", "asyncio")


class Simulation:
    """One run of a scenario with one seed."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int | None = None,
        observers: Sequence[Observer] = (),
        base_dir: str | Path | None = None,
        record_trajectory: bool = True,
        world: DeployedWorld | None = None,
        stream_trajectory: bool | None = None,
        trajectory_dir: str | Path | None = None,
        tune_gc: bool = True,
        driver: str = "simpy",
    ) -> None:
        """``world``: run on this deployed world (a world file) instead of the seed's;
        ``stream_trajectory``: write the trajectory to disk as it grows (True), keep
        it in memory (False), or decide by its projected size (None, see
        :mod:`uuvnet.sim.trajectory`); ``trajectory_dir`` holds the streamed files;
        ``tune_gc``: run under :func:`uuvnet.sim.gcpolicy.tuned_gc`; ``driver``: ``"simpy"``
        (:meth:`run`) or ``"asyncio"`` (:meth:`arun`, or :meth:`run` in virtual time)."""
        if driver not in DRIVERS:
            raise ValueError(f"driver = {driver!r}: expected one of {', '.join(DRIVERS)}")
        self.driver = driver
        self.tune_gc = tune_gc
        self.wall_start = time.perf_counter()
        self.scenario = scenario
        self.seed = scenario.run.seed if seed is None else int(seed)
        self.observers = list(observers)
        self.record_trajectory = record_trajectory
        rngs = rng_streams(self.seed)
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        self.deployed = (
            world if world is not None else deploy_world(scenario, self.seed, base, rngs)
        )
        self.obstacles = self.deployed.obstacles
        self.signal = SignalModel(scenario.signal)
        self.thresholds = thresholds(self.signal, scenario.fleet)
        # the protocol's timeouts: the scenario's, or derived from the channel
        self.timeouts = protocol_timeouts(scenario, self.signal, self.thresholds)
        positions = self.deployed.positions
        self.n = len(positions)
        if driver == "simpy":
            self.env = simpy.Environment()
            world_agenda = self.env
            timeouts = [self.env.timeout] * self.n
        else:
            self.env = AsyncAgenda()
            world_agenda = self.env.view("world")
            timeouts = [self.env.view(i).timeout for i in range(self.n)]
        th = self.thresholds
        self.world = World(
            world_agenda,
            scenario,
            positions,
            self.deployed.attitudes,
            self.obstacles,
            self.signal,
            detect_floor_db=th.p_thres_db - scenario.channel.comm_margin_db,
            rng=rngs["sensing"],
            wake=self._sensed,
        )
        self.world.rot = np.array(self.deployed.rotations, dtype=float)  # a file's, exactly
        self.world.tracked = True  # every body change is read in _after_agent_step
        self.channel = AcousticChannel(
            self.env,
            scenario.channel,
            self.world.medium,
            rngs["channel"],
            self.observers,
            nominal_power_db=scenario.signal.p0_db,
        )
        self.outboxes = [Outbox() for _ in range(self.n)]
        self.telemetry = TelemetryFeed()
        self.agents = []
        self.shells: list[Shell] = []
        for i in range(self.n):
            modem = Modem(i, None, self.outboxes[i])
            params = AgentParams.from_scenario(
                scenario, i, th.p_thres_db, th.p_e_db, self.world.offsets, self.timeouts.timing
            )
            clock = Clock()
            telemetry = self.telemetry.handle(clock, i)
            agent = UUVAgent(params, self.world.bodies[i], modem, telemetry, clock)
            shell = Shell(
                i, agent, self.env, timeouts[i], partial(self._after_agent_step, i),
                self.outboxes[i], telemetry,
            )  # fmt: skip
            self.channel.attach(modem, shell.deliver)
            self.agents.append(agent)
            self.shells.append(shell)
        self.root = scenario.fleet.root_id
        # fault detection, rebuilds and power raising: the agents' protocol switch
        self.fault_handling = self.agents[0].params.detect_faults
        self.events: list[Event] = []
        self.trees: list[dict] = []
        self.bfs: dict = {}
        # tree-ready time, encounter latencies, the encounter test's ticks
        self.handshakes = HandshakeClock(scenario.motion.dt_s)
        self.arrival: dict[int, float] = {}
        self.arrived_mask = np.zeros(self.n, dtype=bool)  # the keys of ``arrival``
        self.encounter_distances: list[float] = []
        self.faulty: dict[int, str] = {}
        self.fault_log: list[dict] = []  # who broke, when, kind, trigger (results)
        self._after_stop = sorted(
            (f for f in self.deployed.faults if f.after == "stop"), key=lambda f: f.time_s
        )
        self.rendezvous_t: float | None = None
        self.must_arrive: set[int] = set()  # healthy UUVs connected to the root (truth)
        self.arrival_epoch: dict[int, int] = {}
        self._winding_down = False
        self.tree_epoch = 0
        self.done = self.env.event()
        self.interrupted = False  # an asyncio run cancelled (Ctrl-C) before its end
        if stream_trajectory is None:
            ticks = scenario.run.t_max_s / scenario.motion.dt_s
            stream_trajectory = projected_bytes(self.n, ticks) > STREAM_ABOVE_BYTES
        on_disk = bool(stream_trajectory) and record_trajectory
        self.trajectory = TrajectoryStore(self.n, on_disk, trajectory_dir)
        self.t1_samples = 0
        self.t1_uuvs: set[int] = set()
        self.t1_causes: Counter[str] = Counter()
        self._t1_open: set[tuple[int, int | None]] = set()
        self.min_distance = np.inf
        self.p_link = th.p_thres_db - scenario.run.theorem1_margin_db
        self.t1_monitor = Theorem1Monitor(
            self.obstacles, self.signal, self.p_link, blocked=self.world.medium.los_blocked
        )
        self.world.tick_hooks.append(self._on_tick)

    # ------------------------------------------------------------ observers
    def _emit(self, event: Event) -> None:
        if event.kind not in TRANSIENT_KINDS:  # (observers get every kind)
            self.events.append(event)
        for obs in self.observers:
            obs.on_event(event)

    def _setup(self) -> RunSetup:
        centers, radii = self.obstacles.spheres()
        moving = self.obstacles.moving_spheres()
        return RunSetup(
            scenario=self.scenario.name,
            seed=self.seed,
            n_uuvs=self.n,
            root=self.root,
            dt_s=self.scenario.motion.dt_s,
            workspace_m=tuple(self.scenario.workspace.size_m),
            sphere_centers=centers,
            sphere_radii=radii,
            meshes=self.obstacles.meshes(),
            moving_sphere_radii=moving[1],
            initial_positions=self.world.positions.copy(),
        )

    # ------------------------------------------------------------ processes
    def on_board(self, uuv: int, fn) -> None:
        """Run ``fn()`` on board UUV ``uuv`` now (its clock set, what it asks for carried
        out): how truth breaks a UUV, and how a test makes one act."""
        self.shells[uuv].call(fn)

    def _sensed(self, uuv: int, wake) -> None:
        """The world took UUV ``uuv``'s sample, or its autopilot woke it."""
        self.shells[uuv].sensed(wake)

    def _after_agent_step(self, uuv: int) -> None:
        """Right after UUV ``uuv``'s step: the world reads its body if it changed; transmit
        what it sent, read what it reported."""
        world = self.world
        if world.bodies[uuv].changed:  # sync_body's own test, without the call
            world.sync_body(uuv)
        outbox = self.outboxes[uuv]
        records = self.telemetry.drain(uuv)
        if not outbox.items and not records:
            return
        if outbox.items:
            self.handshakes.on_sent(self.env.now, outbox.items)
            self.channel.drain(outbox)
        for t, kind, u, data in records:
            self._handle(t, kind, u, data)

    def _handle(self, t: float, kind: str, uuv: int | None, data: dict) -> None:
        pos = self.world.positions
        if kind == "tree_built":
            data = {**data, **self._snapshot_tree(data["epoch"], data["root"])}
            self.root = data["root"]
        elif kind == "encounter":
            d = float(np.linalg.norm(pos[uuv] - pos[data["target"]]))
            self.encounter_distances.append(d)
            data = {**data, "distance_m": round(d, 3)}
        elif kind == "arrived":
            self.arrival[uuv] = t
            self.arrived_mask[uuv] = True
            self.arrival_epoch[uuv] = data["epoch"]
        elif kind == "stop" and self._after_stop:
            # faults timed from the first stop flood: inside the rebuild it starts
            self._fault_schedule(self._after_stop, t0=self.env.now)
            self._after_stop = []
        elif kind == "rendezvous":
            self.rendezvous_t = t
            if not self._winding_down:
                self._winding_down = True
                m = self.scenario.motion
                wait = self.timeouts.encounter_timeout_s * (self.scenario.channel.max_retries + 1)
                self.env.timeout(m.dt_s, self.env.now + wait).callbacks.append(self._wind_down)
        self.handshakes.on_event(t, kind, uuv, data)
        self._emit(Event(t, kind, uuv, data))

    def _required(self) -> set[int]:
        """Healthy UUVs that must reach the root (connected to it in truth)."""
        return self.must_arrive - set(self.faulty)

    def _arrived_now(self) -> set[int]:
        """Those of them that reached it in the current tree's epoch."""
        return {u for u in self._required() if self.arrival_epoch.get(u) == self.tree_epoch}

    def _all_arrived(self) -> bool:
        return self._arrived_now() == self._required()

    def _wind_down(self, entry) -> None:
        """After the root's rendezvous, let the movers hear their last confirmation (on a
        lossy channel a reply may need a retry, at most a few encounter timeouts), one
        tick at a time until the deadline (the entry's value). With fault handling on,
        UUVs left out of the tree may still raise their power and rebuild: then the run
        goes on until they too have arrived (or ``t_max``)."""
        deadline = entry.value
        if self._all_arrived() or (self.env.now >= deadline and not self.fault_handling):
            self._stop()
        else:
            self.env.timeout(self.scenario.motion.dt_s, deadline).callbacks.append(self._wind_down)

    def _stop(self, _entry=None) -> None:
        """End the run at this instant (after what is already due now)."""
        if not self.done.triggered:
            self.done.succeed()

    def _snapshot_tree(self, epoch: int, root: int) -> dict:
        """Read the tree the agents built (instrumentation, not protocol)."""
        agents = [a for a in self.agents if a.alive and a.epoch == epoch]
        members = {root} | set(self.agents[root].tree.descendants)
        edges = [
            (a.id, a.tree.parent) for a in agents if a.id in members and a.tree.parent is not None
        ]
        hops = {a.id: a.tree.hops for a in agents if a.id in members}
        heard = {a.id: set(a.tree.heard) for a in agents}
        graph = discovered_graph(heard, {a.id for a in agents})
        parents = {a.id: a.tree.parent for a in agents if a.id in members}
        check = bfs_check(graph, root, hops, parents)
        depth = int(max(hops.values())) if hops else 0
        w = self.world
        # with power raising on, "connected" means connected at the maximum power
        p0 = w.p0
        if self.fault_handling:
            raised = np.maximum(w.p0, self.scenario.faults.power_max_db)
            linked = connected_at_raised_power(
                root, w.positions, p0, raised, w.healthy, self.obstacles, self.signal,
                self.thresholds.p_thres_db, blocked=w.medium.los_blocked,
            )  # fmt: skip
        else:
            pairs = link_pairs(
                w.positions, p0, w.healthy, self.obstacles, self.signal, self.thresholds.p_thres_db
            )
            linked = connected_to(root, self.n, pairs)
        self.must_arrive = {u for u in np.flatnonzero(linked & w.healthy).tolist() if u != root}
        self.tree_epoch = epoch
        tree = {"epoch": epoch, "root": root, "edges": edges, "depth": depth, **check}
        self.trees.append(tree)
        if not self.bfs:
            self.bfs = check
        return {"edges": edges, "hops": hops, "depth": depth, "rebuilt": epoch > 0, **check}

    def _fault_schedule(self, faults, t0: float = 0.0) -> None:
        """Break the UUVs of the resolved schedule (the world's) at their times, counted
        from ``t0`` (0, or the first stop flood for faults ``after = "stop"``)."""
        now = self.env.now
        for fault in sorted(faults, key=lambda f: f.time_s):
            delay = max(0.0, t0 + fault.time_s - now)
            self.env.timeout(delay, fault).callbacks.append(self._break)

    def _break(self, entry) -> None:
        fault = entry.value
        u = fault.uuv
        if u in self.faulty:
            return
        self.faulty[u] = fault.kind
        self.world.break_uuv(u, fault.kind)
        self.on_board(u, self.agents[u].crash)
        self.world.sync_body(u)
        self.channel.disable(u)
        self.fault_log.append(
            {"uuv": u, "time_s": self.env.now, "kind": fault.kind, "after": fault.after}
        )
        self._emit(Event(self.env.now, "fault", u, {"kind": fault.kind, "after": fault.after}))

    def _on_tick(self, t: float) -> None:
        world = self.world
        status = world.status()
        status[self.arrived_mask & (status == int(UUVStatus.IDLE))] = int(UUVStatus.ARRIVED)
        if self.record_trajectory:
            self.trajectory.append(t, world.positions, status)
        if world.moving.any():
            tree = world.kdtree()
            d, _ = tree.query(world.positions[world.moving], k=2)
            self.min_distance = min(self.min_distance, float(d[:, 1].min()))
            if world.ticks % self.scenario.run.theorem1_every_ticks == 0:
                self._theorem1(t, tree)
        else:
            self._t1_open.clear()
        centers = self.obstacles.moving_spheres()[0]
        for obs in self.observers:
            obs.on_tick(t, world.positions, status, centers)

    def _theorem1(self, t: float, tree) -> None:
        """Theorem 1: every moving UUV stays connected to the root in the true graph."""
        w = self.world
        # "while a UUV moves": from its first step towards p_1 until it meets the root,
        # pauses for encounter handshakes included (the journey publishes its target)
        targets = w.target
        cut = self.t1_monitor.disconnected(
            w.positions, w.p0, w.emitting, (targets >= 0) & w.healthy, self.root, tree, targets
        )
        for u in cut.tolist():
            self.t1_samples += 1
            self.t1_uuvs.add(u)
            target = w.bodies[u].target
            key = (u, target)
            if key in self._t1_open:
                continue
            self._t1_open.add(key)
            cause = self._t1_cause(u, target)
            self.t1_causes[cause] += 1
            self._emit(Event(t, "theorem1_violation", u, {"target": target, "cause": cause}))

    def _t1_cause(self, u: int, target: int | None) -> str:
        if target is None:
            return "no_target"
        w = self.world
        a, b = w.positions[u][None], w.positions[target][None]
        if self.obstacles.segment_blocked(a, b)[0]:
            return "target_occluded"
        d = float(np.linalg.norm(a - b))
        if self.signal.mean_power(d, w.p0[target]) < self.p_link:
            return "edge_longer_than_range"
        return "target_disconnected"

    # ------------------------------------------------------------ run
    def _begin(self) -> RunSetup:
        setup = self._setup()
        for obs in self.observers:
            obs.on_setup(setup)
        self._emit(Event(0.0, "deployed", None, {"n": self.n, "root": self.root}))
        self.world.start()
        for shell in self.shells:
            shell.start()
        timed = [f for f in self.deployed.faults if f.after == "time"]
        if timed:
            self._fault_schedule(timed)
        self.env.timeout(self.scenario.run.t_max_s).callbacks.append(self._stop)
        return setup

    def _end(self, setup: RunSetup) -> RunResult:
        if self.rendezvous_t is None:
            t_max = self.scenario.run.t_max_s
            self._emit(Event(self.env.now, "timeout", None, {"t_max_s": t_max}))
        result = self._result(setup)
        for obs in self.observers:
            obs.on_finish(result)
        return result

    def run(self) -> RunResult:
        """Run to rendezvous or ``t_max``; return the results. With the asyncio driver,
        in virtual time on a new event loop (from inside one, ``await`` :meth:`arun`)."""
        if self.driver == "asyncio":
            try:
                asyncio.get_running_loop()
            except RuntimeError:
                return asyncio.run(self.arun())
            raise RuntimeError(
                "an event loop is running here (a notebook, an asyncio program): "
                "use `await uuvnet.arun(...)` or `await Simulation(...).arun()`"
            )
        setup = self._begin()
        with tuned_gc(self.tune_gc):
            self.env.run(until=self.done)
        return self._end(setup)

    async def arun(self, realtime: bool = False, speed: float = 1.0) -> RunResult:
        """The run on the running asyncio loop (driver ``"asyncio"``): in virtual time, or
        in real time at ``speed`` simulated seconds per wall second. Cancelled (Ctrl-C),
        it stops between two instants and returns what it has (``summary["interrupted"]``)."""
        if self.driver != "asyncio":
            raise RuntimeError('arun() needs Simulation(..., driver="asyncio")')
        setup = self._begin()
        try:
            with tuned_gc(self.tune_gc):
                await self.env.run(self.done, realtime=realtime, speed=speed)
        except asyncio.CancelledError:
            self.interrupted = True
        return self._end(setup)

    def _fault_report(self) -> dict:
        """What happened to each fault (who detected it, how, how late), suspicions
        raised and refuted, healthy UUVs left out, Theorem 1 before/after detection."""
        broke = {e.uuv: e.t for e in self.events if e.kind == "fault"}
        detections: dict[int, dict] = {}
        for e in self.events:
            if e.kind == "fault_detected" and e.data["faulty"] not in detections:
                f = e.data["faulty"]
                detections[f] = {
                    "by": e.uuv,
                    "how": e.data["how"],
                    "waypoint": bool(e.data.get("waypoint", False)),
                    "latency_s": None if f not in broke else round(e.t - broke[f], 3),
                    "healthy": f not in self.faulty,
                }
        first = min((broke[f] + d["latency_s"] for f, d in detections.items()
                     if d["latency_s"] is not None), default=None)  # fmt: skip
        t1 = [e.t for e in self.events if e.kind == "theorem1_violation"]
        return {
            "detections": detections,
            "false_detections": sum(1 for d in detections.values() if d["healthy"]),
            "faults_undetected": sorted(set(broke) - set(detections)),
            "suspicions_raised": sum(1 for e in self.events if e.kind == "suspected"),
            "suspicions_refuted": sum(1 for e in self.events if e.kind == "suspicion_refuted")
            + sum(1 for e in self.events if e.kind == "refuted"),
            "theorem1_events_before_detection": sum(1 for t in t1 if first is None or t < first),
            "theorem1_events_after_detection": sum(
                1 for t in t1 if first is not None and t >= first
            ),
            "encounter_requests": sum(a.encounter_requests for a in self.agents),
            "encounters_confirmed": sum(a.encounters for a in self.agents),
        }

    def _result(self, setup: RunSetup) -> RunResult:
        w = self.world
        stats = self.channel.stats()
        healthy = [u for u in range(self.n) if u not in self.faulty]
        enc = np.asarray(self.encounter_distances)
        arrived_all = self._all_arrived()
        if self.rendezvous_t is not None and arrived_all:
            # the last encounter: a UUV the root stopped waiting for may arrive later
            last = [self.arrival[u] for u in self.must_arrive if u in self.arrival]
            self.rendezvous_t = max([self.rendezvous_t, *last])
        success = self.rendezvous_t is not None and arrived_all
        summary = {
            "success": success,
            # the last encounter of a successful run; a failed run has none (model §7)
            "rendezvous_time_s": self.rendezvous_t if success else None,
            # healthy UUVs connected to the root that did not reach it (empty on success)
            "not_arrived": sorted(self._required() - self._arrived_now()),
            "n_uuvs": self.n,
            "n_healthy": len(healthy),
            # healthy UUVs connected to the root in truth when the last tree was built
            # (the root included), and how many of them reached it
            "n_connected": 1 + len(self._required()),
            "n_arrived": 1 + len(self._arrived_now()),
            "root": self.root,
            "arrival_time_s": {u: self.arrival.get(u) for u in range(self.n)},
            "path_length_m": {u: round(float(w.path_length[u]), 3) for u in range(self.n)},
            "tree_depth": self.trees[0]["depth"] if self.trees else None,
            "tree_depths": [t["depth"] for t in self.trees],
            "rebuilds": max(0, len(self.trees) - 1),
            # fleet power levels above the nominal P0 that a rebuild adopted, and how
            # many UUVs asked for one (several left-out UUVs may ask at once)
            "power_raises": len({e.data["p0_db"] for e in self.events if e.kind == "power_raised"}),
            "power_raise_requests": sum(1 for e in self.events if e.kind == "power_raised"),
            "final_p0_db": float(w.p0[w.healthy].max()) if w.healthy.any() else None,
            # sent: one per send (a broadcast once); received: one per reception (a
            # broadcast once per receiver that got it), so received can exceed sent
            "messages_sent": stats["sent"],
            "messages_received": stats["delivered"],
            "messages_lost": stats.get("lost", {}),
            "messages_collided": stats.get("collided", {}),
            "bfs_broadcasts": {a.id: a.bfs_broadcasts for a in self.agents},
            **self.handshakes.summary({a.id: a.bfs_broadcasts for a in self.agents}),
            **self.bfs,
            "theorem1_violations": self.t1_samples,
            "theorem1_violating_uuvs": len(self.t1_uuvs),
            "theorem1_causes": dict(self.t1_causes),
            "obstacle_contacts": int(w.contacts.sum()),
            "obstacle_penetrations": int(w.penetrations),
            "min_uuv_distance_m": None if np.isinf(self.min_distance) else self.min_distance,
            "encounter_distance_m": (
                {"median": float(np.median(enc)), "min": float(enc.min()), "max": float(enc.max())}
                if enc.size
                else None
            ),
            "faulty": {u: k for u, k in sorted(self.faulty.items())},
            **self._fault_report(),
            # every fault that happened (random ones drawn from the seed), and the faults
            # timed from a stop flood that never came
            "faults": self.fault_log,
            "faults_not_triggered": [
                {"uuv": f.uuv, "delay_s": f.time_s, "kind": f.kind} for f in self._after_stop
            ],
            # healthy UUVs (the root included) that did not arrive, and whether the healthy
            # fleet could be connected at full power where it ended (model §10)
            "healthy_left_out": len(set(healthy) - {self.root} - self._arrived_now()),
            "healthy_connectable": healthy_connectable(
                w.positions,
                w.healthy,
                self.obstacles,
                self.signal,
                self.thresholds.p_thres_db,
                self.scenario.faults.power_max_db,
            ),
            "thresholds": {
                "p_thres_db": self.thresholds.p_thres_db,
                "p_e_db": self.thresholds.p_e_db,
            },
            "sim_time_s": float(self.env.now),
            # stopped by the user (Ctrl-C on a real-time run) before rendezvous or t_max
            "interrupted": self.interrupted,
            "ticks": w.ticks,
            "seed": self.seed,
            "scenario": self.scenario.name,
            "scenario_hash": config_hash(self.scenario),
            # the deployed world (a seed's or a world file's): docs/world-file.md
            "world_hash": world_hash(self.deployed),
            "version": __version__,
            "wall_time_s": time.perf_counter() - self.wall_start,
        }
        times, trajectory, status = self.trajectory.finish()
        return RunResult(
            summary=summary,
            setup=setup,
            times=times,
            trajectory=trajectory,
            status=status,
            events=self.events,
            tree_edges=self.trees,
        )
