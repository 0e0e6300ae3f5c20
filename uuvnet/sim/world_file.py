"""The deployed world of one seed, and its portable JSON file (docs/world-file.md).

A seed resolves a scenario's randomness into a world before the run starts: the
obstacles (model §1), the fleet's positions (model §9), the attitudes as body-to-world
rotations (eqs 1-4) and the fault schedule as UUV ids and times (model §8).
:func:`deploy_world` makes it from the seed's random streams, :func:`write_world` writes
it (``uuvnet show --world-json``) and :func:`read_world` reads a file back, validated
against the schema and the scenario (``uuvnet run --world``). A run on a file uses its
world; the seed still drives the sensing noise and the channel.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from uuvnet.core.config import MAX_SEED, Scenario, config_hash
from uuvnet.core.files import file_problem
from uuvnet.physics.frames import attitudes_from_rotation, random_attitudes, rotation
from uuvnet.physics.obstacles import (
    MeshObstacle,
    Obstacle,
    ObstacleField,
    SphereSet,
    build_obstacles,
    load_mesh,
    mesh_file_problem,
)
from uuvnet.sim.deployment import deploy
from uuvnet.sim.dynamic import aimed_spheres

__all__ = [
    "RNG_STREAMS",
    "SCHEMA_VERSION",
    "DeployedWorld",
    "Fault",
    "MeshRef",
    "WorldFileError",
    "deploy_world",
    "read_world",
    "resolve_faults",
    "rng_streams",
    "world_hash",
    "write_world",
]

#: Version of the file layout; a reader accepts only the versions it knows.
SCHEMA_VERSION = 1
#: A rotation matrix is accepted when ``R R^T`` is within this of the identity.
ROTATION_TOLERANCE = 1e-6
#: Two UUVs closer than this (m) are one place: a world file with them is refused.
COINCIDENT_M = 1e-6
#: A world file larger than this is not one (50,000 UUVs take about 20 MB).
MAX_FILE_BYTES = 500_000_000

RNG_STREAMS = ("obstacles", "deployment", "attitudes", "sensing", "channel", "faults", "dynamic")


def rng_streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent, reproducible random streams per concern, all from one seed."""
    children = np.random.SeedSequence(seed).spawn(len(RNG_STREAMS))
    return {name: np.random.default_rng(s) for name, s in zip(RNG_STREAMS, children, strict=True)}


class WorldFileError(ValueError):
    """A world file that cannot be used: the message names the file and the key."""

    def __init__(self, path: str | os.PathLike[str], key: str, message: str) -> None:
        self.path, self.key = Path(path), key
        super().__init__(f"{path}: {key}: {message}" if key else f"{path}: {message}")


@dataclass(frozen=True)
class Fault:
    """One UUV that breaks at ``time_s`` (``dead`` or ``static_beacon``, model §8);
    ``after = "stop"``: ``time_s`` after the first stop flood of the run instead."""

    uuv: int
    time_s: float
    kind: str
    after: str = "time"


@dataclass(frozen=True)
class MeshRef:
    """A mesh obstacle: its file (absolute) and the 4x4 transform applied to it."""

    path: Path
    transform: np.ndarray


@dataclass
class DeployedWorld:
    """Everything a seed decides before the run starts (the obstacles built once)."""

    positions: np.ndarray  # (N, 3) m, world frame
    rotations: np.ndarray  # (N, 3, 3) body to world
    attitudes: np.ndarray  # (N, 3) (psi, theta, phi) of the rotations
    root: int
    obstacles: ObstacleField
    meshes: list[MeshRef]
    faults: list[Fault]
    p0_db: float
    seed: int | None = None
    scenario: str = ""
    scenario_hash: str = ""


def world_hash(world: DeployedWorld) -> str:
    """16 hex digits of the sha256 of what the world holds (positions, rotations, root,
    P0, static spheres, mesh vertices and faces, faults): equal hashes, the same world,
    whether it was deployed from a seed or read from a file."""
    h = hashlib.sha256()
    centers, radii = world.obstacles.spheres()
    for a in (world.positions, world.rotations, centers, radii):
        h.update(np.ascontiguousarray(a, dtype=np.float64).tobytes())
    for vertices, faces in world.obstacles.meshes():
        h.update(np.ascontiguousarray(vertices, dtype=np.float64).tobytes())
        h.update(np.ascontiguousarray(faces, dtype=np.int64).tobytes())
    faults = [
        (f.uuv, f.time_s, f.kind, *([f.after] if f.after != "time" else [])) for f in world.faults
    ]
    h.update(json.dumps([int(world.root), float(world.p0_db), faults]).encode())
    return h.hexdigest()[:16]


