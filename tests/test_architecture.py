"""Imports flow one way: app -> sim -> (world, channel, agent) -> physics -> core.

Every module of the package belongs to exactly one layer; a module may import its own
layer's modules and those of the layers below, never above; the module import graph has
no cycle (networkx finds none). Inside the tooling tier the same holds between its parts
(scenario files and errors < recording, plotting, replay, batch < cli).
"""

from __future__ import annotations

import ast
from functools import cache
from pathlib import Path

import networkx as nx
import pytest

PKG = Path(__file__).resolve().parents[1] / "uuvnet"

#: Layers, lowest first. A module may import modules of its own layer or lower ones.
LAYERS: list[tuple[str, ...]] = [
    ("uuvnet.core",),
    ("uuvnet.physics",),
    ("uuvnet.acoustics",),
    ("uuvnet.robot",),
    ("uuvnet.sim",),
    (
        "uuvnet.app.errors",
        "uuvnet.app.scenarios",
        "uuvnet.app.outputs",
        "uuvnet.app.signals",
        "uuvnet.app.progress",
    ),
    (
        "uuvnet.app.replay",
        "uuvnet.app.recording",
        "uuvnet.app.plotting",
        "uuvnet.app.batch",
        "uuvnet.app.report",
        "uuvnet.app.figures",
    ),
    ("uuvnet.app.cli",),
    ("uuvnet",),  # the package's run() API (lazy imports) and __init__ files
]
#: Peers inside one layer that must not import each other.
SEALED_PEERS = {
    "uuvnet.robot": {"uuvnet.acoustics.channel", "uuvnet.sim"},
    "uuvnet.acoustics": {"uuvnet.robot"},
}


def module_name(path: Path) -> str:
    parts = path.relative_to(PKG.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def modules() -> dict[str, Path]:
    return {module_name(p): p for p in PKG.rglob("*.py")}


def imports_of(name: str, path: Path) -> set[str]:
    """uuvnet modules imported by ``name`` (absolute or relative, at any depth)."""
    tree = ast.parse(path.read_text())
    pkg = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            if base.startswith("uuvnet"):
                found.add(base)
                found |= {f"{base}.{a.name}" for a in node.names}
        elif isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.startswith("uuvnet")}
    known = modules()
    return {m for m in found if m in known} - {name}


def layer_of(name: str) -> int:
    best, rank = -1, -1
    for k, prefixes in enumerate(LAYERS):
        for p in prefixes:
            if (name == p or name.startswith(p + ".")) and len(p) > best:
                best, rank = len(p), k
    return rank


def graph() -> nx.DiGraph:
    return _graph(PKG)


@cache
def _graph(_pkg: Path) -> nx.DiGraph:
    g = nx.DiGraph()
    for name, path in modules().items():
        g.add_node(name)
        for m in imports_of(name, path):
            if not name.startswith(m + ".") and m != "uuvnet":  # a package's own __init__
                g.add_edge(name, m)
    return g


def test_every_module_is_in_a_layer():
    unplaced = [m for m in modules() if layer_of(m) < 0]
    assert not unplaced


@pytest.mark.parametrize("name", sorted(modules()))
def test_imports_run_down_the_layers(name):
    mine = layer_of(name)
    up = {m for m in graph().successors(name) if layer_of(m) > mine}
    assert not up, f"{name} imports a higher layer: {sorted(up)}"


def test_no_import_cycle():
    cycles = list(nx.simple_cycles(graph()))
    assert not cycles


@pytest.mark.parametrize("layer", sorted(SEALED_PEERS))
def test_sealed_peers(layer):
    for name in (m for m in modules() if m.startswith(layer + ".")):
        bad = {m for m in graph().successors(name) for f in SEALED_PEERS[layer]
               if m == f or m.startswith(f + ".")}  # fmt: skip
        assert not bad, f"{name} imports {sorted(bad)}"


def _copy_package(tmp_path: Path) -> Path:
    """A copy of the package to plant a fault in (the real one stays untouched)."""
    fake = tmp_path / "uuvnet"
    for p in PKG.rglob("*.py"):
        dst = fake / p.relative_to(PKG)
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_text(p.read_text())
    return fake


def test_negative_control_an_upward_import_is_found(tmp_path, monkeypatch):
    """A planted upward import (physics -> sim) and a planted cycle are both caught."""
    fake = _copy_package(tmp_path)
    signal = fake / "physics" / "signal.py"
    signal.write_text(signal.read_text() + "\nfrom uuvnet.sim.world import World  # planted\n")
    monkeypatch.setattr(__import__(__name__), "PKG", fake)
    up = {m for m in graph().successors("uuvnet.physics.signal") if layer_of(m) > 1}
    assert up == {"uuvnet.sim.world"}
    assert list(nx.simple_cycles(graph()))  # world imports signal: a cycle now


def test_negative_control_acoustics_importing_the_robot_is_found(tmp_path, monkeypatch):
    """The channel knows no message of the protocol: a planted import of the robot's
    messages in the acoustics package breaks its seal (and the layering)."""
    fake = _copy_package(tmp_path)
    channel = fake / "acoustics" / "channel.py"
    channel.write_text(channel.read_text() + "\nfrom uuvnet.robot.messages import HopCount\n")
    monkeypatch.setattr(__import__(__name__), "PKG", fake)
    with pytest.raises(AssertionError, match="uuvnet.robot.messages"):
        test_sealed_peers("uuvnet.acoustics")
    monkeypatch.undo()
    test_sealed_peers("uuvnet.acoustics")  # the real package keeps the seal


