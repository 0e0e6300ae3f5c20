"""Observation hooks: how recorders and checks watch a run without the agents knowing.

The simulation calls every registered :class:`Observer` at set-up, on every world tick,
on every protocol event and (when asked) on every message delivery. Agents never see
observers; they report events through a plain callback the simulation gives them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Any

import numpy as np


class UUVStatus(IntEnum):
    """What the world knows of a UUV at a tick (truth, for recording and plots)."""

    IDLE = 0  # healthy, standing still (discovering, building the tree, waiting)
    MOVING = 1  # healthy, following the gradient towards a path node
    ARRIVED = 2  # healthy, has encountered the root (or is the root)
    DEAD = 3  # broken: no motion, no beacon, no replies
    BEACON = 4  # broken: no motion, still emits its signal (waypoint approach)


#: Kinds that reach the observers (the handshake clock, a recorder) but are not kept in a
#: run's event list: two per encounter, they would triple a large fleet's events (and
#: its memory) for what ``encounter_ticks_median`` already sums up.
TRANSIENT_KINDS = frozenset({"encounter_above", "encounter_confirmed"})

# Event kinds, in the order a run usually produces them.
EVENT_KINDS = (
    "deployed",  # data: positions
    "tree_built",  # data: epoch, root, edges [(child, parent)], hops {id: h}, rebuilt
    "start",  # root floods start; data: epoch
    "encounter_above",  # mover uuv's first reading of data["target"] above P_e on a visit
    "encounter_confirmed",  # target uuv's reading of data["mover"] above P_e: confirmed
    "encounter",  # uuv met data["target"]; data: distance_m (truth, for the record)
    "arrived",  # uuv encountered the root
    "fault",  # uuv broke; data: kind ("dead" | "static_beacon")
    "fault_detected",  # uuv detected data["faulty"]; data: how
    "stop",  # uuv floods stop; data: epoch, reason
    "rebuild",  # a new tree is being built; data: epoch, root
    "power_raised",  # uuv raised its P0; data: p0_db
    "rendezvous",  # every healthy UUV connected to the root has encountered it
    "theorem1_violation",  # moving uuv not connected to the root in the true graph
    "timeout",  # t_max reached
)


@dataclass(frozen=True, slots=True)
class Event:
    """One protocol or world event on the simulation-time line."""

    t: float
    kind: str
    uuv: int | None = None
    data: dict[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        """One line for the event log."""
        who = "" if self.uuv is None else f"u{self.uuv} "
        extra = ", ".join(
            f"{k}={v}" for k, v in self.data.items() if k not in ("edges", "hops", "positions")
        )
        return f"{who}{self.kind}" + (f" ({extra})" if extra else "")


@dataclass(frozen=True, slots=True)
class RunSetup:
    """The static picture of a run, handed to observers before the first tick."""

    scenario: str
    seed: int
    n_uuvs: int
    root: int
    dt_s: float
    workspace_m: tuple[float, float, float]
    sphere_centers: np.ndarray  # (S, 3) static spheres
    sphere_radii: np.ndarray  # (S,)
    meshes: list[tuple[np.ndarray, np.ndarray]]  # (vertices (V,3), faces (F,3)) per mesh
    moving_sphere_radii: np.ndarray  # (M,); their centres arrive with each tick
    initial_positions: np.ndarray  # (N, 3)


class Observer:
    """Base observer: every hook is a no-op; override what you need."""

    wants_messages: bool = False  # set True to receive on_message (costs time)

    def on_setup(self, setup: RunSetup) -> None:
        """Called once, before the first tick."""

    def on_tick(
        self,
        t: float,
        positions: np.ndarray,
        status: np.ndarray,
        moving_sphere_centers: np.ndarray,
    ) -> None:
        """Called after every world tick with truth: positions (N,3), status (N,) UUVStatus."""

    def on_event(self, event: Event) -> None:
        """Called for every protocol/world event."""

    def on_message(
        self, t_sent: float, t_arrival: float, kind: str, sender: int, receiver: int
    ) -> None:
        """Called for every delivered message, when ``wants_messages`` is set."""

    def on_finish(self, result: Any) -> None:
        """Called once with the :class:`uuvnet.sim.results.RunResult`."""
