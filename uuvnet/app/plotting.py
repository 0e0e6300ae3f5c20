"""Figures in the style of the paper's Figures 5-13 (matplotlib 3D, Agg backend).

A figure is drawn from a :class:`~uuvnet.sim.results.RunResult`, a results JSON written with
``RunResult.to_json(path, with_trajectory=True)``, or an .rrd recording (read back with
:func:`uuvnet.app.recording.load_rrd`). Obstacles are spheres, UUVs green circles, broken
UUVs red circles, the initial tree blue segments, rebuilt trees red segments, and every
UUV's manoeuvre circles in a colour of its own.

Figures (``which``):

* ``initial`` (Fig. 5): positions at t = 0 and the initial tree.
* ``t20`` (Figs. 6, 9): manoeuvres until the first tick at or after ``t`` (default: the
  tick the tree rebuilt after the first fault was built on, else the fault, else 20 s),
  the initial tree, broken UUVs and the last tree rebuilt by then (labelled with the
  time it was built).
* ``trajectories`` (Figs. 7, 10, 12): manoeuvres until the end (or ``t``), start and end
  of every path marked.
* ``final`` (Figs. 8, 11, 13): positions at the end (or ``t``), broken UUVs red.

Every tree is drawn on the fleet of the moment it was built (:meth:`PlotData.frame_of`).
UUVs gathered at the root (closer than :data:`GATHER_FRACTION` of the view) are counted
in the title and drawn again in a zoomed panel on the right.

The axes frame the fleet, not the workspace: the extent of every UUV over the drawn
interval ([0, t]; Fig. 5: until the initial tree) plus a margin (:func:`view_box`), in true
proportions; obstacles are clipped to that view.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uuvnet.app.outputs import atomic_output
from uuvnet.core.observe import UUVStatus

FIGURES = ("initial", "t20", "trajectories", "final")
#: File formats a figure can be written in (matplotlib's names; the command line's
#: ``--format``).
FORMATS = ("png", "svg", "pdf")
GREEN = "#1ebe32"
RED = "#e11e1e"
BLUE = "#1e50eb"
SPHERE = "#8c9bb4"
MAX_PATH_POINTS = 40_000  # manoeuvre circles drawn per figure, at most
#: The margin around the fleet's extent: this fraction of its largest side, at least
#: MARGIN_MIN_M metres.
MARGIN_FRACTION = 0.08
MARGIN_MIN_M = 4.0

#: UUVs closer to the root than this fraction of the view's largest side hide behind its
#: marker: they are counted in the title and drawn again in a zoomed inset.
GATHER_FRACTION = 0.02
#: The zoomed panel: its width in inches (right of the 8-inch main view), its margin
#: around the gathered UUVs (fraction of their extent) and its least half side in metres.
INSET_WIDTH_IN = 3.2
INSET_MARGIN = 0.15
INSET_MIN_HALF_M = 0.05

BROKEN = (int(UUVStatus.DEAD), int(UUVStatus.BEACON))
#: Drawing order (the 3D axes keep it: computed_zorder is off), back to front.
Z_OBSTACLE, Z_PATH, Z_TREE, Z_REBUILT, Z_MARK, Z_FLEET = 1, 2, 3, 4, 5, 6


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

    def index_from(self, t: float) -> int:
        """Index of the first frame at or after ``t`` (the last frame if none)."""
        k = int(np.searchsorted(self.times, t - 1e-9, side="left"))
        return min(k, len(self.times) - 1)

    def frame_of(self, tree: dict[str, Any]) -> int:
        """The frame a tree is drawn on: the last tick at or before the time it was built
        (the fleet it was built on; UUVs move only at ticks)."""
        return self.index_at(float(tree["t"]))

    def answer_tree(self) -> dict[str, Any] | None:
        """The first rebuilt tree with an edge built after the first fault (the tree
        that answers it), or ``None``."""
        fault = self.fault_time()
        if fault is None:
            return None
        for tree in self.trees:
            if tree["rebuilt"] and tree["edges"] and tree["t"] >= fault - 1e-9:
                return tree
        return None

    def fault_time(self) -> float | None:
        """Time of the first frame with a broken UUV (``None`` when nobody broke)."""
        broken = np.isin(self.status, BROKEN).any(axis=1)
        return float(self.times[int(np.argmax(broken))]) if broken.any() else None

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
def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, imported on first use (it costs start-up
    time that only a figure needs)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def view_box(
    points: np.ndarray, workspace_m: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper corners of a figure's view: the bounding box of ``points`` (K,3)
    plus a margin of :data:`MARGIN_FRACTION` of its largest side (at least
    :data:`MARGIN_MIN_M`), kept inside the workspace."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    margin = max(MARGIN_MIN_M, MARGIN_FRACTION * float((hi - lo).max()))
    lo, hi = lo - margin, hi + margin
    if workspace_m is not None:
        w = np.asarray(workspace_m, dtype=float)
        lo, hi = np.maximum(lo, 0.0), np.minimum(hi, w)
    return lo, hi


def _spheres_in_view(
    centers: np.ndarray, radii: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """Which spheres intersect the view box (distance from the centre to the box < r)."""
    if len(radii) == 0:
        return np.zeros(0, dtype=bool)
    nearest = np.clip(centers, lo, hi)
    return np.linalg.norm(centers - nearest, axis=1) < radii


def _draw_spheres(
    ax: Any, centers: np.ndarray, radii: np.ndarray, lo: np.ndarray, hi: np.ndarray
) -> None:
    u = np.linspace(0, 2 * np.pi, 24)
    v = np.linspace(0, np.pi, 13)
    cu, su, cv, sv = np.cos(u), np.sin(u), np.cos(v), np.sin(v)
    keep = _spheres_in_view(centers, radii, lo, hi)
    for c, r in zip(centers[keep], radii[keep], strict=True):
        x = c[0] + r * np.outer(cu, sv)
        y = c[1] + r * np.outer(su, sv)
        z = c[2] + r * np.outer(np.ones_like(u), cv)
        ax.plot_surface(
            x, y, z, color=SPHERE, alpha=0.22, linewidth=0.15, edgecolor="#5a6478",
            axlim_clip=True, zorder=Z_OBSTACLE,
        )  # fmt: skip


def _draw_meshes(
    ax: Any, meshes: list[tuple[np.ndarray, np.ndarray]], lo: np.ndarray, hi: np.ndarray
) -> None:
    """Mesh obstacles clipped to the view: subdivided, then only the triangles inside."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    from trimesh.remesh import subdivide_to_size

    for vertices, faces in meshes:
        v = np.asarray(vertices, dtype=float)
        f = np.asarray(faces, dtype=int)
        v, f = subdivide_to_size(v, f, max_edge=float((hi - lo).max()) / 12.0, max_iter=8)
        tri = v[f]  # (F, 3, 3)
        inside = ((tri >= lo - 1e-6) & (tri <= hi + 1e-6)).all(axis=(1, 2))
        if inside.any():
            poly = Poly3DCollection(tri[inside], facecolor="#a08c78", edgecolor="none",
                                    alpha=0.3, zorder=Z_OBSTACLE)  # fmt: skip
            ax.add_collection3d(poly)


