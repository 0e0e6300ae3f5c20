"""Initial placement of the fleet and the true neighbour graph (model §3, 9).

``walk`` (the paper scenario's rule, model §9): the root first, uniformly in free space at
least ``obstacle_clearance_m`` from every obstacle; each next UUV at a distance uniform in
``[walk_step_min, walk_step_max] * r_s``, in a uniform random direction, from the UUV
placed just before it. A candidate is rejected if it is inside an obstacle (with the
clearance margin), outside the box, closer than ``walk_spacing * r_s`` to a placed UUV, or
without line of sight to its anchor; after ``max_rejections`` rejections in a row the
anchor is drawn uniformly among all placed UUVs.

``ball``: each candidate's anchor is drawn uniformly among the placed UUVs and the offset
uniformly in the ball of radius ``ball_radius * r_s``; spacing ``2 * epsilon``; the same
obstacle, box and line-of-sight rules.

The true neighbour graph G0 at P_thres must be connected; otherwise the whole fleet is
redrawn, up to ``max_deploy_attempts`` times, and :class:`DeploymentError` says which rule
failed and what to change.

Candidates are drawn in small batches and the first valid one in draw order is taken,
which has the same distribution as drawing them one at a time.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from uuvnet.physics.links import linked, segment_test
from uuvnet.physics.signal import SignalModel, thresholds

if TYPE_CHECKING:
    import networkx as nx

    from uuvnet.core.config import Scenario
    from uuvnet.physics.obstacles import ObstacleField

__all__ = [
    "DeploymentError",
    "check_packing",
    "deploy",
    "free_point_chance_bound",
    "is_connected",
    "neighbour_graph",
    "neighbour_pairs",
    "packing_bound",
]

#: Uniform samples tried for the root before the free space is declared empty.
ROOT_SAMPLES = 50_000
#: Anchor re-draws for one UUV (each after ``max_rejections`` rejections) before the
#: attempt is abandoned and the whole fleet redrawn.
MAX_REANCHORS = 100
#: Whole-fleet attempts in a row that could not place every UUV before the deployment is
#: given up (a box too crowded for the fleet: redrawing does not help, and each attempt
#: costs a full search of the crowded box).
PLACEMENT_FAILURES_IN_A_ROW = 3
#: Candidates drawn per vectorised batch.
BATCH = 32
#: Placed points kept out of the k-d tree and checked by brute force until a rebuild.
TREE_REBUILD = 256


class DeploymentError(RuntimeError):
    """The fleet cannot be placed under the scenario's rules; the message says why."""


class _Failed(Exception):
    """One placement attempt failed (internal; the reason is the message)."""


class _NoFreeSpace(_Failed):
    """No free point for the root: redrawing the fleet cannot help."""


# --------------------------------------------------------------------------- spacing