def onboard_violations() -> set[str]:
    """What the onboard autopilot imports beyond physics maths: it is the UUV's own
    controller (eqs 10-17), run by the world row by row, so it may know nothing of the
    modem, the agent, the world or the simulation."""
    return {m for m in graph().successors("uuvnet.robot.autopilot") if layer_of(m) != 1}


def test_the_autopilot_imports_only_physics():
    assert "uuvnet.physics.gradient" in set(graph().successors("uuvnet.robot.autopilot"))
    assert not onboard_violations()
    # the world's autopilot pass runs it (the world hands out its wakes); the agent and
    # its body hand it over; nothing else reaches in
    users = {m for m in graph().predecessors("uuvnet.robot.autopilot")}
    assert users == {
        "uuvnet.robot.agent",
        "uuvnet.robot.ports",
        "uuvnet.sim.autopilots",
        "uuvnet.sim.world",
    }


def test_negative_control_a_planted_autopilot_import_is_found(tmp_path, monkeypatch):
    fake = _copy_package(tmp_path)
    ap = fake / "robot" / "autopilot.py"
    ap.write_text(ap.read_text() + "\nfrom uuvnet.acoustics.modem import Modem  # planted\n")
    monkeypatch.setattr(__import__(__name__), "PKG", fake)
    assert onboard_violations() == {"uuvnet.acoustics.modem"}


#: The agent's parts, each runtime-free (docs/architecture.md, "robot"): they import no
#: SimPy, nothing of the shell side (ports, requests) and never the agent
#: (uuvnet.robot.agent), which wires them together; a part may use another part's values
#: (the waypoint book and the epochs read membership claims).
RUNTIME_FREE = (
    "uuvnet.robot.messages",
    "uuvnet.robot.params",
    "uuvnet.robot.tree",
    "uuvnet.robot.steering",
    "uuvnet.robot.membership",
    "uuvnet.robot.waypoints",
    "uuvnet.robot.epochs",
    "uuvnet.robot.loss",
    "uuvnet.robot.timing",
    "uuvnet.robot.autopilot",
)


def _third_party(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    out = {
        a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names
    }
    out |= {n.module.split(".")[0] for n in ast.walk(tree)
            if isinstance(n, ast.ImportFrom) and n.module and not n.level}  # fmt: skip
    return out


@pytest.mark.parametrize("name", RUNTIME_FREE)
def test_the_agents_parts_are_runtime_free(name):
    path = modules()[name]
    assert "simpy" not in _third_party(path)
    robot = {m for m in graph().successors(name) if m.startswith("uuvnet.robot")}
    assert robot <= set(RUNTIME_FREE), f"{name} imports {sorted(robot - set(RUNTIME_FREE))}"


def agent_importers() -> set[str]:
    """Modules under uuvnet/robot that import the agent (none may: it is the top)."""
    g = graph()
    return {m for m in g.predecessors("uuvnet.robot.agent") if m.startswith("uuvnet.robot")}


def test_no_robot_module_imports_the_agent():
    assert not agent_importers()
    assert "uuvnet.sim.simulation" in set(graph().predecessors("uuvnet.robot.agent"))


def test_negative_control_a_part_importing_the_agent_is_found(tmp_path, monkeypatch):
    fake = _copy_package(tmp_path)
    book = fake / "robot" / "waypoints.py"
    book.write_text(book.read_text() + "\nfrom uuvnet.robot.agent import UUVAgent  # planted\n")
    monkeypatch.setattr(__import__(__name__), "PKG", fake)
    assert agent_importers() == {"uuvnet.robot.waypoints"}
    assert list(nx.simple_cycles(graph()))  # the agent imports the book: a cycle too


#: What runs a UUV's program; none of it may appear under uuvnet/robot (the drivers in
#: uuvnet/sim carry the program's requests out: docs/architecture.md).
RUNTIMES = {"simpy", "asyncio", "trio", "anyio", "threading", "concurrent"}


def robot_modules() -> list[str]:
    return sorted(m for m in modules() if m.startswith("uuvnet.robot"))


def test_every_robot_module_is_runtime_free():
    """The agent and all its parts: plain code yielding requests (uuvnet.robot.requests)."""
    names = robot_modules()
    assert {"uuvnet.robot.agent", "uuvnet.robot.requests", "uuvnet.robot.ports"} <= set(names)
    bad = {m: sorted(_third_party(modules()[m]) & RUNTIMES) for m in names}
    assert not {m: r for m, r in bad.items() if r}


@pytest.mark.parametrize("runtime", ["simpy", "asyncio"])
def test_negative_control_a_part_importing_a_runtime_is_found(tmp_path, runtime):
    planted = tmp_path / "tree.py"
    planted.write_text(modules()["uuvnet.robot.tree"].read_text() + f"\nimport {runtime}\n")
    assert runtime in _third_party(planted) & RUNTIMES
    planted.write_text(modules()["uuvnet.robot.agent"].read_text() + f"\nfrom {runtime} import x\n")
    assert runtime in _third_party(planted) & RUNTIMES
