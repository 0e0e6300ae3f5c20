"""The agent's two concern objects (robot/detector.py, robot/journey.py) hold a narrow
handle on it: every name their host protocol declares is the agent's, and their timers,
spawns and signals go to the agent's own Effects list."""

from __future__ import annotations

import pytest

from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.robot.detector import DetectorHost
from uuvnet.robot.journey import JourneyHost
from uuvnet.sim.simulation import Simulation


def declared(protocol: type) -> set[str]:
    """The names a host protocol declares: its attributes and its methods."""
    names = set(protocol.__annotations__)
    names |= {n for n in vars(protocol) if not n.startswith("__") and n != "_is_protocol"}
    return {n for n in names if not n.startswith("_abc")}


def missing(protocol: type, host: object) -> set[str]:
    return {n for n in declared(protocol) if not hasattr(host, n)}


@pytest.fixture(scope="module")
def agent():
    scenario, path = load_scenario_with_path("quick")
    return Simulation(scenario, 1, base_dir=path.parent, record_trajectory=False).agents[3]


@pytest.mark.parametrize("protocol", [DetectorHost, JourneyHost])
def test_the_agent_satisfies_its_parts_host_protocols(protocol, agent):
    assert {"params", "_send", "_is_waypoint"} <= declared(protocol)
    assert not missing(protocol, agent)


def test_the_parts_share_the_agents_effects(agent):
    assert agent.detector.effects is agent.effects and agent.travel.effects is agent.effects
    assert agent.detector.host is agent and agent.travel.host is agent


def test_negative_control_a_host_without_a_declared_name_is_found(agent):
    class Partial:
        def __getattr__(self, name):
            if name == "wait_list":
                raise AttributeError(name)
            return getattr(agent, name)

    assert missing(DetectorHost, Partial()) == {"wait_list"}
