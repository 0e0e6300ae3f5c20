"""Typed, validated scenario configuration: every default of docs/model.md lives here, once.

A scenario file (TOML, see :mod:`uuvnet.app.scenarios`) overrides any of these fields; a key
that is unknown, of the wrong type or out of range is rejected by pydantic and reported
with the file, the dotted key and the allowed range.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class WorkspaceConfig(Section):
    """Axis-aligned box [0, size]^3 in the NED inertial frame (model §1)."""

    size_m: tuple[PositiveFloat, PositiveFloat, PositiveFloat] = (200.0, 200.0, 200.0)


class MeshSpec(Section):
    """A static triangle-mesh obstacle loaded by trimesh (any format it reads)."""

    path: str = Field(description="mesh file, relative to the scenario file")
    scale: PositiveFloat = 1.0
    translate_m: tuple[float, float, float] = (0.0, 0.0, 0.0)


class MovingSphereSpec(Section):
    """A sphere that moves at constant velocity (dynamic scenarios)."""

    center_m: tuple[float, float, float]
    radius_m: PositiveFloat
    velocity_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)


class ObstaclesConfig(Section):
    """Random static spheres (paper: 100, radius U[3, 12] m), plus meshes and movers."""

    n_spheres: int = Field(100, ge=0, le=100_000)
    radius_min_m: PositiveFloat = 3.0
    radius_max_m: PositiveFloat = 12.0
    meshes: list[MeshSpec] = []
    moving_spheres: list[MovingSphereSpec] = []

    @model_validator(mode="after")
    def _radii_ordered(self) -> ObstaclesConfig:
        if self.radius_max_m < self.radius_min_m:
            raise ValueError(
                f"radius_max_m ({self.radius_max_m}) must be >= radius_min_m ({self.radius_min_m})"
            )
        return self


class SignalConfig(Section):
    """Received signal strength model, eq 5 (model §2).

    profile ``paper`` uses ``+gamma*(d-1)`` exactly as eq 5 is printed; ``physical`` uses
    ``-alpha*(d-1)`` with alpha from Thorp's formula at ``carrier_khz``.
    """

    profile: Literal["paper", "physical"] = "paper"
    p0_db: float = Field(100.0, ge=0, le=300)
    ep: PositiveFloat = 2.0
    gamma_db_m: float = Field(0.05, ge=0, le=10)
    sigma_db: NonNegFloat = 1.0
    d_min_m: PositiveFloat = 0.1
    carrier_khz: float = Field(25.0, gt=0, le=1000)


class FleetConfig(Section):
    """The UUVs, their sensors, thresholds and deployment (model §2, 3, 9)."""

    n_uuvs: int = Field(50, ge=2, le=100_000)
    root: int | None = Field(None, ge=0, description="root id; default the last UUV (u_N)")
    deployment: Literal["walk", "ball"] = "walk"
    sensor_dr_m: PositiveFloat = 1.0
    r_s_m: PositiveFloat = 10.0
    epsilon_m: PositiveFloat = 1.0
    p_thres_db: float | None = Field(None, description="overrides Pbar(r_s) when given")
    neighbour_samples: int = Field(5, ge=1, le=1000)
    attitude_drift_deg_s: NonNegFloat = 0.0
    walk_step_min: float = Field(0.6, gt=0, le=1)
    walk_step_max: float = Field(0.9, gt=0, le=1)
    walk_spacing: float = Field(0.5, ge=0, le=1, description="min spacing, fraction of r_s")
    ball_radius: float = Field(0.9, gt=0, le=1, description="ball deployment, fraction of r_s")
    obstacle_clearance_m: NonNegFloat = 0.5
    max_rejections: int = Field(200, ge=1)
    max_deploy_attempts: int = Field(100, ge=1, description="redraws of a whole fleet")

    @model_validator(mode="after")
    def _check(self) -> FleetConfig:
        if self.root is not None and self.root >= self.n_uuvs:
            raise ValueError(f"root ({self.root}) must be < n_uuvs ({self.n_uuvs})")
        if self.walk_step_max < self.walk_step_min:
            raise ValueError("walk_step_max must be >= walk_step_min")
        if self.epsilon_m >= self.r_s_m:
            raise ValueError(f"epsilon_m ({self.epsilon_m}) must be < r_s_m ({self.r_s_m})")
        return self

    @property
    def root_id(self) -> int:
        return self.n_uuvs - 1 if self.root is None else self.root


class MotionConfig(Section):
    """Discrete-time motion and the gradient controller (eqs 8, 16, 17; model §4)."""

    dt_s: float = Field(0.3, gt=0, le=10)
    s_max_m_s: PositiveFloat = 2.0
    beta: PositiveFloat = 10.0
    avoidance_margin_m: NonNegFloat = 0.2
    encounter_timeout_s: PositiveFloat = 2.0
    backtrack_memory: int = Field(2000, ge=0, description="commanded moves kept for backtracking")


class ChannelConfig(Section):
    """Acoustic channel (model §5): delay = distance/sound_speed + bits/bitrate + processing."""

    profile: Literal["paper", "custom"] = "paper"
    sound_speed_m_s: float | None = Field(
        1500.0, gt=0, description="None: Mackenzie from temperature_c, salinity, depth"
    )
    temperature_c: float | None = Field(None, ge=-2, le=40, description="Mackenzie, with S, z")
    salinity_ppt: float = Field(35.0, ge=25, le=40)
    depth_m: float = Field(0.0, ge=0, le=8000)
    bitrate_bps: float = Field(math.inf, gt=0)
    processing_s: NonNegFloat = 0.0
    loss_probability: float = Field(0.0, ge=0, le=1)
    half_duplex: bool = False
    collisions: bool = False
    mac_backoff_s: float = Field(
        0.0, ge=0, le=60, description="uniform random delay before each packet (finite bitrate)"
    )
    comm_margin_db: NonNegFloat = 3.0
    ack_timeout_s: PositiveFloat = 1.0
    max_retries: int = Field(3, ge=0, le=100)


class FaultEvent(Section):
    """One scheduled fault: ``count`` random (or listed) UUVs break at ``time_s``."""

    time_s: NonNegFloat
    kind: Literal["dead", "static_beacon"] = "dead"
    count: int = Field(1, ge=0)
    uuvs: list[int] | None = None
    include_root: bool = False


class FaultsConfig(Section):
    """Faults (the schedule, read by the simulation only) and the fleet's own fault
    handling protocol (read into every agent's params; model §8)."""

    schedule: list[FaultEvent] = []
    approach: Literal["discard", "waypoint"] = "discard"
    detection: bool = Field(
        True, description="membership protocol (probes, suspicion, rebuilds); on in every run"
    )
    repeat_floods: bool = Field(
        True, description="repeat subtree reports and the start flood (a lossy channel)"
    )
    ping_interval_s: PositiveFloat = 2.0
    missed_acks: int = Field(2, ge=1, le=100)
    indirect_probes: int = Field(3, ge=0, le=100)
    suspicion_timeout_s: PositiveFloat = 4.0
    lost_signal_s: PositiveFloat = 3.0
    power_step_db: PositiveFloat = 10.0
    power_max_db: float = Field(120.0, ge=0, le=300)
    rebuild_hop_s: PositiveFloat = Field(
        0.5, description="per-hop bound of a rebuild: no hop count by then raises P0"
    )


class RunConfig(Section):
    """Run control and the per-run checks (model §7)."""

    t_max_s: PositiveFloat = 3000.0
    seed: int = Field(0, ge=0)
    theorem1_margin_db: NonNegFloat = 1.0
    theorem1_every_ticks: int = Field(1, ge=1, description="check Theorem 1 every k ticks")


class Scenario(Section):
    """A whole scenario: what one ``uuvnet run`` simulates."""

    name: str = "unnamed"
    description: str = ""
    workspace: WorkspaceConfig = WorkspaceConfig()
    obstacles: ObstaclesConfig = ObstaclesConfig()
    signal: SignalConfig = SignalConfig()
    fleet: FleetConfig = FleetConfig()
    motion: MotionConfig = MotionConfig()
    channel: ChannelConfig = ChannelConfig()
    faults: FaultsConfig = FaultsConfig()
    run: RunConfig = RunConfig()


def config_hash(scenario: Scenario) -> str:
    """Stable short hash of a resolved scenario (16 hex digits of sha256)."""
    import hashlib

    text = scenario.model_dump_json(exclude={"name", "description"})
    return hashlib.sha256(text.encode()).hexdigest()[:16]