def _draw_tree(
    ax: Any,
    pos: np.ndarray,
    edges: list[tuple[int, int]],
    color: str,
    label: str | None = None,
    rebuilt: bool = False,
) -> None:
    if not edges:
        return
    e = np.asarray(edges, dtype=int)
    segs = np.stack([pos[e[:, 0]], pos[e[:, 1]]], axis=1)
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    ax.add_collection3d(
        Line3DCollection(
            segs, colors=color, linewidths=2.0 if rebuilt else 1.2, label=label,
            zorder=Z_REBUILT if rebuilt else Z_TREE,
        )
    )  # fmt: skip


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
        s=7,
        facecolors="none",
        edgecolors=palette[u_idx],
        linewidths=0.6,
        depthshade=False,
        zorder=Z_PATH,
    )


def _draw_marks(ax: Any, start: np.ndarray, end: np.ndarray | None, t_end: float) -> None:
    """Start (black triangles) and, when given, end (black squares) of every path."""
    ax.scatter(
        *start.T, s=14, marker="^", color="#303030", alpha=0.8, depthshade=False,
        label="start (t = 0)", zorder=Z_MARK,
    )  # fmt: skip
    if end is not None:
        ax.scatter(
            *end.T, s=30, marker="s", facecolors="none", edgecolors="k", linewidths=1.1,
            depthshade=False, label=f"end (t = {t_end:.1f} s)", zorder=Z_MARK,
        )  # fmt: skip


def _draw_fleet(
    ax: Any,
    pos: np.ndarray,
    status: np.ndarray,
    root: int,
    healthy: bool = True,
    labels: bool = True,
) -> None:
    """Healthy UUVs green, broken red, the root a star (legend labels unless ``labels``
    is off, as in the inset)."""
    broken = np.isin(status, BROKEN)
    ok = ~broken

    def label(text: str) -> str:
        return text if labels else f"_{text}"  # a leading underscore: not in the legend

    if healthy and ok.any():
        ax.scatter(
            *pos[ok].T, s=42, facecolors="none", edgecolors=GREEN, linewidths=1.6,
            depthshade=False, label=label("UUV"), zorder=Z_FLEET,
        )  # fmt: skip
    if broken.any():
        ax.scatter(
            *pos[broken].T, s=42, facecolors="none", edgecolors=RED, linewidths=1.6,
            depthshade=False, label=label("broken UUV"), zorder=Z_FLEET,
        )  # fmt: skip
    if 0 <= root < len(pos):
        ax.scatter(
            *pos[root], s=160 if labels else 70, marker="*", color="#ffaa00", edgecolors="k",
            linewidths=0.6, depthshade=False, label=label(f"root u{root}"), zorder=Z_FLEET + 1,
        )  # fmt: skip


