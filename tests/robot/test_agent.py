"""The UUV agent: Algorithm 1 against networkx, and proof that agents cannot reach truth."""

from __future__ import annotations

import ast
import gc
import inspect
from pathlib import Path

import networkx as nx
import numpy as np
import pytest
import simpy

import uuvnet.robot.agent
from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.physics.obstacles import Obstacle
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
        for b in a.heard:
            if a.id in sim.agents[b].heard:
                g.add_edge(a.id, b)
    return g


@pytest.mark.parametrize("seed", range(8))
def test_equal_delays_tree_hops_equal_networkx_shortest_paths(seed):
    sim = build_tree("quick", seed, EQUAL_DELAYS)
    g = measured_graph(sim)
    root = sim.scenario.fleet.root_id
    ref = nx.single_source_shortest_path_length(g, root)
    assert len(ref) == sim.n  # G0 connected: the tree spans the fleet
    assert {a.id: a.hops for a in sim.agents} == ref
    # the paper's claim under synchronous rounds: exactly one broadcast per UUV
    assert all(a.bfs_broadcasts == 1 for a in sim.agents)


@pytest.mark.parametrize("seed", range(3))
def test_equal_delays_paper_fleet(seed):
    sim = build_tree("paper", seed, EQUAL_DELAYS)
    ref = nx.single_source_shortest_path_length(measured_graph(sim), sim.root)
    assert {a.id: a.hops for a in sim.agents} == ref


def check_tree(sim: Simulation) -> None:
    g = measured_graph(sim)
    root = sim.root
    ref = nx.single_source_shortest_path_length(g, root)
    for a in sim.agents:
        if a.id == root:
            assert a.parent is None and a.hops == 0
            continue
        assert g.has_edge(a.id, a.parent), "parent must be a measured neighbour"
        assert sim.agents[a.parent].hops == a.hops - 1
        assert a.hops == ref[a.id]
        assert a.path[0] == a.parent and a.path[-1] == root
        assert a.id in sim.agents[a.parent].children
    # children and descendants agree with the parent pointers
    tree = nx.DiGraph([(a.parent, a.id) for a in sim.agents if a.parent is not None])
    for a in sim.agents:
        assert set(a.descendants) == nx.descendants(tree, a.id)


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
    parents = {a.parent for a in sim.agents}
    for a in sim.agents:
        assert a.is_leaf == (a.id not in parents)


# ------------------------------------------------------------------ architecture

FORBIDDEN_MODULES = {
    "uuvnet.sim.world",
    "uuvnet.acoustics.channel",
    "uuvnet.physics.obstacles",
    "uuvnet.sim.deployment",
    "uuvnet.sim.simulation",
    "uuvnet.sim.checks",
    "uuvnet.app.recording",
}


def test_agent_module_imports_no_truth():
    tree = ast.parse(Path(inspect.getfile(uuvnet.robot.agent)).read_text())
    imported = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module:
            imported.add(node.module)
        elif isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
    assert imported.isdisjoint(FORBIDDEN_MODULES), imported & FORBIDDEN_MODULES
    allowed_uuvnet = {
        "uuvnet.core.config",
        "uuvnet.physics.gradient",
        "uuvnet.acoustics.messages",
        "uuvnet.acoustics.modem",
        "uuvnet.robot.ports",
        "uuvnet.robot.membership",
    }
    assert {m for m in imported if m.startswith("uuvnet")} <= allowed_uuvnet


def foreign_process(obj: object, agent: object) -> bool:
    """A SimPy process that is not the agent's own (it waits on a shared event)."""
    if not isinstance(obj, simpy.Process):
        return False
    frame = obj._generator.gi_frame
    return frame is None or frame.f_locals.get("self") is not agent


def reachable(root: object) -> list[object]:
    """Every object reachable from ``root``, crossing neither the shared SimPy clock nor
    the processes of others that happen to wait on an event the agent shares (the
    channel's outbox, the telemetry wake-up): SimPy's scheduling, not agent state."""
    seen: dict[int, object] = {}
    stack = [root]
    while stack:
        obj = stack.pop()
        if id(obj) in seen or isinstance(obj, simpy.Environment):
            continue
        if inspect.ismodule(obj) or isinstance(obj, type) or foreign_process(obj, root):
            continue
        seen[id(obj)] = obj
        stack.extend(gc.get_referents(obj))
    return list(seen.values())


def test_agent_holds_no_reference_to_world_state():
    sim = build_tree("quick", 0)
    world_arrays = {id(sim.world.positions), id(sim.world.attitudes), id(sim.world.rot)}
    for agent in sim.agents[:4]:
        objs = reachable(agent)
        kinds = {type(o).__name__ for o in objs}
        assert {"Body", "Modem", "Telemetry", "Mailbox", "AgentParams"} <= kinds
        for obj in objs:
            assert not isinstance(obj, (World, AcousticChannel, Simulation, Obstacle))
            assert id(obj) not in world_arrays
            if isinstance(obj, np.ndarray):
                assert obj.shape != sim.world.positions.shape or sim.n == 6


def test_reference_walk_would_catch_a_cheating_agent():
    """Negative control: an agent given the world is caught by the same walk."""
    sim = build_tree("quick", 0)
    agent = sim.agents[0]
    agent.map_of_everything = {"truth": sim.world}
    assert any(isinstance(o, World) for o in reachable(agent))


def _fault_sim():
    from uuvnet.app.scenarios import load_scenario_with_path

    overrides = {
        "faults.schedule": [{"time_s": 2.0, "kind": "dead", "uuvs": [7]}],
        "channel.loss_probability": 0.2,
    }
    scenario, path = load_scenario_with_path("quick", overrides)
    return Simulation(scenario, 1, base_dir=path.parent)


def _told_of_fault(agent, sim) -> bool:
    """Does anything reachable from the agent hold the fault schedule, its events, the
    channel's loss model or the simulation's record of who broke?"""
    schedule = sim.scenario.faults.schedule
    forbidden = {id(schedule), id(sim.faulty), id(sim.scenario.channel)}
    forbidden |= {id(ev) for ev in schedule}
    for obj in reachable(agent):
        if id(obj) in forbidden or type(obj).__name__ in ("FaultEvent", "ChannelConfig"):
            return True
    return False


def test_agent_is_never_told_of_a_fault():
    """Protocol settings come from the agent's own params, not the fault schedule or the
    channel: with a schedule and a lossy channel, same params as without them (except
    nothing), and nothing reachable from an agent holds the schedule."""
    sim = _fault_sim()
    plain = build_tree("quick", 1)
    for a, b in zip(sim.agents, plain.agents, strict=True):
        assert a.params.detect_faults and a.params.repeat_floods
        assert vars_equal(a.params, b.params)
        assert not _told_of_fault(a, sim)


def test_told_of_fault_walk_would_catch_an_agent_given_the_schedule():
    """Negative control: an agent handed the schedule is caught."""
    sim = _fault_sim()
    agent = sim.agents[3]
    agent.hint = sim.scenario.faults.schedule
    assert _told_of_fault(agent, sim)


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
