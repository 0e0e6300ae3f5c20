"""The UUV agent: Algorithm 1 against networkx, and proof that agents cannot reach truth."""

from __future__ import annotations

import ast
import importlib
import inspect
from dataclasses import replace
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
import simpy

import uuvnet.robot.agent
import uuvnet.robot.autopilot
import uuvnet.robot.ports
from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.acoustics.mailbox import Mailbox
from uuvnet.acoustics.modem import Modem, Outbox
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.physics.obstacles import Obstacle, ObstacleField
from uuvnet.robot.agent import UUVAgent
from uuvnet.robot.ports import Body, Telemetry, TelemetryFeed
from uuvnet.sim.asyncio_driver import AsyncAgenda
from uuvnet.sim.shell import Shell
from uuvnet.sim.simulation import Simulation
from uuvnet.sim.world import World

EQUAL_DELAYS = {"channel.sound_speed_m_s": 1e12, "channel.processing_s": 0.01}


def build_tree(name: str, seed: int, overrides: dict | None = None) -> Simulation:
    """Run only until the tree is built and the fleet starts (a few seconds)."""
    scenario, path = load_scenario_with_path(name, {"run.t_max_s": 6.0, **(overrides or {})})
    sim = Simulation(scenario, seed, base_dir=path.parent, record_trajectory=False)
    sim.run()
    return sim


def measured_graph(sim: Simulation) -> nx.Graph:
    """Neighbour graph of section 3.3 rebuilt here from what each agent measured."""
    g = nx.Graph()
    g.add_nodes_from(range(sim.n))
    for a in sim.agents:
        for b in a.tree.heard:
            if a.id in sim.agents[b].tree.heard:
                g.add_edge(a.id, b)
    return g


@pytest.mark.parametrize("seed", range(8))
def test_equal_delays_tree_hops_equal_networkx_shortest_paths(seed):
    sim = build_tree("quick", seed, EQUAL_DELAYS)
    g = measured_graph(sim)
    root = sim.scenario.fleet.root_id
    ref = nx.single_source_shortest_path_length(g, root)
    assert len(ref) == sim.n  # G0 connected: the tree spans the fleet
    assert {a.id: a.tree.hops for a in sim.agents} == ref
    # the paper's claim under synchronous rounds: exactly one broadcast per UUV
    assert all(a.bfs_broadcasts == 1 for a in sim.agents)


@pytest.mark.parametrize("seed", range(3))
def test_equal_delays_paper_fleet(seed):
    sim = build_tree("paper", seed, EQUAL_DELAYS)
    ref = nx.single_source_shortest_path_length(measured_graph(sim), sim.root)
    assert {a.id: a.tree.hops for a in sim.agents} == ref


def check_tree(sim: Simulation) -> None:
    g = measured_graph(sim)
    root = sim.root
    ref = nx.single_source_shortest_path_length(g, root)
    for a in sim.agents:
        if a.id == root:
            assert a.tree.parent is None and a.tree.hops == 0
            continue
        assert g.has_edge(a.id, a.tree.parent), "parent must be a measured neighbour"
        assert sim.agents[a.tree.parent].tree.hops == a.tree.hops - 1
        assert a.tree.hops == ref[a.id]
        assert a.tree.path[0] == a.tree.parent and a.tree.path[-1] == root
        assert a.id in sim.agents[a.tree.parent].tree.children
    # children and descendants agree with the parent pointers
    tree = nx.DiGraph([(a.tree.parent, a.id) for a in sim.agents if a.tree.parent is not None])
    for a in sim.agents:
        assert set(a.tree.descendants) == nx.descendants(tree, a.id)


def test_late_message_reparents_and_rebroadcasts():
    """With distance-dependent delays a later hop count can improve an earlier one."""
    sim = build_tree("paper", 4)
    counts = [a.bfs_broadcasts for a in sim.agents]
    assert max(counts) > 1
    check_tree(sim)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_distance_delays_give_valid_tree(seed):
    check_tree(build_tree("paper", seed))


def test_start_is_flooded_and_leaves_are_leaves():
    sim = build_tree("quick", 2)
    assert all(a.started.triggered for a in sim.agents)
    parents = {a.tree.parent for a in sim.agents}
    for a in sim.agents:
        assert a.tree.is_leaf == (a.id not in parents)


# ------------------------------------------------------------------ architecture

FORBIDDEN_MODULES = {
    "uuvnet.sim.world",
    "uuvnet.sim.autopilots",
    "uuvnet.sim.medium",
    "uuvnet.acoustics.channel",
    "uuvnet.physics.obstacles",
    "uuvnet.sim.deployment",
    "uuvnet.sim.simulation",
    "uuvnet.sim.checks",
    "uuvnet.app.recording",
}