def _setup_axes(ax: Any, lo: np.ndarray, hi: np.ndarray) -> None:
    """Axes over the box [lo, hi] in true proportions (NED: depth grows downwards)."""
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(hi[2], lo[2])
    span = hi - lo
    ax.set_box_aspect(tuple(span / span.max()))
    ax.set_xlabel("x north [m]")
    ax.set_ylabel("y east [m]")
    ax.set_zlabel("z down [m]")
    ax.view_init(elev=22, azim=-58)


def check_time(data: PlotData, t: float | None) -> None:
    """Refuse a figure time the run does not have: not finite, negative, or after the
    last recorded frame (a figure drawn there would show another moment than asked)."""
    if t is None:
        return
    if not math.isfinite(t) or t < 0:
        raise ValueError(f"--time {t:g}: must be a finite time >= 0 s")
    end = float(data.times[-1]) if len(data.times) else 0.0
    if t > end + 1e-9:
        raise ValueError(f"--time {t:g}: after the end of the run ({end:g} s); give 0..{end:g}")


def figure_time(data: PlotData, which: str, t: float | None = None) -> tuple[float, int]:
    """The requested time of figure ``which`` and the frame drawn for it.

    ``t20`` without ``t``: the tree rebuilt in answer to the first fault, on the frame it
    was built on (so that tree and fleet are one moment), else the first tick at or
    after the fault, else at or after 20 s."""
    if which == "initial":
        return float(data.times[0]), 0
    if which == "t20":
        if t is None:
            answer = data.answer_tree()
            if answer is not None:
                return float(answer["t"]), data.frame_of(answer)
        t_fig = float(t) if t is not None else (data.fault_time() or 20.0)
        return t_fig, data.index_from(t_fig)
    t_fig = float(data.times[-1]) if t is None else float(t)
    return t_fig, data.index_at(t_fig)


