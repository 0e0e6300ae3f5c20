"""Read a uuvnet recording back with the SDK's own reader (``rerun.chunk.RrdReader``)
into numpy arrays; tests and :mod:`uuvnet.app.plotting` use it."""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.compute  # noqa: F401  (rerun imports it lazily on the first AnnotationContext)
import rerun as rr

from uuvnet.app.recording.style import (
    EVENTS,
    MESHES,
    MESSAGES,
    META,
    ROOT,
    SPHERES,
    STATS,
    TIMELINE,
    TRAIL_TIERS,
    TRAILS,
    TREE_INITIAL,
    TREE_REBUILT,
    UUVS,
)


@dataclass
class Recording:
    """A recording read back from an .rrd file (arrays ordered by simulation time)."""

    times: np.ndarray  # (T,) seconds
    positions: np.ndarray  # (T, N, 3) float32 as stored
    colors: np.ndarray  # (T, N, 4) uint8 RGBA
    status: np.ndarray  # (T, N) UUVStatus codes (the points' class ids)
    radii: np.ndarray  # (T, N)
    root_times: np.ndarray  # (R,) ticks with a root box
    root_positions: np.ndarray  # (R, 3)
    root_labels: list[str]
    events: list[dict[str, Any]]  # {"t", "kind", "text", "level"} sorted by t
    trees: list[dict[str, Any]]  # {"t", "rebuilt", "segments" (E,2,3), "edges", "root"}
    sphere_centers: np.ndarray  # (S, 3)
    sphere_radii: np.ndarray  # (S,)
    meshes: list[tuple[np.ndarray, np.ndarray]]
    meta: dict[str, Any]
    stats: dict[str, tuple[np.ndarray, np.ndarray]]  # name -> (times, values)
    trails: dict[int, tuple[np.ndarray, list[np.ndarray]]] = field(default_factory=dict)
    messages: tuple[np.ndarray, list[np.ndarray]] | None = None  # times, origins per tick
    entity_paths: list[str] = field(default_factory=list)

    def index_at(self, t: float) -> int:
        """Index of the last recorded tick at or before ``t``."""
        k = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return max(k, 0)


def _ns_to_s(col: Any) -> np.ndarray:
    import pyarrow as pa

    return np.asarray(col.cast(pa.int64()).to_numpy(zero_copy_only=False), dtype=float) * 1e-9


def _to_py(arr: Any) -> Any:
    """An Arrow array as numpy (fixed-size lists become a trailing axis, lists a list)."""
    import pyarrow as pa

    t = arr.type
    if pa.types.is_fixed_size_list(t):
        inner = np.asarray(_to_py(arr.flatten()))
        return inner.reshape(len(arr), t.list_size, *inner.shape[1:])
    if pa.types.is_list(t) or pa.types.is_large_list(t):
        offsets = np.asarray(arr.offsets.to_numpy())
        inner = _to_py(arr.values)
        valid = np.asarray(arr.is_valid().to_numpy(zero_copy_only=False))
        rows = []
        for i in range(len(arr)):
            if not valid[i]:
                rows.append(None)
                continue
            piece = inner[offsets[i] : offsets[i + 1]]
            rows.append(np.asarray(piece) if isinstance(piece, list) and piece else piece)
        return rows
    if pa.types.is_string(t) or pa.types.is_large_string(t):
        return np.array(arr.to_pylist(), dtype=object)
    return np.asarray(arr.to_numpy(zero_copy_only=False))


def _rows(col: Any) -> list[Any]:
    """One value per row of a component (list) column; ``None`` where the row is null."""
    import pyarrow as pa

    if isinstance(col, pa.ChunkedArray):
        col = col.combine_chunks()
    return list(_to_py(col))


def _unpack_rgba(packed: np.ndarray) -> np.ndarray:
    p = np.asarray(packed, dtype=np.uint32)
    return np.stack([(p >> 24) & 255, (p >> 16) & 255, (p >> 8) & 255, p & 255], axis=-1).astype(
        np.uint8
    )