def _imports(module) -> set[str]:
    tree = ast.parse(Path(inspect.getfile(module)).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
    return imported


@pytest.mark.parametrize(
    "name",
    [
        "agent",
        "journey",
        "detector",
        "params",
        "tree",
        "steering",
        "membership",
        "waypoints",
        "epochs",
        "loss",
    ],
)
def test_agent_module_imports_no_truth(name):
    """The agent and its parts import only messages, modem, ports, physics math, core
    and each other: never the channel, the world or sim."""
    imported = _imports(importlib.import_module(f"uuvnet.robot.{name}"))
    assert imported.isdisjoint(FORBIDDEN_MODULES), imported & FORBIDDEN_MODULES
    allowed_uuvnet = {
        "uuvnet.core.config",
        "uuvnet.physics.gradient",
        "uuvnet.robot.messages",
        "uuvnet.acoustics.modem",
        "uuvnet.robot.autopilot",
        "uuvnet.robot.ports",
        "uuvnet.robot.membership",
        "uuvnet.robot.tree",
        "uuvnet.robot.steering",
        "uuvnet.robot.requests",
        "uuvnet.robot.params",
        "uuvnet.robot.waypoints",
        "uuvnet.robot.epochs",
        "uuvnet.robot.loss",
        "uuvnet.robot.journey",
        "uuvnet.robot.detector",
        "uuvnet.robot.timing",
    }
    assert {m for m in imported if m.startswith("uuvnet")} <= allowed_uuvnet


def test_autopilot_and_ports_import_only_onboard_math():
    """The onboard autopilot is the UUV's own controller: eqs 10-17 and nothing of truth,
    of the channel or of the simulation (the world imports it, never the reverse)."""
    autopilot = _imports(uuvnet.robot.autopilot)
    assert {m for m in autopilot if m.startswith("uuvnet")} == {"uuvnet.physics.gradient"}
    ports = _imports(uuvnet.robot.ports)
    assert {m for m in ports if m.startswith("uuvnet")} == {
        "uuvnet.robot.autopilot",
        "uuvnet.robot.requests",
    }


#: what no agent may reach: truth, and the simulation's side of the ports
TRUTH_TYPES = (
    World,
    AcousticChannel,
    ObstacleField,
    Obstacle,
    Simulation,
    Shell,
    AsyncAgenda,
    TelemetryFeed,
)


def leaks(agent: UUVAgent, sim: Simulation, objs: list[object]) -> list[str]:
    """What of truth or of other UUVs the objects reachable from ``agent`` contain."""
    w = sim.world
    truth = {"positions": w.positions, "attitudes": w.attitudes, "rot": w.rot, "p0": w.p0}
    truth |= {"offsets": w.offsets, "speed": w.speed, "direction": w.direction}
    truth |= {"target": w.target, "sensed_tick": w.sensed_tick}
    aps = w._autopilots  # every UUV's autopilot row: its state lives on the truth side
    truth |= {f"autopilot {k}": v for k, v in vars(aps).items() if isinstance(v, np.ndarray)}
    found = []
    for obj in objs:
        if isinstance(obj, TRUTH_TYPES):
            found.append(type(obj).__name__)
        elif isinstance(obj, Body | Modem | Telemetry) and obj.uuv_id != agent.id:
            found.append(f"{type(obj).__name__} of u{obj.uuv_id}")
        elif isinstance(obj, UUVAgent) and obj is not agent:
            found.append(f"agent u{obj.id}")
        elif isinstance(obj, Outbox) and obj is not agent.modem._outbox:
            found.append("another outbox")
        elif isinstance(obj, Mailbox):
            found.append("a mailbox")
        elif isinstance(obj, simpy.Environment):
            found.append("an environment" + (" (truth's)" if obj is sim.env else ""))
        elif isinstance(obj, simpy.Event):
            found.append("a SimPy event")
        elif isinstance(obj, np.ndarray):
            found += [f"world {k} array" for k, a in truth.items() if np.shares_memory(obj, a)]
    return found


def _array_roots(objs) -> dict[int, np.ndarray]:
    """The memory owners of every array among ``objs`` (a view's base chain, to its end)."""
    roots = {}
    for obj in objs:
        if isinstance(obj, np.ndarray):
            while isinstance(obj.base, np.ndarray):
                obj = obj.base
            roots[id(obj)] = obj
    return roots


def _own_arrays(agent: UUVAgent) -> list[np.ndarray]:
    """The arrays one UUV's handles hold: its readings, command, offsets, autopilot law."""
    body = agent.body
    out = [*body.latest.values(), body.direction, agent.params.sensor_offsets]
    if body._engage is not None:
        out += [body._engage.law.pinv, body._engage.law.row_sums]
    return [a for a in out if isinstance(a, np.ndarray)]


def walk_mid_run(walk, at_s: float = 8.0, plant=None) -> tuple[Simulation, dict[int, list[str]]]:
    """Run quick seed 0 and, at the first tick after ``at_s`` when most agents have events
    queued or their autopilot engaged (the fleet moving), walk from every agent;
    ``plant(sim)`` runs just before. Also flags an agent that reaches memory of another
    UUV's handles (readings, command, offsets, autopilot law: a view's base is the whole
    array)."""
    scenario, path = load_scenario_with_path("quick", {"run.t_max_s": at_s + 10.0})
    sim = Simulation(scenario, 0, base_dir=path.parent, record_trajectory=False)
    found: dict[int, list[str]] = {}
    queued: list[int] = []
    engaged: list[int] = []

    def waits(agent: UUVAgent) -> bool:  # the journey waits for a sample, a signal or a timer
        return agent.journey.gi_frame is not None and agent.journey.gi_yieldfrom is not None

    def inspect_now(t: float) -> None:
        aps = sim.world._autopilots
        busy = sum(waits(a) or bool(aps.on[a.id]) for a in sim.agents)
        asleep = sum(bool(aps.on[a.id]) for a in sim.agents)
        if found or t < at_s or busy < sim.n // 2 or asleep < 3:
            return  # walk when most are busy and several sleep under their autopilot
        if plant is not None:
            plant(sim)
        # the walk is not blind: truth's own queue does lead to the world
        assert any(isinstance(o, World) for o in walk(sim.env))
        reach: dict[int, set[int]] = {}
        for agent in sim.agents:
            objs = walk(agent)
            ids = {id(o) for o in objs}
            # it went through the agent's activities, their suspended frames (down the
            # yield-from chain) and the requests and signals they wait on
            for gen in agent.activities:
                assert id(gen) in ids
            inner = agent.journey
            while inner is not None:
                assert id(inner) in ids
                inner = getattr(inner, "gi_yieldfrom", None)
            if waits(agent):
                queued.append(agent.id)
            if aps.on[agent.id]:  # asleep: the journey waits for its autopilot's wake
                engaged.append(agent.id)
                assert agent.body.engaged and id(agent.body) in ids
            found[agent.id] = leaks(agent, sim, objs)
            reach[agent.id] = set(_array_roots(objs)) if not found[agent.id] else set()
        # memory that one UUV's handles hold and another agent reaches (a shared batch)
        for other in sim.agents:
            for key in _array_roots(_own_arrays(other)):
                who = {u for u, keys in reach.items() if key in keys and u != other.id}
                for u in sorted(who):
                    found[u].append(f"an array of u{other.id}")

    sim.world.tick_hooks.append(inspect_now)
    sim.run()
    assert len(found) == sim.n
    assert len(queued) + len(engaged) >= sim.n // 2  # most agents were busy when walked
    assert len(engaged) >= 3  # and several of them asleep under their autopilot
    return sim, found


def test_no_agent_reaches_truth_or_another_uuv(walk):
    sim, found = walk_mid_run(walk)
    assert sim.agents[0].journey.gi_frame is not None and (sim.world.speed > 0).any()
    assert found == {a.id: [] for a in sim.agents}
    for agent in sim.agents:
        offsets = agent.params.sensor_offsets
        assert not offsets.flags.writeable and not np.shares_memory(offsets, sim.world.offsets)
        np.testing.assert_array_equal(offsets, sim.world.offsets)
        with pytest.raises(ValueError):
            offsets[0, 0] = 1.0


def _plant_in_port(sim: Simulation) -> None:
    sim.agents[2].telemetry._queue.append((0.0, "x", 2, {"truth": sim.world}))


def _plant_in_callback(sim: Simulation) -> None:
    world = sim.world
    sim.agents[3].effects.after(100.0, lambda: world.tick())  # a timer that calls truth


def _plant_shell_handle(sim: Simulation) -> None:
    sim.agents[4].wake = sim.shells[4].deliver  # the driver's side of its own port


def _plant_other_modem(sim: Simulation) -> None:
    sim.agents[5].spare = sim.agents[6].modem


def _plant_array_view(sim: Simulation) -> None:
    sim.agents[7].body.direction = sim.world.positions[7]  # a view, not a copy


def _plant_autopilot_log_view(sim: Simulation) -> None:
    sim.agents[8].body.latest[0] = sim.world._autopilots.log_dir[8, 0]  # a row, not a copy


def _plant_shared_readings(sim: Simulation) -> None:
    batch = np.zeros((2, 6))  # one sample batch, a row handed to each of two UUVs
    sim.agents[9].body.latest[0] = batch[0]
    sim.agents[10].body.latest[0] = batch[1]


@pytest.mark.parametrize(
    ("plant", "uuvs", "expect"),
    [
        (_plant_in_port, (2,), "World"),
        (_plant_in_callback, (3,), "World"),
        (_plant_shell_handle, (4,), "Shell"),
        (_plant_other_modem, (5,), "Modem of u6"),
        (_plant_array_view, (7,), "world positions array"),
        (_plant_autopilot_log_view, (8,), "world autopilot log_dir array"),
        (_plant_shared_readings, (9,), "an array of u10"),
        (_plant_shared_readings, (10,), "an array of u9"),
    ],
)
def test_walk_finds_a_planted_leak(walk, plant, uuvs, expect):
    """Negative controls: each planted leak is found, and only at the agents it was put in."""
    _, found = walk_mid_run(walk, plant=plant)
    assert all(expect in found[u] for u in uuvs)
    shared = (9, 10) if plant is _plant_shared_readings else uuvs
    assert all(not v for k, v in found.items() if k not in shared)


def _params(overrides: dict) -> list:
    scenario, path = load_scenario_with_path("quick", overrides)
    return [a.params for a in Simulation(scenario, 1, base_dir=path.parent).agents]


def test_agent_behaviour_comes_from_its_protocol_settings_only():
    """Neither a fault schedule nor a lossy channel changes what an agent is told: the
    fleet cannot know that faults will come or how the channel behaves. Its own
    protocol settings (faults.detection, protocol.repeat_reports) do (the control). Its
    modem's bit rate (a property of its own modem, not of the channel's losses) changes
    only the times derived from it (robot/timing.py)."""
    plain = _params({})
    lossy = {
        "faults.schedule": [{"time_s": 2.0, "kind": "dead", "uuvs": [7]}],
        "channel.loss_probability": 0.2,
        "channel.collisions": True, "channel.half_duplex": True,
    }  # fmt: skip
    told = _params(lossy)
    key = repr  # dataclass repr holds every field (arrays by value)
    assert [key(p) for p in told] == [key(p) for p in plain]
    slower = _params({**lossy, "channel.bitrate_bps": 5000.0})
    assert [key(replace(p, slot_s=0.0, packet_s=0.0, rebuild_hop_s=0.5)) for p in slower] == [
        key(p) for p in plain
    ]  # 5000 bit/s: the timeouts stay at their floors, 1 s and 2 s
    assert all(p.rebuild_hop_s > 0.5 for p in slower)  # a flood's hop is slower
    assert all(p.packet_s == pytest.approx(568 / 5000) for p in slower)
    settings = _params({"faults.detection": False, "protocol.repeat_reports": True})
    assert all(not p.detect_faults and p.unreliable_channel for p in settings)
    assert all(p.detect_faults and not p.unreliable_channel for p in plain)


def _fault_sim():
    overrides = {
        "faults.schedule": [{"time_s": 2.0, "kind": "dead", "uuvs": [7]}],
        "channel.loss_probability": 0.2,
    }
    scenario, path = load_scenario_with_path("quick", overrides)
    return Simulation(scenario, 1, base_dir=path.parent)


def _told_of_fault(agent, sim, reachable) -> bool:
    """Does anything reachable from the agent hold the fault schedule, its events, the
    channel's loss model or the simulation's record of who broke?"""
    schedule = sim.scenario.faults.schedule
    forbidden = {id(schedule), id(sim.faulty), id(sim.scenario.channel)}
    forbidden |= {id(ev) for ev in schedule}
    for obj in reachable(agent):
        if id(obj) in forbidden or type(obj).__name__ in ("FaultEvent", "ChannelConfig"):
            return True
    return False


def test_agent_is_never_told_of_a_fault(walk):
    """Protocol settings come from the agent's own params, not the fault schedule or the
    channel: with a schedule and a lossy channel, same params as without them (except
    nothing), and nothing reachable from an agent holds the schedule."""
    sim = _fault_sim()
    plain = build_tree("quick", 1)
    for a, b in zip(sim.agents, plain.agents, strict=True):
        assert a.params.detect_faults and not a.params.unreliable_channel
        assert vars_equal(a.params, b.params)
        assert not _told_of_fault(a, sim, walk)


def test_told_of_fault_walk_would_catch_an_agent_given_the_schedule(walk):
    """Negative control: an agent handed the schedule is caught."""
    sim = _fault_sim()
    agent = sim.agents[3]
    agent.hint = sim.scenario.faults.schedule
    assert _told_of_fault(agent, sim, walk)


def vars_equal(p, q) -> bool:
    import dataclasses

    for f in dataclasses.fields(p):
        x, y = getattr(p, f.name), getattr(q, f.name)
        if isinstance(x, np.ndarray):
            if not np.array_equal(x, y):
                return False
        elif x != y:
            return False
    return True