def root_crowd(pos: np.ndarray, root: int, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Ids of the UUVs (not the root) whose markers would cover the root's at the scale
    of the view [lo, hi]: closer to it than :data:`GATHER_FRACTION` of the view's
    largest side."""
    if not 0 <= root < len(pos):
        return np.zeros(0, dtype=int)
    radius = GATHER_FRACTION * float((np.asarray(hi) - np.asarray(lo)).max())
    near = np.linalg.norm(pos - pos[root], axis=1) <= radius
    near[root] = False
    return np.flatnonzero(near)


def inset_box(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A cube around ``points`` (K, 3) with a margin: the zoomed inset's view."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    half = 0.5 * float((hi - lo).max()) * (1.0 + 2 * INSET_MARGIN) + INSET_MIN_HALF_M
    mid = (lo + hi) / 2.0
    return mid - half, mid + half


def _draw_inset(
    fig: Any, where: Any, pos: np.ndarray, status: np.ndarray, root: int, crowd: np.ndarray
) -> Any:
    """A zoomed 3D panel (at the grid cell ``where``) of the root and the UUVs gathered
    at it."""
    ids = np.concatenate([[root], crowd]).astype(int)
    lo, hi = inset_box(pos[ids])
    ax = fig.add_subplot(where, projection="3d", computed_zorder=False)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(hi[2], lo[2])
    ax.set_box_aspect((1.0, 1.0, 1.0))
    ax.view_init(elev=22, azim=-58)
    ax.tick_params(labelsize=5.5, pad=0)
    ax.set_title(f"zoom: {len(crowd)} UUVs at the root\n({hi[0] - lo[0]:.2g} m box)", fontsize=8)
    sub_root = 0  # the root is the first of ids
    _draw_fleet(ax, pos[ids], status[ids], sub_root, labels=False)
    return ax


def draw(data: PlotData, which: str, t: float | None = None) -> Any:
    """The matplotlib Figure for ``which`` in :data:`FIGURES`."""
    if which not in FIGURES:
        raise ValueError(f"unknown figure {which!r}; choose one of {', '.join(FIGURES)}")
    if len(data.times) == 0:
        raise ValueError("no trajectory to draw (was the run recorded without trajectories?)")
    check_time(data, t)
    t_fig, k = figure_time(data, which, t)
    t_k = float(data.times[k])
    t_trees = max(t_fig, t_k)  # trees built by then (the answer tree's own time included)
    pos_t = data.trajectory[k]
    status_t = data.status[k]
    root = data.root_at(t_trees)
    first = [tr for tr in data.trees if not tr["rebuilt"]]
    rebuilt = [tr for tr in data.trees if tr["rebuilt"] and tr["t"] <= t_trees + 1e-9]

    # the drawn interval (Fig. 5: until the initial tree) decides the view
    k_view = k
    if which == "initial":
        k_view = data.frame_of(first[0]) if first else 0
    lo, hi = view_box(data.trajectory[: k_view + 1], data.workspace_m)

    if which == "initial":
        pos_t, status_t = data.trajectory[0], data.status[0]
        root = data.root_at(0.0)
    crowd = root_crowd(pos_t, root, lo, hi)
    # UUVs gathered at the root get a zoomed panel on the right, so none is hidden
    fig = _pyplot().figure(figsize=(8.0 + INSET_WIDTH_IN * bool(len(crowd)), 7.0), dpi=120)
    grid = fig.add_gridspec(1, 2, width_ratios=(8.0, INSET_WIDTH_IN)) if len(crowd) else None
    ax = fig.add_subplot(grid[0] if grid else 111, projection="3d", computed_zorder=False)
    _setup_axes(ax, lo, hi)
    _draw_spheres(ax, data.sphere_centers, data.sphere_radii, lo, hi)
    _draw_meshes(ax, data.meshes, lo, hi)

    def draw_tree(tree: dict[str, Any], color: str, label: str, rebuilt: bool = False) -> None:
        # every tree on the fleet of the moment it was built (never another frame's)
        _draw_tree(ax, data.trajectory[data.frame_of(tree)], tree["edges"], color, label,
                   rebuilt=rebuilt)  # fmt: skip

    if which == "initial":
        if first:
            draw_tree(first[0], BLUE, f"tree T (t = {first[0]['t']:.1f} s)")
        _draw_fleet(ax, pos_t, status_t, root)
        title = "Initial positions (green) and tree T (blue)"
    elif which in ("t20", "trajectories"):
        _draw_paths(ax, data, k)
        if first:
            draw_tree(first[0], BLUE, f"tree T (t = {first[0]['t']:.1f} s)")
        if rebuilt:
            last = rebuilt[-1]
            draw_tree(last, RED, f"rebuilt tree (built t = {last['t']:.1f} s)", rebuilt=True)
        _draw_marks(ax, data.trajectory[0], pos_t if which == "trajectories" else None, t_k)
        # broken UUVs in red; in t20 also the healthy ones where they are now
        _draw_fleet(ax, pos_t, status_t, root, healthy=(which == "t20"))
        title = f"Manoeuvres until t = {t_k:.1f} s"
        fault = data.fault_time()
        if which == "t20" and fault is not None and fault <= t_k + 1e-9:
            title += f", fault at {fault:.1f} s"
    else:
        _draw_fleet(ax, pos_t, status_t, root)
        title = f"Positions at t = {t_k:.1f} s"
    n_broken = int(np.isin(status_t, BROKEN).sum())
    if n_broken and which != "initial":
        title += f" ({n_broken} broken, red)"
    if len(crowd):
        title += f"; {len(crowd)} UUVs at the root u{root} (zoom)"
    ax.set_title(f"{title}\n{data.title}", fontsize=10)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(loc="upper left", fontsize=7.5, framealpha=0.85)
    if grid is not None:
        _draw_inset(fig, grid[1], pos_t, status_t, root, crowd)
    fig.tight_layout()
    return fig


def figure(
    source: Any, which: str, out: str | Path, t: float | None = None, fmt: str = "png"
) -> Path:
    """Draw figure ``which`` of ``source`` (RunResult, .json or .rrd) to ``out`` as
    ``fmt`` (one of :data:`FORMATS`), written whole or not at all."""
    if fmt not in FORMATS:
        raise ValueError(f"format {fmt!r}: choose one of {', '.join(FORMATS)}")
    data = load_plot_data(source)
    fig = draw(data, which, t)
    out = Path(out)
    try:
        save_figure(fig, out, "--out", fmt)
    finally:
        _pyplot().close(fig)
    return out


def save_figure(fig: Any, path: Path, what: str, fmt: str = "png") -> Path:
    """Write ``fig`` to ``path`` whole or not at all (:func:`~uuvnet.app.outputs.atomic_output`;
    ``what`` names the output in an error)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(path, what) as tmp:
        fig.savefig(tmp, format=fmt)
    return path
