"""Imports flow one way: tooling -> wiring -> world, channel, agent -> math and physics."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "uuvnet"

BASE = {"config", "frames", "signal", "gradient", "obstacles", "deployment", "messages",
        "observe", "ports"}  # fmt: skip
PARTS = {"world", "channel", "agent"}
WIRING = {"simulation", "checks", "results"}
TOOLING = {"scenario", "recording", "plotting", "replay", "batch", "cli"}


def uuvnet_imports(module: str) -> set[str]:
    tree = ast.parse((PKG / f"{module}.py").read_text())
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1 and node.module:
                found.add(node.module.split(".")[0])
            elif node.module and node.module.startswith("uuvnet."):
                found.add(node.module.split(".")[1])
        elif isinstance(node, ast.Import):
            found |= {a.name.split(".")[1] for a in node.names if a.name.startswith("uuvnet.")}
    return found - {module}


def test_every_module_is_in_a_layer():
    modules = {p.stem for p in PKG.glob("*.py")} - {"__init__"}
    assert modules == BASE | PARTS | WIRING | TOOLING


@pytest.mark.parametrize("module", sorted(BASE))
def test_math_and_physics_import_nothing_above_them(module):
    assert uuvnet_imports(module) <= BASE


@pytest.mark.parametrize("module", sorted(PARTS))
def test_world_channel_agent_do_not_import_each_other(module):
    imported = uuvnet_imports(module)
    assert imported <= BASE, imported - BASE


@pytest.mark.parametrize("module", sorted(WIRING))
def test_wiring_imports_no_tooling(module):
    assert not uuvnet_imports(module) & TOOLING