# --------------------------------------------------------------------------- from a seed


def resolve_faults(scenario: Scenario, n: int, rng: np.random.Generator) -> list[Fault]:
    """The fault schedule as UUV ids, in time order: listed UUVs as given, ``count``
    random ones drawn among the UUVs not yet broken (the root only with
    ``include_root``). A UUV breaks once; later entries for it are dropped."""
    root = scenario.fleet.root_id
    broken: set[int] = set()
    out: list[Fault] = []
    for ev in sorted(scenario.faults.schedule, key=lambda e: e.time_s):
        if ev.root:
            victims = [root] if root not in broken else []
        elif ev.uuvs is not None:
            victims = [u for u in ev.uuvs if u not in broken]
        else:
            pool = [u for u in range(n) if u not in broken and (ev.include_root or u != root)]
            k = min(ev.count, len(pool))
            victims = sorted(rng.choice(pool, size=k, replace=False).tolist()) if k else []
        for u in victims:
            if u not in broken:
                broken.add(u)
                out.append(Fault(int(u), float(ev.time_s), ev.kind))
    for rf in scenario.faults.random:
        k = round(float(rng.uniform(*rf.fraction)) * n)
        pool = [u for u in range(n) if u not in broken and (rf.include_root or u != root)]
        k = min(k, len(pool))
        victims = rng.choice(pool, size=k, replace=False).tolist() if k else []
        kinds = rng.choice(len(rf.kinds), size=k).tolist()
        span = rf.window_s if rf.after == "time" else rf.delay_s
        times = rng.uniform(*span, size=k).tolist()
        for u, kind, t in zip(victims, kinds, times, strict=True):
            broken.add(int(u))
            out.append(Fault(int(u), float(t), rf.kinds[kind], rf.after))
    out.sort(key=lambda f: (f.after != "time", f.time_s, f.uuv))
    return out


def _mesh_transform(scale: float, translate: Sequence[float]) -> np.ndarray:
    t = np.diag([scale, scale, scale, 1.0])
    t[:3, 3] = translate
    return t


def deploy_world(
    scenario: Scenario,
    seed: int,
    base_dir: str | os.PathLike[str] | None = None,
    rngs: dict[str, np.random.Generator] | None = None,
) -> DeployedWorld:
    """The world of ``scenario`` for ``seed``: obstacles, deployment, attitudes and the
    resolved faults, each from its own random stream (meshes relative to ``base_dir``)."""
    rngs = rng_streams(seed) if rngs is None else rngs
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    obstacles = build_obstacles(scenario, rngs["obstacles"], base)
    positions = deploy(scenario, obstacles, rngs["deployment"])
    positions, aimed = aimed_spheres(scenario, positions, obstacles, rngs["dynamic"])
    if aimed:
        obstacles = ObstacleField([*obstacles.parts, *aimed])
    n = len(positions)
    attitudes = random_attitudes(n, rngs["attitudes"])
    meshes = [
        MeshRef((base / m.path).resolve(), _mesh_transform(m.scale, m.translate_m))
        for m in scenario.obstacles.meshes
    ]
    return DeployedWorld(
        positions=positions,
        rotations=rotation(*attitudes.T),
        attitudes=attitudes,
        root=scenario.fleet.root_id,
        obstacles=obstacles,
        meshes=meshes,
        faults=resolve_faults(scenario, n, rngs["faults"]),
        p0_db=float(scenario.signal.p0_db),
        seed=int(seed),
        scenario=scenario.name,
        scenario_hash=config_hash(scenario),
    )


# --------------------------------------------------------------------------- the schema

#: A number as a scenario file takes one: finite, never a boolean (``true`` is not 1.0).
Finite = Annotated[float, Field(allow_inf_nan=False, strict=True)]
#: An id or a count: an integer, never a boolean or 1.0.
Count = Annotated[int, Field(strict=True, ge=0)]
Vec3 = tuple[Finite, Finite, Finite]
Mat3 = tuple[Vec3, Vec3, Vec3]
Row4 = tuple[Finite, Finite, Finite, Finite]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class SpheresModel(_Strict):
    """Static spheres: centres (S x 3, m) and radii (S, m, > 0)."""

    centers: list[Vec3] = []
    radii: list[Annotated[float, Field(gt=0, allow_inf_nan=False, strict=True)]] = []