def read_entities(path: str | Path) -> dict[str, list[dict[str, Any]]]:
    """Every row of every chunk in the recording, by entity path (static rows: ``t=None``).

    Each row is ``{"t": seconds | None, component: ndarray | None, ...}`` with the
    component columns named as Rerun names them (e.g. ``"Points3D:positions"``).
    """
    out: dict[str, list[dict[str, Any]]] = {}
    for chunk in _chunks(path):
        batch = chunk.to_record_batch()
        names = batch.schema.names
        times = _ns_to_s(batch.column(TIMELINE)) if TIMELINE in names else None
        comps = {}
        for name in names:
            if name in (TIMELINE, "log_time", "log_tick") or name.startswith("rerun."):
                continue
            comps[name] = _rows(batch.column(name))
        entity = str(chunk.entity_path).lstrip("/")
        rows = out.setdefault(entity, [])
        for i in range(chunk.num_rows):
            row: dict[str, Any] = {"t": None if times is None else float(times[i])}
            for name, values in comps.items():
                row[name] = values[i]
            rows.append(row)
    for rows in out.values():
        rows.sort(key=lambda r: -math.inf if r["t"] is None else r["t"])
    return out


def _chunks(path: str | Path) -> list[Any]:
    """Every chunk of an .rrd file; ValueError naming the file when it is not a whole
    Rerun recording (truncated, another format, not a file)."""
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: not a recording file (no such file, or a folder or device)")
    try:
        with warnings.catch_warnings():  # "no footer": what a truncated file also says
            warnings.simplefilter("ignore")
            return list(rr.chunk.RrdReader(str(p)).stream().to_chunks())
    except (RuntimeError, OSError, ValueError) as e:
        raise ValueError(f"{p}: not a readable Rerun recording: {e}") from None


def check_rrd(path: str | Path) -> int:
    """Read the whole recording once (ValueError naming the file when it cannot be read);
    returns its number of chunks."""
    return len(_chunks(path))


def _latest(rows: list[dict[str, Any]], component: str) -> Any:
    val = None
    for r in rows:
        if r.get(component) is not None:
            val = r[component]
    return val


