"""Figures in the style of the paper's Figures 5-13 (matplotlib 3D, Agg backend).

A figure is drawn from a :class:`~uuvnet.sim.results.RunResult`, a results JSON written with
``RunResult.to_json(path, with_trajectory=True)``, or an .rrd recording (read back with
:func:`uuvnet.app.recording.load_rrd`). Obstacles are spheres, UUVs green circles, broken
UUVs red circles, the initial tree blue segments, rebuilt trees red segments, and every
UUV's manoeuvre circles in a colour of its own.

Figures (``which``):

* ``initial`` (Fig. 5): positions at t = 0 and the initial tree.
* ``t20`` (Figs. 6, 9): manoeuvres until ``t`` (default 20 s), the initial tree, trees
  rebuilt by then, broken UUVs.
* ``trajectories`` (Figs. 7, 10, 12): manoeuvres until the end (or ``t``).
* ``final`` (Figs. 8, 11, 13): positions at the end (or ``t``), broken UUVs red.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Line3DCollection, Poly3DCollection  # noqa: E402

from uuvnet.core.observe import UUVStatus  # noqa: E402

FIGURES = ("initial", "t20", "trajectories", "final")
GREEN = "#1ebe32"
RED = "#e11e1e"
BLUE = "#1e50eb"
SPHERE = "#8c9bb4"
MAX_PATH_POINTS = 40_000  # manoeuvre circles drawn per figure, at most

BROKEN = (int(UUVStatus.DEAD), int(UUVStatus.BEACON))


@dataclass
class PlotData:
    """What a figure needs, whatever the source."""

    times: np.ndarray  # (T,)
    trajectory: np.ndarray  # (T, N, 3)
    status: np.ndarray  # (T, N)
    root: int
    workspace_m: np.ndarray  # (3,)
    sphere_centers: np.ndarray  # (S, 3)
    sphere_radii: np.ndarray  # (S,)
    trees: list[dict[str, Any]]  # {"t", "rebuilt", "edges": [(child, parent)], "root"}
    meshes: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list)
    title: str = ""

    def index_at(self, t: float) -> int:
        """Index of the last frame at or before ``t``."""
        k = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return max(k, 0)

    def root_at(self, t: float) -> int:
        """The root of the latest tree built by ``t`` (the scenario's root before that)."""
        root = self.root
        for tree in self.trees:
            if tree["t"] <= t + 1e-9 and tree.get("root") is not None:
                root = int(tree["root"])
        return root


def _trees_from_events(events: list[Any]) -> list[dict[str, Any]]:
    trees = []
    for e in events:
        kind = e["kind"] if isinstance(e, dict) else e.kind
        if kind != "tree_built":
            continue
        data = e if isinstance(e, dict) else e.data
        t = e["t"] if isinstance(e, dict) else e.t
        trees.append(
            {
                "t": float(t),
                "rebuilt": bool(data.get("rebuilt", False)),
                "edges": [(int(c), int(p)) for c, p in data.get("edges", [])],
                "root": data.get("root"),
            }
        )
    return trees


def from_result(result: Any) -> PlotData:
    """Plot data from a :class:`~uuvnet.sim.results.RunResult` (the t = 0 frame included)."""
    s = result.setup
    times = np.asarray(result.times, dtype=float)
    traj = np.asarray(result.trajectory, dtype=float)
    status = np.asarray(result.status, dtype=int)
    if len(times) == 0 or times[0] > 0:
        times = np.concatenate([[0.0], times])
        traj = np.concatenate([np.asarray(s.initial_positions, dtype=float)[None], traj])
        status = np.concatenate([np.zeros((1, s.n_uuvs), dtype=int), status])
    return PlotData(
        times=times,
        trajectory=traj,
        status=status,
        root=int(s.root),
        workspace_m=np.asarray(s.workspace_m, dtype=float),
        sphere_centers=np.asarray(s.sphere_centers, dtype=float).reshape(-1, 3),
        sphere_radii=np.asarray(s.sphere_radii, dtype=float),
        trees=_trees_from_events(result.events),
        meshes=list(s.meshes),
        title=f"{s.scenario}, seed {s.seed}",
    )


def from_json(path: str | Path) -> PlotData:
    """Plot data from a results JSON written with ``with_trajectory=True``."""
    try:
        d = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ValueError(f"{path}: not a readable results JSON file: {e}") from None
    if not isinstance(d, dict) or "trajectory" not in d or "setup" not in d:
        raise ValueError(
            f"{path}: no trajectory in this results file; write it with "
            "RunResult.to_json(path, with_trajectory=True)"
        )
    try:
        return _from_dict(d)
    except (KeyError, TypeError, ValueError, IndexError) as e:
        raise ValueError(
            f"{path}: a results file with a malformed trajectory or setup: {type(e).__name__}: {e}"
        ) from None


def _from_dict(d: dict[str, Any]) -> PlotData:
    s = d["setup"]
    traj = np.asarray(d["trajectory"], dtype=float)
    n = traj.shape[1] if traj.ndim == 3 else int(d.get("n_uuvs", 0))
    return PlotData(
        times=np.asarray(d["times"], dtype=float),
        trajectory=traj.reshape(-1, n, 3),
        status=np.asarray(d["status"], dtype=int).reshape(-1, n),
        root=int(s["root"]),
        workspace_m=np.asarray(s["workspace_m"], dtype=float),
        sphere_centers=np.asarray(s["sphere_centers"], dtype=float).reshape(-1, 3),
        sphere_radii=np.asarray(s["sphere_radii"], dtype=float),
        trees=_trees_from_events(d.get("events", [])),
        title=f"{d.get('scenario', '')}, seed {d.get('seed', '')}",
    )


def from_rrd(path: str | Path) -> PlotData:
    """Plot data from a uuvnet .rrd recording."""
    from uuvnet.app.recording import load_rrd

    rec = load_rrd(path)
    meta = rec.meta
    ws = meta.get("workspace_m")
    if ws is None:
        ws = np.ceil(rec.positions.reshape(-1, 3).max(axis=0))
    return PlotData(
        times=rec.times,
        trajectory=rec.positions.astype(float),
        status=rec.status,
        root=int(meta.get("root", rec.positions.shape[1] - 1)),
        workspace_m=np.asarray(ws, dtype=float),
        sphere_centers=rec.sphere_centers,
        sphere_radii=rec.sphere_radii,
        trees=[
            {"t": tr["t"], "rebuilt": tr["rebuilt"], "edges": tr["edges"], "root": tr["root"]}
            for tr in rec.trees
        ],
        meshes=rec.meshes,
        title=f"{meta.get('scenario', '')}, seed {meta.get('seed', '')}",
    )


def load_plot_data(source: Any) -> PlotData:
    """PlotData from a RunResult, a PlotData, or a path to a .json / .rrd file."""
    if isinstance(source, PlotData):
        return source
    if hasattr(source, "trajectory") and hasattr(source, "setup"):
        return from_result(source)
    path = Path(source)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    if path.suffix == ".rrd":
        return from_rrd(path)
    if path.suffix == ".json":
        return from_json(path)
    raise ValueError(f"{path}: expected a .rrd recording or a results .json file")


# ------------------------------------------------------------------- drawing
def _draw_spheres(ax: Any, centers: np.ndarray, radii: np.ndarray) -> None:
    u = np.linspace(0, 2 * np.pi, 16)
    v = np.linspace(0, np.pi, 9)
    cu, su, cv, sv = np.cos(u), np.sin(u), np.cos(v), np.sin(v)
    for c, r in zip(centers, radii, strict=True):
        x = c[0] + r * np.outer(cu, sv)
        y = c[1] + r * np.outer(su, sv)
        z = c[2] + r * np.outer(np.ones_like(u), cv)
        ax.plot_surface(x, y, z, color=SPHERE, alpha=0.35, linewidth=0.2, edgecolor="#5a6478")


def _draw_meshes(ax: Any, meshes: list[tuple[np.ndarray, np.ndarray]]) -> None:
    for vertices, faces in meshes:
        v = np.asarray(vertices, dtype=float)
        f = np.asarray(faces, dtype=int)
        poly = Poly3DCollection(v[f], facecolor="#a08c78", edgecolor="none", alpha=0.3)
        ax.add_collection3d(poly)


def _draw_tree(ax: Any, pos: np.ndarray, edges: list[tuple[int, int]], color: str) -> None:
    if not edges:
        return
    e = np.asarray(edges, dtype=int)
    segs = np.stack([pos[e[:, 0]], pos[e[:, 1]]], axis=1)
    ax.add_collection3d(Line3DCollection(segs, colors=color, linewidths=1.4))


def _draw_paths(ax: Any, data: PlotData, k_end: int) -> None:
    """Every UUV's manoeuvre up to frame ``k_end`` as circles in its own colour."""
    from uuvnet.app.recording import uuv_palette

    traj = data.trajectory[: k_end + 1]
    T, N = traj.shape[:2]
    stride = max(1, int(np.ceil(T * N / MAX_PATH_POINTS)))
    frames = np.arange(0, T, stride)
    if frames[-1] != T - 1:
        frames = np.append(frames, T - 1)
    sub = traj[frames]  # (F, N, 3)
    moved = np.ones(sub.shape[:2], dtype=bool)
    moved[1:] = np.linalg.norm(np.diff(sub, axis=0), axis=2) > 1e-6
    palette = uuv_palette(N).astype(float) / 255.0
    f_idx, u_idx = np.nonzero(moved)
    pts = sub[f_idx, u_idx]
    ax.scatter(
        pts[:, 0],
        pts[:, 1],
        pts[:, 2],
        s=9,
        facecolors="none",
        edgecolors=palette[u_idx],
        linewidths=0.7,
        depthshade=False,
    )


def _draw_fleet(
    ax: Any, pos: np.ndarray, status: np.ndarray, root: int, healthy: bool = True
) -> None:
    broken = np.isin(status, BROKEN)
    ok = ~broken
    if healthy and ok.any():
        ax.scatter(
            *pos[ok].T, s=42, facecolors="none", edgecolors=GREEN, linewidths=1.6,
            depthshade=False, label="UUV",
        )  # fmt: skip
    if broken.any():
        ax.scatter(
            *pos[broken].T, s=42, facecolors="none", edgecolors=RED, linewidths=1.6,
            depthshade=False, label="broken UUV",
        )  # fmt: skip
    if 0 <= root < len(pos):
        ax.scatter(
            *pos[root], s=160, marker="*", color="#ffaa00", edgecolors="k", linewidths=0.6,
            depthshade=False, label=f"root u{root}",
        )  # fmt: skip


def _setup_axes(ax: Any, data: PlotData) -> None:
    w = data.workspace_m
    ax.set_xlim(0, w[0])
    ax.set_ylim(0, w[1])
    ax.set_zlim(w[2], 0)  # NED: depth grows downwards
    ax.set_box_aspect(tuple(w / w.max()))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("z down [m]")
    ax.view_init(elev=22, azim=-58)


def draw(data: PlotData, which: str, t: float | None = None) -> Any:
    """The matplotlib Figure for ``which`` in :data:`FIGURES`."""
    if which not in FIGURES:
        raise ValueError(f"unknown figure {which!r}; choose one of {', '.join(FIGURES)}")
    if len(data.times) == 0:
        raise ValueError("no trajectory to draw (was the run recorded without trajectories?)")
    if which == "initial":
        t_fig = float(data.times[0])
    elif which == "t20":
        t_fig = 20.0 if t is None else float(t)
    else:
        t_fig = float(data.times[-1]) if t is None else float(t)
    k = data.index_at(t_fig)
    pos_t = data.trajectory[k]
    status_t = data.status[k]
    root = data.root_at(t_fig)
    first = [tr for tr in data.trees if not tr["rebuilt"]]
    rebuilt = [tr for tr in data.trees if tr["rebuilt"] and tr["t"] <= t_fig + 1e-9]

    fig = plt.figure(figsize=(8.0, 7.0), dpi=120)
    ax = fig.add_subplot(projection="3d")
    _setup_axes(ax, data)
    _draw_spheres(ax, data.sphere_centers, data.sphere_radii)
    _draw_meshes(ax, data.meshes)

    def tree_positions(tree: dict[str, Any]) -> np.ndarray:
        return data.trajectory[data.index_at(tree["t"])]

    if which == "initial":
        if first:
            _draw_tree(ax, tree_positions(first[0]), first[0]["edges"], BLUE)
        _draw_fleet(ax, data.trajectory[0], data.status[0], data.root_at(0.0))
        title = "Initial positions (green) and tree T (blue)"
    elif which in ("t20", "trajectories"):
        _draw_paths(ax, data, k)
        if first:
            _draw_tree(ax, tree_positions(first[0]), first[0]["edges"], BLUE)
        if rebuilt:
            last = rebuilt[-1]
            _draw_tree(ax, tree_positions(last), last["edges"], RED)
        # broken UUVs in red; in t20 also the healthy ones where they are now
        _draw_fleet(ax, pos_t, status_t, root, healthy=(which == "t20"))
        title = f"Manoeuvres until t = {data.times[k]:.1f} s"
    else:
        _draw_fleet(ax, pos_t, status_t, root)
        title = f"Positions at t = {data.times[k]:.1f} s"
    n_broken = int(np.isin(status_t, BROKEN).sum())
    if n_broken and which != "initial":
        title += f" ({n_broken} broken, red)"
    ax.set_title(f"{title}\n{data.title}", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=8, framealpha=0.8)
    fig.tight_layout()
    return fig


def figure(source: Any, which: str, out: str | Path, t: float | None = None) -> Path:
    """Draw figure ``which`` of ``source`` (RunResult, .json or .rrd) to the PNG ``out``."""
    data = load_plot_data(source)
    fig = draw(data, which, t)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, format="png")
    finally:
        plt.close(fig)
    return out