class MeshModel(_Strict):
    """A mesh file (relative to the world file) and its 4x4 transform (rows)."""

    path: str = Field(min_length=1, strict=True)
    transform: tuple[Row4, Row4, Row4, Row4] = (
        (1.0, 0.0, 0.0, 0.0),
        (0.0, 1.0, 0.0, 0.0),
        (0.0, 0.0, 1.0, 0.0),
        (0.0, 0.0, 0.0, 1.0),
    )


class FaultModel(_Strict):
    """One UUV breaking at a time (model §8)."""

    uuv: Count
    time_s: float = Field(ge=0, allow_inf_nan=False, strict=True)
    kind: Literal["dead", "static_beacon"]
    after: Literal["time", "stop"] = "time"


class WorldFileModel(_Strict):
    """The JSON document of a world file (docs/world-file.md)."""

    schema_version: Literal[1]
    scenario: Annotated[str, Field(strict=True)] = ""
    scenario_hash: Annotated[str, Field(strict=True)] = ""
    seed: Annotated[int, Field(strict=True, ge=0, le=MAX_SEED)] | None = None
    p0_db: Finite
    root: Count
    positions: list[Vec3] = Field(min_length=2)
    rotations: list[Mat3]
    spheres: SpheresModel = SpheresModel()
    meshes: list[MeshModel] = []
    faults: list[FaultModel] = []


# --------------------------------------------------------------------------- writing


def _relative(path: Path, start: Path) -> str:
    """``path`` relative to ``start`` when they share a folder below the file system's
    root (the pair can move together), else absolute."""
    try:
        if Path(os.path.commonpath([path, start])).parent == Path(path.anchor):
            return str(path)
        return os.path.relpath(path, start)
    except ValueError:  # another drive
        return str(path)


def write_world(path: str | os.PathLike[str], world: DeployedWorld) -> Path:
    """Write ``world`` as JSON (mesh paths relative to the file's folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    centers, radii = world.obstacles.spheres()
    folder = path.parent.resolve()
    doc: dict[str, Any] = {
        "schema_version": SCHEMA_VERSION,
        "scenario": world.scenario,
        "scenario_hash": world.scenario_hash,
        "seed": world.seed,
        "p0_db": float(world.p0_db),
        "root": int(world.root),
        "positions": np.asarray(world.positions, dtype=float).tolist(),
        "rotations": np.asarray(world.rotations, dtype=float).tolist(),
        "spheres": {"centers": centers.tolist(), "radii": radii.tolist()},
        "meshes": [
            {"path": _relative(m.path, folder), "transform": np.asarray(m.transform).tolist()}
            for m in world.meshes
        ],
        "faults": [
            {"uuv": f.uuv, "time_s": f.time_s, "kind": f.kind}
            | ({"after": f.after} if f.after != "time" else {})
            for f in world.faults
        ],
    }
    WorldFileModel.model_validate(doc)  # what we write, we can read
    path.write_text(_format(doc) + "\n")
    return path


def _leaves(v: Any) -> int | None:
    """Number of scalar leaves of a nested list/dict, None if it holds a dict of lists."""
    if isinstance(v, list):
        counts = [_leaves(x) for x in v]
        return None if None in counts else sum(c for c in counts if c is not None)
    if isinstance(v, dict):
        return None if any(isinstance(x, (list, dict)) for x in v.values()) else len(v)
    return 1


def _format(v: Any, indent: str = "") -> str:
    """JSON with one line per small item (a position, a rotation, a fault), not per number."""
    n = _leaves(v)
    if not isinstance(v, (list, dict)) or (n is not None and n <= 16):
        return json.dumps(v)
    inner = indent + " "
    if isinstance(v, dict):
        body = ",\n".join(f"{inner}{json.dumps(k)}: {_format(x, inner)}" for k, x in v.items())
        return "{\n" + body + "\n" + indent + "}"
    if not v:
        return "[]"
    body = ",\n".join(inner + _format(x, inner) for x in v)
    return "[\n" + body + "\n" + indent + "]"


# --------------------------------------------------------------------------- reading


def _key(loc: Sequence[int | str]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _validation_error(path: Path, err: ValidationError) -> WorldFileError:
    errors = err.errors()
    first = errors[0]
    loc = [p for p in first["loc"] if not (isinstance(p, str) and p.startswith("function-"))]
    got = first.get("input")
    detail = first["msg"]
    if first["type"] != "missing" and not isinstance(got, (dict, list)):
        detail += f" (got {json.dumps(got, default=repr)})"
    if len(errors) > 1:
        detail += f"; and {len(errors) - 1} more problem{'s' if len(errors) > 2 else ''}"
    return WorldFileError(path, _key(loc), detail)


def _load_mesh(path: Path, transform: np.ndarray) -> MeshObstacle:
    """The mesh file with its transform; a uniform scale plus a translation takes the
    same steps as a scenario's mesh (scale, then translate), so the vertices agree."""
    lin = transform[:3, :3]
    s = float(lin[0, 0])
    if np.array_equal(lin, np.diag([s, s, s])) and s > 0:
        return MeshObstacle(load_mesh(path, s, transform[:3, 3]))
    mesh = load_mesh(path)
    mesh.apply_transform(transform)
    return MeshObstacle(mesh)


