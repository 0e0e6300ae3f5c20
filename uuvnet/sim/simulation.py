"""Wires one run together: world, acoustic channel and one agent per UUV, in one SimPy env.

The simulation is the only place that sees both truth and the agents: it injects the
fault schedule, turns agent telemetry into :class:`~uuvnet.core.observe.Event` objects for the
observers, checks Theorem 1 and the BFS tree against references, and builds the
:class:`~uuvnet.sim.results.RunResult`.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.core.config import Scenario, config_hash
from uuvnet.core.observe import Event, Observer, RunSetup, UUVStatus
from uuvnet.core.version import __version__
from uuvnet.physics.frames import random_attitudes
from uuvnet.physics.obstacles import build_obstacles
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.robot.agent import AgentParams, UUVAgent
from uuvnet.robot.ports import Telemetry
from uuvnet.sim.checks import (
    Theorem1Monitor,
    bfs_check,
    connected_to,
    discovered_graph,
    link_pairs,
)
from uuvnet.sim.deployment import deploy
from uuvnet.sim.results import RunResult
from uuvnet.sim.world import World

RNG_STREAMS = ("obstacles", "deployment", "attitudes", "sensing", "channel", "faults")


def rng_streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent, reproducible random streams per concern, all from one seed."""
    children = np.random.SeedSequence(seed).spawn(len(RNG_STREAMS))
    return {name: np.random.default_rng(s) for name, s in zip(RNG_STREAMS, children, strict=True)}