def load_rrd(path: str | Path) -> Recording:
    """Read a uuvnet recording back with ``rerun.chunk.RrdReader``."""
    ents = read_entities(path)

    def temporal(entity: str, component: str) -> list[tuple[float, np.ndarray]]:
        return [
            (r["t"], r[component])
            for r in ents.get(entity, [])
            if r["t"] is not None and r.get(component) is not None
        ]

    pos_rows = temporal(UUVS, "Points3D:positions")
    if not pos_rows:
        raise ValueError(f"{path}: no UUV positions at /{UUVS}; is this a uuvnet recording?")
    times = np.array([t for t, _ in pos_rows])
    positions = np.stack([p for _, p in pos_rows]).astype(np.float32)
    T, N = positions.shape[:2]

    def per_tick(component: str, fill: Any, dtype: Any) -> np.ndarray:
        rows = dict(temporal(UUVS, component))
        return np.stack([np.asarray(rows.get(t, np.full(N, fill)), dtype=dtype) for t in times])

    colors = _unpack_rgba(per_tick("Points3D:colors", 0, np.uint32))
    status = per_tick("Points3D:class_ids", 0, np.int64)
    radii = per_tick("Points3D:radii", np.nan, np.float32)

    root = temporal(ROOT, "Boxes3D:centers")
    root_labels = [
        str(v[0]) for _, v in temporal(ROOT, "Boxes3D:labels") if v is not None and len(v)
    ]

    events: list[dict[str, Any]] = []
    for entity, rows in ents.items():
        if not entity.startswith(EVENTS + "/"):
            continue
        for r in rows:
            if r.get("TextLog:text") is None:
                continue
            level = r.get("TextLog:level")
            events.append(
                {
                    "t": r["t"],
                    "kind": entity[len(EVENTS) + 1 :],
                    "text": str(r["TextLog:text"][0]),
                    "level": None if level is None else str(level[0]),
                }
            )
    events.sort(key=lambda e: (e["t"], e["kind"]))

    trees: list[dict[str, Any]] = []
    for entity, rebuilt in ((TREE_INITIAL, False), (TREE_REBUILT, True)):
        rows = ents.get(entity, [])
        by_t: dict[float, dict[str, Any]] = {}
        for r in rows:
            if r["t"] is None:
                continue
            d = by_t.setdefault(r["t"], {"t": r["t"], "rebuilt": rebuilt})
            if r.get("LineStrips3D:strips") is not None:
                d["segments"] = np.asarray(r["LineStrips3D:strips"], dtype=float).reshape(-1, 2, 3)
            for key in ("child", "parent", "root", "epoch"):
                for name, value in r.items():
                    if name.split(":")[-1] == key and value is not None:
                        d[key] = np.asarray(value)
        for d in by_t.values():
            child = d.pop("child", np.zeros(0, int))
            parent = d.pop("parent", np.zeros(0, int))
            d["edges"] = [(int(c), int(p)) for c, p in zip(child, parent, strict=True)]
            d["root"] = int(d["root"][0]) if "root" in d and len(d["root"]) else None
            d["epoch"] = int(d["epoch"][0]) if "epoch" in d and len(d["epoch"]) else None
            d.setdefault("segments", np.zeros((0, 2, 3)))
            trees.append(d)
    trees.sort(key=lambda d: (d["t"], d["rebuilt"]))

    sph = ents.get(SPHERES, [])
    centers = _latest(sph, "Ellipsoids3D:centers")
    halves = _latest(sph, "Ellipsoids3D:half_sizes")
    sphere_centers = np.zeros((0, 3)) if centers is None else np.asarray(centers, dtype=float)
    sphere_radii = np.zeros(0) if halves is None else np.asarray(halves, dtype=float)[:, 0]

    meshes = []
    for entity in sorted(e for e in ents if e.startswith(MESHES + "/")):
        v = _latest(ents[entity], "Mesh3D:vertex_positions")
        f = _latest(ents[entity], "Mesh3D:triangle_indices")
        if v is not None and f is not None:
            meshes.append((np.asarray(v, dtype=float), np.asarray(f, dtype=np.int64)))

    meta: dict[str, Any] = {}
    for name, value in (ents.get(META, [{}]) or [{}])[-1].items():
        if name == "t" or value is None:
            continue
        key = name.split(":")[-1]
        arr = np.asarray(value)
        if key == "workspace_m":
            meta[key] = arr.astype(float)
        elif arr.size:
            meta[key] = arr[0].item() if isinstance(arr[0], np.generic) else arr[0]
    summary = _latest(ents.get(f"{META}/summary", []), "TextDocument:text")
    if summary is not None:
        meta["summary"] = json.loads(str(summary[0]))

    stats = {}
    for entity in ents:
        if entity.startswith(STATS + "/"):
            rows = temporal(entity, "Scalars:scalars")
            stats[entity[len(STATS) + 1 :]] = (
                np.array([t for t, _ in rows]),
                np.array([float(v[0]) for _, v in rows]),
            )

    trails = {}
    for j in range(TRAIL_TIERS):
        rows = temporal(f"{TRAILS}/{j}", "LineStrips3D:strips")
        if rows:
            trails[j] = (
                np.array([t for t, _ in rows]),
                [np.asarray(s, dtype=float).reshape(-1, 2, 3) for _, s in rows],
            )
    msg_rows = temporal(MESSAGES, "Arrows3D:origins")
    messages = None
    if msg_rows:
        messages = (np.array([t for t, _ in msg_rows]), [np.asarray(o) for _, o in msg_rows])

    return Recording(
        times=times,
        positions=positions,
        colors=colors,
        status=status,
        radii=radii,
        root_times=np.array([t for t, _ in root]),
        root_positions=np.concatenate([c for _, c in root]) if root else np.zeros((0, 3)),
        root_labels=root_labels,
        events=events,
        trees=trees,
        sphere_centers=sphere_centers,
        sphere_radii=sphere_radii,
        meshes=meshes,
        meta=meta,
        stats=stats,
        trails=trails,
        messages=messages,
        entity_paths=sorted(ents),
    )