def read_world(path: str | os.PathLike[str], scenario: Scenario) -> DeployedWorld:
    """Read and check a world file for ``scenario``; :class:`WorldFileError` names the
    file and the key of the first problem. The UUV count, root and nominal P0 must be
    the scenario's; the scenario's moving spheres are added to the file's obstacles."""
    path = Path(path)
    why = file_problem(path, None, "a world file")
    if why is not None:
        raise WorldFileError(path, "", why)
    if path.stat().st_size > MAX_FILE_BYTES:
        raise WorldFileError(
            path, "", f"{path.stat().st_size} bytes: at most {MAX_FILE_BYTES:,} for a world file"
        )
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise WorldFileError(path, "", f"not valid JSON: {e}") from None
    except RecursionError:
        raise WorldFileError(path, "", "nested too deeply to be a world file") from None
    except OSError as e:
        raise WorldFileError(path, "", f"cannot read: {e.strerror or e}") from None
    if not isinstance(doc, dict):
        raise WorldFileError(path, "", "expected a JSON object at the top level")
    version = doc.get("schema_version", SCHEMA_VERSION)
    if type(version) is not int or version != SCHEMA_VERSION:  # true is not 1
        raise WorldFileError(
            path,
            "schema_version",
            f"{doc['schema_version']!r} is not supported (this uuvnet reads {SCHEMA_VERSION})",
        )
    try:
        model = WorldFileModel.model_validate(doc)
    except ValidationError as e:
        raise _validation_error(path, e) from None
    return _to_world(path, model, scenario)


def _check_places(path: Path, positions: np.ndarray) -> None:
    """Two UUVs in one place are refused (a deployment never makes them)."""
    from scipy.spatial import cKDTree

    pairs = cKDTree(positions).query_pairs(COINCIDENT_M, output_type="ndarray")
    if len(pairs):
        i, j = sorted(int(x) for x in pairs[np.lexsort(pairs.T[::-1])][0])
        raise WorldFileError(
            path,
            f"positions[{j}]",
            f"{positions[j].tolist()} is where UUV {i} is (within {COINCIDENT_M:g} m): two "
            "UUVs cannot share a place",
        )


def _check_faults(path: Path, faults: Sequence[FaultModel], n: int, scenario: Scenario) -> None:
    """The rules of a scenario's schedule: real UUVs, each breaking once, before the run
    ends, and two healthy UUVs left to meet."""
    seen: dict[int, int] = {}
    for k, f in enumerate(faults):
        if f.uuv >= n:
            raise WorldFileError(
                path, f"faults[{k}].uuv", f"{f.uuv} is not a UUV id (0 to {n - 1})"
            )
        if f.uuv in seen:
            raise WorldFileError(
                path,
                f"faults[{k}].uuv",
                f"UUV {f.uuv} already breaks in faults[{seen[f.uuv]}]: a UUV breaks once",
            )
        seen[f.uuv] = k
        if f.after == "time" and f.time_s > scenario.run.t_max_s:
            raise WorldFileError(
                path,
                f"faults[{k}].time_s",
                f"{f.time_s:g} s is after run.t_max_s ({scenario.run.t_max_s:g} s): the fault "
                "would never happen",
            )
    if len(seen) > n - 2:
        raise WorldFileError(
            path,
            "faults",
            f"{len(seen)} faulty UUVs of {n}: at most {n - 2}, so that two healthy UUVs are "
            "left to meet",
        )