class _SpacingIndex:
    """Placed points with a fast "any point closer than r?" test: a cKDTree over the
    bulk plus brute force over the points added since the last rebuild."""

    def __init__(self, n_max: int, r: float) -> None:
        self.pts = np.empty((n_max, 3))
        self.n = 0
        self.r = float(r)
        self.tree: cKDTree | None = None
        self.n_tree = 0

    def add(self, p: NDArray[np.float64]) -> None:
        self.pts[self.n] = p
        self.n += 1
        if self.n - self.n_tree >= TREE_REBUILD:
            self.tree = cKDTree(self.pts[: self.n])
            self.n_tree = self.n

    def clear_of(self, c: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True for candidates at distance >= r from every placed point."""
        ok = np.ones(len(c), dtype=bool)
        if self.r <= 0 or self.n == 0:
            return ok
        if self.tree is not None:
            d, _ = self.tree.query(c, k=1, distance_upper_bound=self.r)
            ok &= ~(d < self.r)
        recent = self.pts[self.n_tree : self.n]
        if len(recent):
            d2 = ((c[:, None, :] - recent[None, :, :]) ** 2).sum(-1)
            ok &= ~(d2 < self.r * self.r).any(axis=1)
        return ok


# --------------------------------------------------------------------------- sampling


def _unit_vectors(n: int, rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.normal(size=(n, 3))
    norm = np.linalg.norm(v, axis=1, keepdims=True)
    norm[norm == 0] = 1.0
    return v / norm


def _in_box(p: NDArray[np.float64], size: NDArray[np.float64]) -> NDArray[np.bool_]:
    return np.all((p >= 0.0) & (p <= size), axis=1)


def _place_root(
    size: NDArray[np.float64], obstacles: ObstacleField, clearance: float, rng
) -> NDArray[np.float64]:
    """A uniform point of the box at least ``clearance`` from every obstacle."""
    tried = 0
    chunk = 64
    while tried < ROOT_SAMPLES:
        c = rng.uniform(0.0, 1.0, size=(chunk, 3)) * size
        free = ~np.asarray(obstacles.contains(c, margin=clearance), dtype=bool)
        if free.any():
            return c[int(np.argmax(free))]
        tried += chunk
        chunk = min(chunk * 4, 16_384)
    raise _NoFreeSpace(
        f"no point of the box at least {clearance} m from every obstacle in {tried} uniform "
        "samples (the obstacles fill the free space)"
    )


def _walk(
    scenario: Scenario, obstacles: ObstacleField, rng: np.random.Generator, r_s: float
) -> NDArray[np.float64]:
    """One attempt of the walk or ball rule; positions in placement order."""
    fleet = scenario.fleet
    n = fleet.n_uuvs
    size = np.asarray(scenario.workspace.size_m, dtype=float)
    clearance = float(fleet.obstacle_clearance_m)
    ball = fleet.deployment == "ball"
    spacing = _spacing(scenario, r_s)
    lo, hi = fleet.walk_step_min * r_s, fleet.walk_step_max * r_s
    radius = fleet.ball_radius * r_s

    pts = np.empty((n, 3))
    pts[0] = _place_root(size, obstacles, clearance, rng)
    index = _SpacingIndex(n, spacing)
    index.add(pts[0])
    for k in range(1, n):
        anchor = k - 1
        rejections = 0
        reanchors = 0
        while True:
            m = BATCH if ball else min(BATCH, fleet.max_rejections - rejections)
            if ball:
                anchors = rng.integers(0, k, size=m)
                r = radius * rng.uniform(0.0, 1.0, size=m) ** (1.0 / 3.0)
            else:
                anchors = np.full(m, anchor)
                r = rng.uniform(lo, hi, size=m)
            c = pts[anchors] + _unit_vectors(m, rng) * r[:, None]
            ok = _in_box(c, size)
            ok[ok] = index.clear_of(c[ok])
            if ok.any():
                ok[ok] = ~np.asarray(obstacles.contains(c[ok], margin=clearance), dtype=bool)
            if ok.any():
                ok[ok] = ~np.asarray(obstacles.segment_blocked(pts[anchors[ok]], c[ok]), bool)
            if ok.any():
                first = int(np.argmax(ok))
                pts[k] = c[first]
                index.add(c[first])
                break
            rejections += m
            if ball:
                if rejections >= fleet.max_rejections * MAX_REANCHORS:
                    raise _Failed(
                        f"UUV {k + 1} of {n} could not be placed in {rejections} candidates "
                        f"around uniformly drawn placed UUVs (spacing {spacing:g} m)"
                    )
            elif rejections >= fleet.max_rejections:
                reanchors += 1
                if reanchors > MAX_REANCHORS:
                    raise _Failed(
                        f"UUV {k + 1} of {n} could not be placed: {MAX_REANCHORS} anchors "
                        f"drawn among the placed UUVs each gave {fleet.max_rejections} "
                        f"rejections in a row (step {lo:g}-{hi:g} m, spacing {spacing:g} m)"
                    )
                anchor = int(rng.integers(0, k))
                rejections = 0
    return pts


def _placement_r_s(scenario: Scenario) -> float:
    """The sensing range the placement steps are fractions of (model §3)."""
    th = thresholds(SignalModel(scenario.signal), scenario.fleet)
    return th.r_s_m if math.isfinite(th.r_s_m) and th.r_s_m > 0 else float(scenario.fleet.r_s_m)


def _spacing(scenario: Scenario, r_s: float) -> float:
    fleet = scenario.fleet
    return 2.0 * fleet.epsilon_m if fleet.deployment == "ball" else fleet.walk_spacing * r_s


def packing_bound(size_m: ArrayLike, spacing_m: float) -> float:
    """Most points of a box that are pairwise at least ``spacing_m`` apart: the balls of
    radius ``spacing/2`` around them are disjoint and lie in the box grown by that radius,
    so N <= vol(grown box) / vol(ball) (a volume bound; inf for no spacing)."""
    if spacing_m <= 0:
        return math.inf
    grown = np.asarray(size_m, dtype=float) + spacing_m
    log_n = float(np.log(grown).sum()) - math.log(math.pi / 6.0) - 3.0 * math.log(spacing_m)
    return math.exp(log_n) if log_n < 700 else math.inf  # logs: no overflow for huge boxes


#: Refuse a sphere field whose chance of leaving any given point free is below this.
FREE_POINT_CHANCE_MIN = 1e-12


def free_point_chance_bound(scenario: Scenario) -> float:
    """An upper bound of the chance that a given point of the box is outside every random
    sphere: each sphere (centre uniform in the box) covers any point with probability at
    least vol(ball of radius min(r, shortest side / 2)) / 8 / vol(box), since that ball's
    octant towards the point's farther sides lies in the box."""
    oc = scenario.obstacles
    size = np.asarray(scenario.workspace.size_m, dtype=float)
    lo, hi = oc.radius_min_m, oc.radius_max_m
    cap = min(hi, float(size.min()) / 2.0)
    # E[min(r, cap)^3] for r ~ U[lo, hi]: the integral below the cap, then the capped part
    if cap <= lo:
        e_r3 = cap**3
    else:
        e_r3 = ((cap**4 - lo**4) / 4.0 + cap**3 * (hi - cap)) / (hi - lo)
    p_cover = (math.pi / 6.0) * e_r3 / float(np.prod(size))
    if p_cover >= 1.0:
        return 0.0
    return math.exp(oc.n_spheres * math.log1p(-p_cover))


def check_packing(scenario: Scenario) -> None:
    """Fail at once when ``fleet.n_uuvs`` points at the deployment's spacing cannot fit in
    the box, or when the random spheres almost surely leave no free point (the placement
    would otherwise search for minutes before giving up)."""
    fleet = scenario.fleet
    free = free_point_chance_bound(scenario)
    if free < FREE_POINT_CHANCE_MIN:
        size = "x".join(f"{s:g}" for s in scenario.workspace.size_m)
        raise DeploymentError(
            f"scenario {scenario.name!r}: obstacles.n_spheres = {scenario.obstacles.n_spheres} "
            f"spheres of radius {scenario.obstacles.radius_min_m:g}-"
            f"{scenario.obstacles.radius_max_m:g} m fill the {size} m box: a point is free "
            f"with a chance below {free:.1e}. To fix: lower obstacles.n_spheres or "
            "obstacles.radius_max_m, or enlarge workspace.size_m."
        )
    spacing = _spacing(scenario, _placement_r_s(scenario))
    bound = packing_bound(scenario.workspace.size_m, spacing)
    if fleet.n_uuvs > bound:
        size = "x".join(f"{s:g}" for s in scenario.workspace.size_m)
        key = "fleet.epsilon_m" if fleet.deployment == "ball" else "fleet.walk_spacing"
        raise DeploymentError(
            f"scenario {scenario.name!r}: fleet.n_uuvs = {fleet.n_uuvs} cannot fit in the "
            f"{size} m box at the {fleet.deployment} deployment's spacing of {spacing:g} m: "
            f"at most {int(bound)} points that far apart fit (a volume bound). To fix: lower "
            f"fleet.n_uuvs, enlarge workspace.size_m or lower {key}."
        )


def deploy(
    scenario: Scenario, obstacles: ObstacleField, rng: np.random.Generator
) -> NDArray[np.float64]:
    """Initial positions (N, 3) by the scenario's rule (model §9); ``positions[root_id]`` is
    the first UUV placed. G0 at P_thres is connected, else :class:`DeploymentError`."""
    check_packing(scenario)
    fleet = scenario.fleet
    signal = SignalModel(scenario.signal)
    th = thresholds(signal, fleet)
    r_s = _placement_r_s(scenario)
    n = fleet.n_uuvs
    # a hidden UUV (model §9, dynamic scenarios) is placed last: G0 of the others is then
    # connected without it, whatever later moves it behind its sphere
    hidden = scenario.obstacles.hidden_uuv
    rest = [i for i in range(n) if i not in (fleet.root_id, hidden)]
    order = np.array([fleet.root_id, *rest, *([] if hidden is None else [hidden])])
    p0 = np.full(n, float(scenario.signal.p0_db))
    n_placement_failed = n_disconnected = in_a_row = 0
    last = ""
    for attempt in range(fleet.max_deploy_attempts):
        try:
            placed = _walk(scenario, obstacles, rng, r_s)
        except _NoFreeSpace as e:
            raise DeploymentError(_message(scenario, str(e), root=True)) from None
        except _Failed as e:
            n_placement_failed += 1
            in_a_row += 1
            last = str(e)
            if in_a_row >= PLACEMENT_FAILURES_IN_A_ROW and attempt + 1 < fleet.max_deploy_attempts:
                tally = (
                    f"{in_a_row} attempts in a row could not place every UUV (the box is too "
                    f"crowded for the fleet; stopped before fleet.max_deploy_attempts = "
                    f"{fleet.max_deploy_attempts}); last: {last}"
                )
                raise DeploymentError(_message(scenario, tally)) from None
            continue
        in_a_row = 0
        positions = np.empty_like(placed)
        positions[order] = placed
        pairs = neighbour_pairs(positions, p0, obstacles, signal, th.p_thres_db)
        if is_connected(n, pairs):
            return positions
        n_disconnected += 1
        last = f"the true neighbour graph G0 at P_thres = {th.p_thres_db:.2f} dB is not connected"
    tally = (
        f"{fleet.max_deploy_attempts} attempts: {n_placement_failed} could not place every UUV, "
        f"{n_disconnected} gave a disconnected G0; last: {last}"
    )
    raise DeploymentError(_message(scenario, tally, hint_g0=n_disconnected > 0))


def _message(scenario: Scenario, reason: str, root: bool = False, hint_g0: bool = False) -> str:
    f = scenario.fleet
    size = "x".join(f"{s:g}" for s in scenario.workspace.size_m)
    rule = (
        f"{f.deployment} deployment (model §9: root at least {f.obstacle_clearance_m:g} m from "
        "every obstacle"
        + (
            f", steps {f.walk_step_min:g}-{f.walk_step_max:g} r_s from the previous UUV, "
            f"spacing {f.walk_spacing:g} r_s, line of sight to the anchor"
            if f.deployment == "walk"
            else f", offsets in the ball of {f.ball_radius:g} r_s, spacing 2 epsilon"
        )
        + ")"
    )
    if root:
        fix = "lower obstacles.n_spheres or obstacles.radius_max_m, or enlarge workspace.size_m"
    else:
        fix = (
            "lower obstacles.n_spheres or obstacles.radius_max_m, enlarge workspace.size_m, "
            "lower fleet.n_uuvs or fleet.walk_spacing, or raise fleet.max_deploy_attempts"
        )
        sig = SignalModel(scenario.signal)
        th = thresholds(sig, f)
        reach = sig.range_for_power(th.p_thres_db)
        step = (f.ball_radius if f.deployment == "ball" else f.walk_step_max) * th.r_s_m
        if hint_g0 and reach < step:
            fix = (
                f"the neighbour range at P_thres is {reach:.2f} m but placement steps reach "
                f"{step:.2f} m: lower fleet.walk_step_max (or fleet.ball_radius) or raise "
                f"fleet.r_s_m; or {fix}"
            )
    return (
        f"scenario {scenario.name!r}: cannot deploy {f.n_uuvs} UUVs in the {size} m box with "
        f"{scenario.obstacles.n_spheres} spheres by the {rule}: {reason}. To fix: {fix}."
    )


# --------------------------------------------------------------------------- graph


def neighbour_pairs(
    positions: ArrayLike,
    p0_db: ArrayLike,
    obstacles: ObstacleField,
    signal: SignalModel,
    p_link_db: float,
) -> NDArray[np.intp]:
    """Edges (E, 2), ``i < j``, sorted: line of sight clear and noise-free power
    ``>= p_link_db`` both ways, each emitter with its own P0 (scalar or (N,))."""
    pos = np.asarray(positions, dtype=float)
    n = len(pos)
    p0 = np.broadcast_to(np.asarray(p0_db, dtype=float), (n,))
    if n < 2:
        return np.empty((0, 2), dtype=np.intp)
    extent = float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0)))
    p0_max = float(p0.max())
    # Only the monotone-decreasing branch of eq 5 counts (as in Medium.audience): with
    # +gamma the power rises again beyond the turning distance (173.7 m in the paper
    # profile), and pairs on that rising branch are not neighbours.
    radius = min(signal.range_for_power(p_link_db, p0_max), extent)
    if radius <= 0:
        return np.empty((0, 2), dtype=np.intp)
    tree = cKDTree(pos)
    pairs = tree.query_pairs(radius * (1 + 1e-9) + 1e-9, output_type="ndarray")
    if len(pairs) == 0:
        return np.empty((0, 2), dtype=np.intp)
    blocked = segment_test(obstacles, pos)
    pairs = pairs[linked(signal, pos, p0, pairs[:, 0], pairs[:, 1], p_link_db, blocked)]
    pairs = np.sort(pairs, axis=1).astype(np.intp)
    if len(pairs):
        pairs = pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]
    return pairs


def is_connected(n: int, pairs: NDArray[np.intp]) -> bool:
    """Whether the graph on ``n`` nodes with edges ``pairs`` is connected."""
    if n <= 1:
        return True
    if len(pairs) < n - 1:
        return False
    adj = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    n_comp, _ = connected_components(adj, directed=False)
    return n_comp == 1


def neighbour_graph(
    positions: ArrayLike,
    p0_db: ArrayLike,
    obstacles: ObstacleField,
    signal: SignalModel,
    p_link_db: float,
) -> nx.Graph:
    """The true neighbour graph: nodes ``0..N-1``, an edge (with ``distance_m``) per
    :func:`neighbour_pairs` pair."""
    import networkx as nx  # imported here: the run itself does not need it

    pos = np.asarray(positions, dtype=float)
    pairs = neighbour_pairs(pos, p0_db, obstacles, signal, p_link_db)
    g = nx.Graph()
    g.add_nodes_from(range(len(pos)))
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1) if len(pairs) else []
    g.add_edges_from(
        (int(a), int(b), {"distance_m": float(x)}) for (a, b), x in zip(pairs, d, strict=True)
    )
    return g
