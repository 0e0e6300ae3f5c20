"""Typed, validated scenario configuration: every default of docs/model.md lives here, once.

A scenario file (TOML, see :mod:`uuvnet.app.scenarios`) overrides any of these fields; a key
that is unknown, of the wrong type or out of range is rejected by pydantic and reported
with the file, the dotted key and the allowed range. Types are strict (``"12"`` or
``true`` is not a number; an integer is accepted where a float is expected) and numbers
must be finite unless a field says otherwise (``channel.bitrate_bps = inf``).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    field_validator,
    model_validator,
)
from pydantic_core import PydanticCustomError

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]
#: A point or vector: a TOML array of 3 numbers (arrays are lists, hence not strict).
Vec3 = Annotated[tuple[float, float, float], Field(strict=False)]

#: Above this many ticks (``run.t_max_s / motion.dt_s``) a run is refused: it would not end
#: in reasonable time (the paper's runs have 10,000).
MAX_TICKS = 10_000_000
#: The largest seed: seeds are stored as signed 64-bit integers (Parquet, NumPy).
MAX_SEED = 2**63 - 1
#: free water between a hiding sphere and each of the anchor and the hidden UUV, m
HIDE_GAP_M = 1.0


class Section(BaseModel):
    """Base of every config section: unknown keys are errors, values are immutable."""

    model_config = ConfigDict(
        extra="forbid", frozen=True, validate_default=True, strict=True, allow_inf_nan=False
    )


class WorkspaceConfig(Section):
    """Axis-aligned box [0, size]^3 in the NED inertial frame (model §1)."""

    size_m: Annotated[tuple[PositiveFloat, PositiveFloat, PositiveFloat], Field(strict=False)] = (
        200.0,
        200.0,
        200.0,
    )


class MeshSpec(Section):
    """A static triangle-mesh obstacle loaded by trimesh (any format it reads)."""

    path: str = Field(description="mesh file, relative to the scenario file")
    scale: PositiveFloat = 1.0
    translate_m: Vec3 = (0.0, 0.0, 0.0)


class MovingSphereSpec(Section):
    """A moving sphere (dynamic scenarios, model §9).

    ``aim = "none"``: the sphere moves from ``center_m`` at ``velocity_m_s`` from t = 0.
    ``aim = "root_link"``: placed after deployment so that its centre crosses the
    midpoint of a true link of the root at ``cross_at_s``, across the link at
    ``speed_m_s``, along a straight path of ``travel_m`` centred on the link (at rest
    before and after). ``aim = "hide"``: UUV ``uuv`` is placed behind the sphere so that
    no UUV hears it at t = 0; at ``reveal_at_s`` the sphere moves ``travel_m`` sideways
    at ``speed_m_s`` and the UUV becomes audible (docs/scenarios.md, dynamic scenarios).
    """

    center_m: Vec3 | None = Field(None, description="centre at t = 0, m (only aim = `none`)")
    radius_m: PositiveFloat
    velocity_m_s: Vec3 = Field((0.0, 0.0, 0.0), description="constant velocity (aim = `none`)")
    aim: Literal["none", "root_link", "hide"] = Field(
        "none", description="`none` / `root_link` (cut a link of the root) / `hide` (hide `uuv`)"
    )
    cross_at_s: NonNegFloat = Field(15.0, description="root_link: centre on the link then, s")
    speed_m_s: float = Field(0.25, gt=0, le=20, description="aimed spheres' speed, m/s")
    travel_m: float | None = Field(
        None, gt=0, le=1000, description="aimed path length, m (default 4 radius_m)"
    )
    uuv: int | None = Field(None, ge=0, description="hide: the hidden UUV (not the root)")
    reveal_at_s: NonNegFloat = Field(30.0, description="hide: the sphere starts moving away, s")

    @model_validator(mode="after")
    def _aim_keys(self) -> MovingSphereSpec:
        if self.aim == "none" and self.center_m is None:
            raise ValueError("center_m is required unless aim is `root_link` or `hide`")
        if self.aim != "none" and self.center_m is not None:
            raise ValueError(
                f"center_m must be left out with aim = {self.aim!r} (placed after deployment)"
            )
        if self.aim != "none" and any(self.velocity_m_s):
            raise ValueError(
                f"velocity_m_s must be left out with aim = {self.aim!r} (use speed_m_s)"
            )
        if self.aim == "hide" and self.uuv is None:
            raise ValueError("aim = 'hide' needs uuv (the id of the hidden UUV)")
        if self.aim != "hide" and self.uuv is not None:
            raise ValueError("uuv is only used with aim = 'hide'")
        return self

    @property
    def path_m(self) -> float:
        """The aimed path length (``travel_m``, default four radii)."""
        return 4.0 * self.radius_m if self.travel_m is None else self.travel_m


#: largest random sphere field a world is built with: 9 million spheres (the bench's
#: 100,000-UUV box) build in about 9 s and 1.3 GB, so ten million stays within a run's
#: memory; above it a scenario is refused before any work starts
MAX_SPHERES = 10_000_000


class ObstaclesConfig(Section):
    """Random static spheres (paper: 100, radius U[3, 12] m), plus meshes and movers."""

    n_spheres: int = Field(100, ge=0, le=MAX_SPHERES)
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
        if sum(m.aim == "hide" for m in self.moving_spheres) > 1:
            raise ValueError("at most one moving sphere with aim = 'hide'")
        return self

    @property
    def hidden_uuv(self) -> int | None:
        """The UUV a ``hide`` sphere hides at t = 0 (outside G0), or None."""
        return next((m.uuv for m in self.moving_spheres if m.aim == "hide"), None)


class SignalConfig(Section):
    """Received signal strength model, eq 5 (model §2).

    profile ``paper`` uses ``+gamma*(d-1)`` exactly as eq 5 is printed; ``physical`` uses
    ``-alpha*(d-1)`` with alpha from Thorp's formula at ``carrier_khz``.
    """

    profile: Literal["paper", "physical"] = "paper"
    p0_db: float = Field(100.0, ge=0, le=300)
    ep: float = Field(2.0, gt=0, le=10)
    gamma_db_m: float = Field(0.05, ge=0, le=10)
    sigma_db: NonNegFloat = 1.0
    d_min_m: PositiveFloat = 0.1
    carrier_khz: float = Field(25.0, gt=0, le=1000)


class FleetConfig(Section):
    """The UUVs, their sensors, thresholds and deployment (model §2, 3, 9)."""

    n_uuvs: int = Field(50, ge=2, le=100_000)
    root: int | None = Field(None, ge=0, description="root id; default the last UUV (u_N)")
    deployment: Literal["walk", "ball"] = "walk"
    sensor_dr_m: float = Field(1.0, ge=1e-3, le=100)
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
    encounter_timeout_s: float | None = Field(
        None,
        gt=0,
        description="wait for the encounter reply before suspecting a fault; unset: derived "
        "from the channel (2 s on the paper channel, docs/channel.md)",
    )
    backtrack_memory: int = Field(2000, ge=0, description="commanded moves kept for backtracking")


#: A model chosen by name: a built-in name, or an import path "package.module:Class".
ModelName = Annotated[str, Field(min_length=1, max_length=300)]
#: Values a user model may read from ``channel.model_options``.
OptionValue = bool | int | float | str


class ChannelConfig(Section):
    """Acoustic channel (model §5): composed propagation, reception, MAC and duplex models.

    ``profile`` fills every key left unset (the profiles are in docs/channel.md); a key
    given explicitly overrides the profile's value.
    """

    profile: Literal["ideal", "paper", "modem", "custom"] = "paper"
    propagation: ModelName | None = Field(
        None, description="`none` / `constant` / `mackenzie` / `sound_speed_profile` / import path"
    )
    sound_speed_m_s: float | None = Field(
        1500.0, gt=0, description="None: Mackenzie from temperature_c, salinity, depth"
    )
    temperature_c: float | None = Field(None, ge=-2, le=40, description="Mackenzie, with S, z")
    salinity_ppt: float = Field(35.0, ge=25, le=40)
    depth_m: float = Field(0.0, ge=0, le=8000)
    sound_speed_profile: list[tuple[Annotated[float, Field(ge=0, le=12000)], PositiveFloat]] = (
        Field([], description="(depth m, c m/s) pairs, depths increasing; `sound_speed_profile`")
    )

    @field_validator("sound_speed_profile", mode="before")
    @classmethod
    def _pairs_from_arrays(cls, v: object) -> object:
        """TOML writes a pair as an array: read ``[[0, 1500], [160, 1550]]`` as pairs."""
        if isinstance(v, list):
            return [tuple(x) if isinstance(x, list) else x for x in v]
        return v

    bitrate_bps: float | None = Field(None, gt=0, allow_inf_nan=True)
    processing_s: NonNegFloat = 0.0
    reception: ModelName | None = Field(
        None, description="`none` / `bernoulli` / `link_budget` / import path"
    )
    loss_probability: float = Field(0.0, ge=0, le=1)
    source_level_db: float | None = Field(
        None, ge=0, le=300, description="dB re 1 uPa at 1 m at the nominal signal.p0_db"
    )
    carrier_khz: float | None = Field(None, gt=0, le=1000, description="modem carrier, kHz")
    bandwidth_khz: float | None = Field(None, gt=0, le=1000, description="modem band, kHz")
    modulation: Literal["bpsk", "qpsk", "bfsk"] | None = Field(
        None, description="`bpsk`, `qpsk` (coherent) or `bfsk` (non-coherent)"
    )
    spreading_k: float = Field(1.5, ge=0, le=3, description="spreading exponent k (1.5: practical)")
    noise: ModelName = Field("wenz", description="`wenz` / import path")
    shipping_activity: float = Field(0.5, ge=0, le=1, description="Wenz shipping factor s")
    wind_speed_m_s: float = Field(0.0, ge=0, le=50, description="Wenz wind speed w, m/s")
    mac: ModelName | None = Field(
        None, description="`none` / `aloha` / `aloha_backoff` / `carrier_sense` / import path"
    )
    mac_backoff_s: float | None = Field(
        None, ge=0, le=60, description="uniform random delay before a packet (finite bitrate)"
    )
    duplex: ModelName | None = Field(None, description="`full` / `half` / import path")
    half_duplex: bool | None = Field(None, description="older switch: true = duplex `half`")
    collisions: bool | None = None
    model_options: dict[str, OptionValue] = Field(
        {}, description="free parameters for user models (`channel.model_options.NAME`)"
    )
    comm_margin_db: NonNegFloat = 3.0
    ack_timeout_s: float | None = Field(
        None,
        gt=0,
        description="wait for an acknowledgement before a retry; unset: derived from the "
        "channel (1 s on the paper channel, docs/channel.md)",
    )
    max_retries: int = Field(3, ge=0, le=100)
    #: import paths the user allowed when this config was checked (never read from a
    #: file: set by :func:`uuvnet.acoustics.registry.check_channel`, pickled to workers)
    _trusted_imports: frozenset[str] = PrivateAttr(default_factory=frozenset)


class FaultEvent(Section):
    """One scheduled fault: ``count`` random (or listed) UUVs break at ``time_s``;
    ``root = true``: the root breaks, whatever its id."""

    time_s: NonNegFloat
    kind: Literal["dead", "static_beacon"] = "dead"
    count: int = Field(1, ge=0)
    uuvs: list[int] | None = None
    include_root: bool = False
    root: bool = Field(False, description="the root breaks (no `uuvs`, count 1)")

    @model_validator(mode="after")
    def _root_alone(self) -> FaultEvent:
        if self.root and (self.uuvs is not None or self.count != 1):
            raise ValueError("root = true names the victim: leave out uuvs and count")
        return self


FloatRange = Annotated[tuple[NonNegFloat, NonNegFloat], Field(strict=False)]


class RandomFaults(Section):
    """Random faults drawn from the run's seed (model §8): a fraction of the fleet drawn
    uniformly in ``fraction``, each UUV's kind uniform in ``kinds`` and its time uniform
    in ``window_s`` (``after = "time"``) or ``delay_s`` after the first stop flood
    (``after = "stop"``: inside the rebuild it starts)."""

    fraction: Annotated[
        tuple[Annotated[float, Field(ge=0, le=1)], Annotated[float, Field(ge=0, le=1)]],
        Field(strict=False),
    ] = Field((0.1, 0.5), description="[lo, hi]: fraction of the fleet, drawn uniformly")
    kinds: list[Literal["dead", "static_beacon"]] = Field(
        ["dead", "static_beacon"], description="kinds drawn uniformly"
    )
    after: Literal["time", "stop"] = Field(
        "time", description="`time`: at t in window_s; `stop`: delay_s after the first stop"
    )
    window_s: FloatRange = Field((10.0, 60.0), description="[a, b]: times (after = `time`), s")
    delay_s: FloatRange = Field((0.5, 3.0), description="[a, b]: delays (after = `stop`), s")
    include_root: bool = Field(False, description="the root may be drawn")

    @model_validator(mode="after")
    def _ordered(self) -> RandomFaults:
        if not self.kinds:
            raise ValueError("kinds must name at least one of 'dead', 'static_beacon'")
        for key in ("fraction", "window_s", "delay_s"):
            lo, hi = getattr(self, key)
            if hi < lo:
                raise ValueError(f"{key} = [{lo:g}, {hi:g}]: the second must be >= the first")
        return self


class FaultsConfig(Section):
    """Faults (the schedule, read by the simulation only) and the fleet's own fault
    handling protocol (read into every agent's params; model §8)."""

    schedule: list[FaultEvent] = []
    random: list[RandomFaults] = Field(
        [], description="random faults from the run's seed, `[[faults.random]]` tables"
    )
    approach: Literal["discard", "waypoint"] = "discard"
    detection: bool = Field(
        True,
        description="fault detection protocol (pings, missing encounter replies, lost "
        "signal): on in every scenario, faults scheduled or not (a fleet cannot know that "
        "faults will come)",
    )
    ping_interval_s: PositiveFloat = Field(
        2.0,
        description="probe period: a member someone depends on is probed when its last "
        "evidence (a message from it, or its signal moving) is older (Lifeguard stretches it)",
    )
    probes_per_period: int = Field(
        3,
        ge=1,
        le=100,
        description="new probes a UUV starts per period at the most, round robin over the "
        "members that need one",
    )
    missed_acks: int = Field(2, ge=1, le=100)
    indirect_probes: int = Field(3, ge=0, le=100)
    suspicion_timeout_s: PositiveFloat = 4.0
    lost_signal_s: PositiveFloat = 3.0
    power_step_db: PositiveFloat = 10.0
    power_max_db: float = Field(120.0, ge=0, le=300)
    rebuild_hop_s: PositiveFloat | None = Field(
        None,
        description="per-hop bound of a rebuild: no hop count by then raises P0 "
        "(default: derived from the channel, at least 0.5 s)",
    )


class ProtocolConfig(Section):
    """The agents' own protocol settings (docs/protocol.md): what every UUV is told
    before the run, never derived from the channel or the fault schedule."""

    repeat_reports: bool = Field(
        False,
        description="repeat subtree reports and floods (start, stop): for channels that "
        "lose packets (loss, collisions, half-duplex, link budget)",
    )
    acknowledge: bool = Field(
        True,
        description="subtree reports are acknowledged and repeated until they are, start "
        "and stop floods repeated until every neighbour is heard forwarding them "
        "(false: the paper's fire-and-forget floods)",
    )
    reply_slots: bool = Field(
        True,
        description="answers to a hop count in random reply slots, jittered broadcasts, "
        "forwards and isolation timers (false: everyone answers at once)",
    )
    ask_again: bool = Field(
        True,
        description="a neighbour heard above P_thres that stays silent is asked again, "
        "never taken for a non-neighbour; the root starts only on a tree it knows whole "
        "(false: the paper's rule, given up after channel.max_retries)",
    )
    refute_first: bool = Field(
        True,
        description="a suspect is told it is suspected (directly, through helpers, passed "
        "on) and given its refutation windows before anyone declares it faulty (false: "
        "the suspicion rides on gossip only, confirmed after faults.suspicion_timeout_s)",
    )
    encounter_test: Literal["one_reading", "window"] = Field(
        "one_reading",
        description="the mutual encounter test (model §3, §7): `one_reading`, both "
        "measurements above P_e, one each (the target answers from its first reading after "
        'the request; below P_e it says "not yet" and the mover asks again from a fresh '
        "reading); `window`, the old baseline: the target samples the mover for up to 3/4 of "
        "`motion.encounter_timeout_s` and confirms on any reading above P_e",
    )


class RunConfig(Section):
    """Run control and the per-run checks (model §7)."""

    t_max_s: PositiveFloat = 3000.0
    seed: int = Field(0, ge=0, le=MAX_SEED)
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
    protocol: ProtocolConfig = ProtocolConfig()
    run: RunConfig = RunConfig()

    @model_validator(mode="after")
    def _across_sections(self) -> Scenario:
        """Rules between sections: a bounded tick count, faults that name real UUVs,
        happen before ``t_max`` and leave at least two healthy UUVs."""
        ticks = self.run.t_max_s / self.motion.dt_s
        if ticks > MAX_TICKS:
            # name the key that departs further from its default: that is the one the
            # user set (a tiny dt in one file, a huge t_max in another)
            t_ratio = self.run.t_max_s / RunConfig.model_fields["t_max_s"].default
            dt_ratio = MotionConfig.model_fields["dt_s"].default / self.motion.dt_s
            _rule(
                ("motion", "dt_s") if dt_ratio > t_ratio else ("run", "t_max_s"),
                f"run.t_max_s / motion.dt_s = {ticks:.3g} ticks, at most {MAX_TICKS:,}: "
                "raise motion.dt_s or lower run.t_max_s",
            )
        n = self.fleet.n_uuvs
        listed: set[int] = set()
        n_random = 0
        for i, ev in enumerate(self.faults.schedule):
            if ev.time_s > self.run.t_max_s:
                _rule(
                    ("faults", "schedule", i, "time_s"),
                    f"after run.t_max_s ({self.run.t_max_s:g} s): the fault would never happen",
                )
            if ev.root:
                listed.add(self.fleet.root_id)
                continue
            if ev.uuvs is None:
                n_random += ev.count
                continue
            bad = [u for u in ev.uuvs if not 0 <= u < n]
            if bad:
                _rule(
                    ("faults", "schedule", i, "uuvs"),
                    f"UUV ids must be 0..{n - 1} (fleet.n_uuvs = {n}); not {bad[0]}",
                )
            listed.update(ev.uuvs)
        for i, rf in enumerate(self.faults.random):
            if rf.after == "time" and rf.window_s[1] > self.run.t_max_s:
                _rule(
                    ("faults", "random", i, "window_s"),
                    f"must end by run.t_max_s ({self.run.t_max_s:g} s)",
                )
            n_random += round(rf.fraction[1] * n)
        for i, ms in enumerate(self.obstacles.moving_spheres):
            at = ("obstacles", "moving_spheres", i, "uuv")
            if ms.uuv is not None and ms.uuv >= n:
                _rule(at, f"UUV ids must be 0..{n - 1} (fleet.n_uuvs = {n}); not {ms.uuv}")
            if ms.uuv is not None and ms.uuv == self.fleet.root_id:
                _rule(at, f"{ms.uuv} is the root: the hidden UUV must be another one")
            if ms.aim == "hide" and 2 * (ms.radius_m + HIDE_GAP_M) > self.fleet.r_s_m:
                _rule(
                    ("obstacles", "moving_spheres", i, "radius_m"),
                    f"at most (fleet.r_s_m - {2 * HIDE_GAP_M:g}) / 2 = "
                    f"{(self.fleet.r_s_m - 2 * HIDE_GAP_M) / 2:g} m with aim = 'hide', so the "
                    "hidden UUV is in range of its anchor once the sphere has gone",
                )
        if len(listed) + n_random > n - 2:
            _rule(
                ("faults", "schedule"),
                f"{len(listed) + n_random} faulty UUVs of fleet.n_uuvs = {n}: at most {n - 2}, "
                "so that two healthy UUVs are left to meet",
            )
        return self


def _rule(at: tuple[str | int, ...], message: str) -> None:
    """Reject a scenario by a rule between keys; ``at`` is the key the message is about."""
    raise PydanticCustomError("scenario_rule", "{message}", {"message": message, "at": at})


def config_hash(scenario: Scenario) -> str:
    """Stable short hash of a resolved scenario (16 hex digits of sha256).

    The name, description and ``run.seed`` are left out: the same simulation has one
    hash whether it came from ``uuvnet run --seed S`` or a batch (the seed is its own
    result field)."""
    import hashlib

    text = scenario.model_dump_json(exclude={"name": True, "description": True, "run": {"seed"}})
    return hashlib.sha256(text.encode()).hexdigest()[:16]
