"""Aimed moving spheres of the dynamic scenarios (model §9), placed after deployment.

A random deployment per seed means a sphere given by absolute coordinates almost never
cuts a link. An aimed sphere is placed once the fleet stands, from the deployed
positions and the scenario's own random stream, so that its event holds by construction:

``root_link``: the centre crosses the midpoint of a true link root - child (a G0
neighbour of the root: hop 1, a child of the root in the first tree) at ``cross_at_s``,
moving perpendicular to the link at ``speed_m_s`` along a path of ``travel_m`` centred on
the link, at rest before and after. The root never moves. The child is chosen among
the links the agents measure for sure (``SURE_LINK_DB`` above P_thres), with the most
*exclusive* descendants (UUVs whose every shortest path to the root passes through it:
its descendants in any BFS tree, so it stands until they arrive), the shorter first.
At t = 0 the sphere blocks no G0 link and holds no UUV.

``hide``: UUV ``uuv`` (placed last by the walk, so that G0 of the others is connected
without it) is moved to a point H behind the sphere, seen from an anchor UUV A: A, the
centre C and H on one line, ``|AC| = |CH| = radius + HIDE_GAP_M``. H is accepted only
if every UUV within hearing range of H (the channel's detection floor at nominal P0)
has its line of sight to H blocked at t = 0, and the line A - H is clear of the static
obstacles (so A and H are linked once the sphere has gone). At ``reveal_at_s`` the
sphere moves ``travel_m`` sideways at ``speed_m_s``, then rests.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uuvnet.core.config import HIDE_GAP_M, MovingSphereSpec, Scenario
from uuvnet.physics.obstacles import ObstacleField, SphereSet
from uuvnet.physics.signal import SignalModel, thresholds
from uuvnet.sim.deployment import DeploymentError, neighbour_pairs

__all__ = ["TRIES", "aimed_spheres", "exclusive_descendants", "segment_sphere_distance"]

#: random directions tried per anchor (root_link: per child) before the next one
TRIES = 64
#: a link the agents measure for sure: noise-free power this far above P_thres (the
#: mean of the neighbour samples has a standard deviation near 0.2 dB; a link at the
#: edge of the range, 10 m, is missed by the agents' discovery in some seeds)
SURE_LINK_DB = 0.5
#: directions tried around the root, the preferred anchor of a hidden UUV
ROOT_TRIES = 1024


def segment_sphere_distance(
    a: NDArray[np.float64], b: NDArray[np.float64], c: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance from each point ``c`` (K, 3) to the segment a[k]-b[k] (K, 3)."""
    ab = b - a
    L2 = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(np.einsum("ij,ij->i", c - a, ab) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - c, axis=1)


def _perpendicular(e: NDArray[np.float64], rng: np.random.Generator) -> NDArray[np.float64]:
    """A uniformly random unit vector perpendicular to the unit vector ``e``."""
    while True:
        v = rng.normal(size=3)
        v -= v.dot(e) * e
        n = np.linalg.norm(v)
        if n > 1e-9:
            return v / n


def _unit(rng: np.random.Generator) -> NDArray[np.float64]:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


def _blocks_any(pos: NDArray, pairs: NDArray, c: NDArray, r: float) -> bool:
    """Does a sphere (c, r) cut any of the links ``pairs``?"""
    if not len(pairs):
        return False
    cc = np.broadcast_to(c, (len(pairs), 3))
    return bool((segment_sphere_distance(pos[pairs[:, 0]], pos[pairs[:, 1]], cc) <= r).any())


def exclusive_descendants(n: int, pairs: NDArray[np.intp], root: int) -> dict[int, set[int]]:
    """For each G0 neighbour c of ``root``: the UUVs whose every shortest path to the root
    passes through c. In any BFS tree (Algorithm 1, whatever its tie-breaks) they are
    c's descendants, so c stands until they have arrived."""
    adj: list[list[int]] = [[] for _ in range(n)]
    for a, b in pairs.tolist():
        adj[a].append(b)
        adj[b].append(a)
    hops = {root: 0}
    order = [root]
    for u in order:  # breadth first: ``order`` grows while it is read
        for v in adj[u]:
            if v not in hops:
                hops[v] = hops[u] + 1
                order.append(v)
    gate: dict[int, frozenset[int]] = {c: frozenset([c]) for c in adj[root]}
    for v in order:
        if hops[v] >= 2:
            gate[v] = frozenset().union(*(gate[u] for u in adj[v] if hops.get(u) == hops[v] - 1))
    out: dict[int, set[int]] = {c: set() for c in adj[root]}
    for v, g in gate.items():
        if len(g) == 1 and v not in out:
            out[next(iter(g))].add(v)
    return out


def _sweeps_any(pos: NDArray, c0: NDArray, c1: NDArray, keep: float) -> bool:
    """Does a sphere moving from c0 to c1 come within ``keep`` of a UUV at ``pos``?"""
    n = len(pos)
    d = segment_sphere_distance(np.repeat(c0[None], n, 0), np.repeat(c1[None], n, 0), pos)
    return bool((d <= keep).any())