def _to_world(path: Path, m: WorldFileModel, scenario: Scenario) -> DeployedWorld:
    fleet = scenario.fleet
    n = len(m.positions)
    positions = np.asarray(m.positions, dtype=float)
    rotations = np.asarray(m.rotations, dtype=float).reshape(-1, 3, 3)
    if n != fleet.n_uuvs:
        raise WorldFileError(
            path,
            "positions",
            f"{n} UUVs, but scenario {scenario.name!r} has fleet.n_uuvs = {fleet.n_uuvs} "
            f"(use --set fleet.n_uuvs={n})",
        )
    if len(rotations) != n:
        raise WorldFileError(path, "rotations", f"{len(rotations)} matrices for {n} UUVs")
    if m.root >= n:
        raise WorldFileError(path, "root", f"{m.root} is not a UUV id (0 to {n - 1})")
    if m.root != fleet.root_id:
        raise WorldFileError(
            path,
            "root",
            f"{m.root}, but scenario {scenario.name!r} has root {fleet.root_id} "
            f"(use --set fleet.root={m.root})",
        )
    if m.p0_db != scenario.signal.p0_db:
        raise WorldFileError(
            path,
            "p0_db",
            f"{m.p0_db:g} dB, but scenario {scenario.name!r} has signal.p0_db = "
            f"{scenario.signal.p0_db:g} (use --set signal.p0_db={m.p0_db:g})",
        )
    size = np.asarray(scenario.workspace.size_m, dtype=float)
    outside = np.flatnonzero(~np.all((positions >= 0.0) & (positions <= size), axis=1))
    if outside.size:
        i = int(outside[0])
        box = " x ".join(f"[0, {s:g}]" for s in size)
        raise WorldFileError(
            path, f"positions[{i}]", f"{positions[i].tolist()} is outside the box {box} m"
        )
    err = np.abs(rotations @ rotations.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((err > ROTATION_TOLERANCE) | (np.linalg.det(rotations) <= 0))
    if bad.size:
        i = int(bad[0])
        raise WorldFileError(
            path,
            f"rotations[{i}]",
            f"not a rotation (R R^T must be the identity within {ROTATION_TOLERANCE:g}, "
            "det R = +1)",
        )
    centers = np.asarray(m.spheres.centers, dtype=float).reshape(-1, 3)
    radii = np.asarray(m.spheres.radii, dtype=float)
    if len(centers) != len(radii):
        raise WorldFileError(
            path, "spheres.radii", f"{len(radii)} radii for {len(centers)} centers"
        )
    _check_places(path, positions)
    _check_faults(path, m.faults, n, scenario)
    parts: list[Obstacle] = []
    if len(radii):
        parts.append(SphereSet(centers, radii))
    meshes: list[MeshRef] = []
    for k, mesh in enumerate(m.meshes):
        t = np.asarray(mesh.transform, dtype=float)
        if not np.array_equal(t[3], [0.0, 0.0, 0.0, 1.0]):
            raise WorldFileError(path, f"meshes[{k}].transform", "the last row must be 0 0 0 1")
        file = (path.parent / mesh.path).resolve()
        why = mesh_file_problem(file)  # the kind of file, before it is opened
        if why is not None:
            raise WorldFileError(path, f"meshes[{k}].path", f"{mesh.path!r}: {why}")
        try:
            parts.append(_load_mesh(file, t))
        except ValueError as e:
            raise WorldFileError(path, f"meshes[{k}].path", str(e)) from None
        meshes.append(MeshRef(file, t))
    ms = [s for s in scenario.obstacles.moving_spheres if s.aim == "none"]
    if ms:
        parts.append(
            SphereSet(
                [s.center_m for s in ms],
                [s.radius_m for s in ms],
                velocities=[s.velocity_m_s for s in ms],
            )
        )
    if scenario.obstacles.hidden_uuv is not None:
        raise WorldFileError(
            path,
            "",
            f"scenario {scenario.name!r} hides a UUV behind a sphere placed with its "
            "deployment: run it from a seed, not a world file",
        )
    obstacles = ObstacleField(parts)
    _, aimed = aimed_spheres(scenario, positions, obstacles, rng_streams(m.seed or 0)["dynamic"])
    if aimed:
        obstacles = ObstacleField([*parts, *aimed])
    inside = np.flatnonzero(np.asarray(obstacles.contains(positions), dtype=bool))
    if inside.size:
        i = int(inside[0])
        raise WorldFileError(
            path, f"positions[{i}]", f"{positions[i].tolist()} is inside an obstacle"
        )
    faults = sorted(
        (Fault(f.uuv, float(f.time_s), f.kind, f.after) for f in m.faults),
        key=lambda f: (f.after != "time", f.time_s),
    )
    return DeployedWorld(
        positions=positions,
        rotations=rotations,
        attitudes=attitudes_from_rotation(rotations),
        root=m.root,
        obstacles=obstacles,
        meshes=meshes,
        faults=faults,
        p0_db=m.p0_db,
        seed=m.seed,
        scenario=m.scenario,
        scenario_hash=m.scenario_hash,
    )