class Simulation:
    """One run of a scenario with one seed."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int | None = None,
        observers: Sequence[Observer] = (),
        base_dir: str | Path | None = None,
        record_trajectory: bool = True,
    ) -> None:
        self.wall_start = time.perf_counter()
        self.scenario = scenario
        self.seed = scenario.run.seed if seed is None else int(seed)
        self.observers = list(observers)
        self.record_trajectory = record_trajectory
        rngs = rng_streams(self.seed)
        self.rng_faults = rngs["faults"]
        base = Path(base_dir) if base_dir is not None else Path.cwd()
        self.obstacles = build_obstacles(scenario, rngs["obstacles"], base)
        self.signal = SignalModel(scenario.signal)
        self.thresholds = thresholds(self.signal, scenario.fleet)
        positions = deploy(scenario, self.obstacles, rngs["deployment"])
        self.n = len(positions)
        self.env = simpy.Environment()
        th = self.thresholds
        self.world = World(
            self.env,
            scenario,
            positions,
            random_attitudes(self.n, rngs["attitudes"]),
            self.obstacles,
            self.signal,
            detect_floor_db=th.p_thres_db - scenario.channel.comm_margin_db,
            rng=rngs["sensing"],
        )
        self.channel = AcousticChannel(
            self.env, scenario.channel, self.world, rngs["channel"], self.observers
        )
        self.telemetry = Telemetry(self.env)
        offsets = self.world.offsets
        self.agents = [
            UUVAgent(
                self.env,
                AgentParams.from_scenario(scenario, i, th.p_thres_db, th.p_e_db, offsets),
                self.world.bodies[i],
                self.channel.modem(i),
                self.telemetry,
            )
            for i in range(self.n)
        ]
        self.root = scenario.fleet.root_id
        # fault detection, rebuilds and power raising: the agents' protocol switch
        self.fault_handling = self.agents[0].params.detect_faults
        self.events: list[Event] = []
        self.trees: list[dict] = []
        self.bfs: dict = {}
        self.arrival: dict[int, float] = {}
        self.encounter_distances: list[float] = []
        self.faulty: dict[int, str] = {}
        self.rendezvous_t: float | None = None
        self.must_arrive: set[int] = set()  # healthy UUVs connected to the root (truth)
        self.arrival_epoch: dict[int, int] = {}
        self._winding_down = False
        self.tree_epoch = 0
        self.done = self.env.event()
        self.times: list[float] = []
        self.traj: list[np.ndarray] = []
        self.stat: list[np.ndarray] = []
        self.t1_samples = 0
        self.t1_uuvs: set[int] = set()
        self.t1_causes: Counter[str] = Counter()
        self._t1_open: set[tuple[int, int | None]] = set()
        self.min_distance = np.inf
        self.p_link = th.p_thres_db - scenario.run.theorem1_margin_db
        self.t1_monitor = Theorem1Monitor(
            self.obstacles, self.signal, self.p_link, blocked=self.world.los_blocked
        )
        self.world.tick_hooks.append(self._on_tick)

    # ------------------------------------------------------------ observers
    def _emit(self, event: Event) -> None:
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
    def _telemetry_loop(self):
        while True:
            yield self.telemetry.wait()
            for t, kind, uuv, data in self.telemetry.drain():
                self._handle(t, kind, uuv, data)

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
            self.arrival_epoch[uuv] = data["epoch"]
        elif kind == "rendezvous":
            self.rendezvous_t = t
            if not self._winding_down:
                self._winding_down = True
                self.env.process(self._wind_down())
        self._emit(Event(t, kind, uuv, data))

    def _required(self) -> set[int]:
        """Healthy UUVs that must reach the root (connected to it in truth)."""
        return self.must_arrive - set(self.faulty)

    def _arrived_now(self) -> set[int]:
        """Those of them that reached it in the current tree's epoch."""
        return {u for u in self._required() if self.arrival_epoch.get(u) == self.tree_epoch}

    def _all_arrived(self) -> bool:
        return self._arrived_now() == self._required()

    def _wind_down(self):
        """After the root's rendezvous, let the movers hear their last confirmation (on a
        lossy channel a reply may need a retry, at most a few encounter timeouts). With
        fault handling on, UUVs left out of the tree may still raise their power and
        rebuild: then the run goes on until they too have arrived (or ``t_max``)."""
        m = self.scenario.motion
        deadline = self.env.now + m.encounter_timeout_s * (self.scenario.channel.max_retries + 1)
        patient = self.fault_handling
        while True:
            yield self.env.timeout(m.dt_s)
            if self._all_arrived() or (self.env.now >= deadline and not patient):
                break
        self.done.succeed()

    def _snapshot_tree(self, epoch: int, root: int) -> dict:
        """Read the tree the agents built (instrumentation, not protocol)."""
        agents = [a for a in self.agents if a.alive and a.epoch == epoch]
        members = {root} | set(self.agents[root].descendants)
        edges = [(a.id, a.parent) for a in agents if a.id in members and a.parent is not None]
        hops = {a.id: a.hops for a in agents if a.id in members}
        heard = {a.id: set(a.heard) for a in agents}
        graph = discovered_graph(heard, {a.id for a in agents})
        check = bfs_check(graph, root, hops, {a.id: a.parent for a in agents if a.id in members})
        depth = int(max(hops.values())) if hops else 0
        w = self.world
        # with power raising on, "connected" means connected at the maximum power
        p0 = w.p0
        if self.fault_handling:
            p0 = np.maximum(w.p0, self.scenario.faults.power_max_db)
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

    def _fault_schedule(self):
        rng = self.rng_faults
        for ev in sorted(self.scenario.faults.schedule, key=lambda e: e.time_s):
            if ev.time_s > self.env.now:
                yield self.env.timeout(ev.time_s - self.env.now)
            if ev.uuvs is not None:
                victims = [u for u in ev.uuvs if u not in self.faulty]
            else:
                pool = [
                    u
                    for u in range(self.n)
                    if u not in self.faulty and (ev.include_root or u != self.root)
                ]
                k = min(ev.count, len(pool))
                victims = sorted(rng.choice(pool, size=k, replace=False).tolist()) if k else []
            for u in victims:
                self.faulty[u] = ev.kind
                self.world.break_uuv(u, ev.kind)
                self.agents[u].crash()
                self.channel.disable(u)
                self._emit(Event(self.env.now, "fault", u, {"kind": ev.kind}))

    def _on_tick(self, t: float) -> None:
        world = self.world
        status = world.status()
        if self.arrival:
            arrived = np.fromiter(self.arrival, int)
            ok = status[arrived] == int(UUVStatus.IDLE)
            status[arrived[ok]] = int(UUVStatus.ARRIVED)
        if self.record_trajectory:
            self.times.append(t)
            self.traj.append(world.positions.copy())
            self.stat.append(status)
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
        # pauses for encounter handshakes included (the pilot publishes its target)
        targets = np.fromiter(
            (-1 if b.target is None else b.target for b in w.bodies), np.int64, self.n
        )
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
    def run(self) -> RunResult:
        """Run to rendezvous or ``t_max``; return the results."""
        setup = self._setup()
        for obs in self.observers:
            obs.on_setup(setup)
        self._emit(Event(0.0, "deployed", None, {"n": self.n, "root": self.root}))
        env = self.env
        env.process(self.world.run())
        env.process(self._telemetry_loop())
        if self.scenario.faults.schedule:
            env.process(self._fault_schedule())
        t_max = self.scenario.run.t_max_s
        env.run(until=self.done | env.timeout(t_max))
        if self.rendezvous_t is None:
            self._emit(Event(env.now, "timeout", None, {"t_max_s": t_max}))
        result = self._result(setup)
        for obs in self.observers:
            obs.on_finish(result)
        return result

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
            "healthy_left_out": len(self._required() - self._arrived_now()),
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
        summary = {
            "success": self.rendezvous_t is not None and arrived_all,
            "rendezvous_time_s": self.rendezvous_t,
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
            "messages_sent": stats["sent"],
            "messages_delivered": stats["delivered"],
            "messages_lost": stats.get("lost", {}),
            "messages_collided": stats.get("collided", {}),
            "bfs_broadcasts": {a.id: a.bfs_broadcasts for a in self.agents},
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
            "thresholds": {
                "p_thres_db": self.thresholds.p_thres_db,
                "p_e_db": self.thresholds.p_e_db,
            },
            "sim_time_s": float(self.env.now),
            "ticks": w.ticks,
            "seed": self.seed,
            "scenario": self.scenario.name,
            "scenario_hash": config_hash(self.scenario),
            "version": __version__,
            "wall_time_s": time.perf_counter() - self.wall_start,
        }
        n = self.n
        return RunResult(
            summary=summary,
            setup=setup,
            times=np.asarray(self.times),
            trajectory=np.asarray(self.traj) if self.traj else np.zeros((0, n, 3)),
            status=np.asarray(self.stat) if self.stat else np.zeros((0, n), dtype=int),
            events=self.events,
            tree_edges=self.trees,
        )