def aimed_spheres(
    scenario: Scenario,
    positions: NDArray[np.float64],
    obstacles: ObstacleField,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], list[SphereSet]]:
    """``(positions, spheres)``: the deployed positions (the hidden UUV moved behind its
    sphere) and one :class:`SphereSet` per aimed sphere of ``scenario.obstacles``.
    ``obstacles`` are those the fleet was deployed among. :class:`DeploymentError` when
    no placement satisfies the rules (the message says what to change)."""
    specs = [m for m in scenario.obstacles.moving_spheres if m.aim != "none"]
    pos = np.array(positions, dtype=float)
    if not specs:
        return pos, []
    signal = SignalModel(scenario.signal)
    th = thresholds(signal, scenario.fleet)
    p0 = float(scenario.signal.p0_db)
    out: list[SphereSet] = []
    for spec in sorted(specs, key=lambda m: m.aim != "hide"):  # hide first: it moves a UUV
        field = ObstacleField([*obstacles.parts, *out])
        if spec.aim == "hide":
            pos, sphere = _hide(scenario, spec, pos, field, signal, th.p_thres_db, p0, rng)
        else:
            sphere = _cut_root_link(scenario, spec, pos, field, signal, th.p_thres_db, p0, rng)
        out.append(sphere)
    return pos, out


def _cut_root_link(scenario, spec: MovingSphereSpec, pos, field, signal, p_thres, p0, rng):
    root = scenario.fleet.root_id
    n = len(pos)
    pairs = neighbour_pairs(pos, np.full(n, p0), field, signal, p_thres)
    below = exclusive_descendants(n, pairs, root)
    length = np.linalg.norm(pos - pos[root], axis=1)
    sure = float(signal.range_for_power(p_thres + SURE_LINK_DB, p0))
    nbrs = sorted(below, key=lambda u: (length[u] > sure, -len(below[u]), length[u], u))
    r, margin = spec.radius_m, scenario.motion.avoidance_margin_m
    keep = r + margin + scenario.fleet.obstacle_clearance_m
    half = spec.path_m / 2.0
    start = max(0.0, spec.cross_at_s - half / spec.speed_m_s)
    stop = spec.cross_at_s + half / spec.speed_m_s
    for child in nbrs:
        a, b = pos[root], pos[child]
        d = float(np.linalg.norm(b - a))
        if d / 2.0 <= r + margin:  # the sphere would touch the two ends
            continue
        mid, e = (a + b) / 2.0, (b - a) / d
        for _ in range(TRIES):
            v = _perpendicular(e, rng)
            c0 = mid - v * spec.speed_m_s * (spec.cross_at_s - start)
            c1 = mid + v * spec.speed_m_s * (stop - spec.cross_at_s)
            if _sweeps_any(pos, c0, c1, keep) or _blocks_any(pos, pairs, c0, r):
                continue
            return SphereSet(
                [c0], [r], velocities=[v * spec.speed_m_s], start_s=[start], stop_s=[stop]
            )
    raise DeploymentError(
        f"scenario {scenario.name!r}: obstacles.moving_spheres aim = 'root_link': no link of "
        f"root {root} can be crossed by a sphere of radius {r:g} m without touching its ends "
        f"or cutting a link at t = 0 ({len(nbrs)} links tried). To fix: lower radius_m or "
        "travel_m."
    )


def _hide(scenario, spec: MovingSphereSpec, pos, field, signal, p_thres, p0, rng):
    h = int(spec.uuv)
    n = len(pos)
    fleet = scenario.fleet
    r, margin, clear = spec.radius_m, scenario.motion.avoidance_margin_m, fleet.obstacle_clearance_m
    others = np.array([u for u in range(n) if u != h])
    pairs = neighbour_pairs(pos[others], np.full(len(others), p0), field, signal, p_thres)
    floor = p_thres - scenario.channel.comm_margin_db
    hear = float(signal.range_for_power(floor, p0))
    size = np.asarray(scenario.workspace.size_m, dtype=float)
    spacing = fleet.walk_spacing * float(fleet.r_s_m)
    step = r + HIDE_GAP_M
    L = spec.path_m
    po = pos[others]
    root = fleet.root_id  # the root never moves: the best anchor, tried first
    order = [root, *rng.permutation(others[others != root]).tolist()]
    for anchor in order:
        a = pos[anchor]
        for _ in range(ROOT_TRIES if anchor == root else TRIES):
            u = _unit(rng)
            c, hpt = a + u * step, a + 2.0 * u * step
            if not np.all((hpt >= 0) & (hpt <= size)):
                continue
            if (
                field.contains(hpt[None], margin=clear)[0]
                or field.segment_blocked(a[None], hpt[None])[0]
            ):
                continue
            dist = np.linalg.norm(po - hpt, axis=1)
            if (dist < spacing).any():
                continue
            if (np.linalg.norm(po - c, axis=1) <= r + margin + clear).any():
                continue
            if _blocks_any(po, pairs, c, r):
                continue
            w = _perpendicular(u, rng)
            c_end = c + w * L
            if _sweeps_any(po, c, c_end, r + margin + clear):
                continue
            if segment_sphere_distance(a[None], hpt[None], c_end[None])[0] <= r:
                continue
            near = np.flatnonzero(dist <= hear)
            hider = SphereSet([c], [r])
            if len(near):
                blk = np.asarray(
                    field.segment_blocked(po[near], np.repeat(hpt[None], len(near), 0))
                )
                blk |= np.asarray(
                    hider.segment_blocked(po[near], np.repeat(hpt[None], len(near), 0))
                )
                if not blk.all():
                    continue
            out = pos.copy()
            out[h] = hpt
            sphere = SphereSet(
                [c],
                [r],
                velocities=[w * spec.speed_m_s],
                start_s=[spec.reveal_at_s],
                stop_s=[spec.reveal_at_s + L / spec.speed_m_s],
            )
            return out, sphere
    raise DeploymentError(
        f"scenario {scenario.name!r}: obstacles.moving_spheres aim = 'hide': no place for UUV "
        f"{h} behind a sphere of radius {r:g} m unheard by every UUV ({len(others)} anchors x "
        f"{TRIES} directions). To fix: change radius_m."
    )
