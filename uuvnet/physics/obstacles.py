"""Obstacles: line-of-sight tests, containment, distances and push-out (model §1, 2, 4).

Every obstacle is a closed solid. A segment is *blocked* when it meets the solid (it
crosses the surface, or lies inside it); a point is *contained* when it is inside the
solid grown by ``margin``; signed distances are > 0 outside. All queries take (M, 3)
arrays and are vectorised over M.

* :class:`SphereSet` — analytic spheres (the paper's obstacles, and moving spheres),
  with a :class:`scipy.spatial.cKDTree` over the centres to cull candidate spheres.
* :class:`MeshObstacle` — any triangle mesh (trimesh; Embree ray casts when ``embreex``
  imports).
* :class:`ObstacleField` — several obstacles behaving as one (logical or / minimum).
* :func:`build_obstacles` — the field of a scenario's ``[obstacles]`` section.
"""

from __future__ import annotations

import itertools
import os
from abc import ABC, abstractmethod
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from uuvnet.core.files import file_problem

if TYPE_CHECKING:
    import trimesh

    from uuvnet.core.config import Scenario

__all__ = [
    "MeshObstacle",
    "Obstacle",
    "ObstacleField",
    "SphereSet",
    "build_obstacles",
    "load_mesh",
    "mesh_file_problem",
    "mesh_suffixes",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# Relative + absolute slack added when pushing a point out, so that rounding never leaves
# it a hair inside the margin it was pushed to.
_PUSH_REL = 1e-9
_PUSH_ABS = 1e-9


def _points(p: ArrayLike) -> FloatArray:
    arr = np.asarray(p, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"expected points of shape (M, 3), got {np.shape(p)}")
    return arr


def _segments(a: ArrayLike, b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    a_, b_ = _points(a), _points(b)
    if a_.shape != b_.shape:
        raise ValueError(f"segment ends differ in shape: {a_.shape} vs {b_.shape}")
    return a_, b_


class Obstacle(ABC):
    """A static or moving solid obstacle (architecture contract)."""

    moving: bool = False

    @abstractmethod
    def segment_blocked(self, a: ArrayLike, b: ArrayLike) -> BoolArray:
        """(M,) True where the segment a[i]-b[i] meets the solid (line of sight cut)."""

    @abstractmethod
    def contains(self, p: ArrayLike, margin: float = 0.0) -> BoolArray:
        """(M,) True where a point is inside the solid grown by ``margin``."""

    @abstractmethod
    def signed_distance(self, p: ArrayLike) -> FloatArray:
        """(M,) distance to the surface, > 0 outside, < 0 inside."""

    @abstractmethod
    def push_out(self, p: ArrayLike, margin: float) -> tuple[FloatArray, BoolArray]:
        """Move points closer than ``margin`` to the solid out to ``margin``.

        Returns ``(p_new (M, 3), touched (M,))``; ``touched`` marks the points that were
        within ``margin`` (and so were moved).
        """

    def advance(self, t_s: float) -> None:  # noqa: B027 - static obstacles do nothing
        """Update moving geometry to absolute time ``t_s`` (static: nothing to do)."""

    @abstractmethod
    def bounds(self) -> tuple[FloatArray, FloatArray]:
        """Axis-aligned bounds ``(lo (3,), hi (3,))`` of the solid."""


class SphereSet(Obstacle):
    """Analytic solid spheres, optionally moving at constant velocities.

    ``centers`` (S, 3) are the centres at time 0, ``radii`` (S,), ``velocities`` (S, 3)
    in m/s or None. After :meth:`advance` the attribute ``centers`` holds the centres at
    that time. ``moving`` is True when some velocity is non-zero.
    """

    #: below this many (query, sphere) pairs, test all pairs instead of querying the tree
    brute_force_pairs: int = 512  # measured: the tree wins above ~512 pairs (docs/findings.md)
    #: segments / points handled per tree query batch
    chunk: int = 4096
    #: vectorised radial push-out rounds before the exact ray sweep fallback
    push_iterations: int = 6

    def __init__(
        self,
        centers: ArrayLike,
        radii: ArrayLike,
        velocities: ArrayLike | None = None,
        start_s: ArrayLike | None = None,
        stop_s: ArrayLike | None = None,
    ) -> None:
        """``start_s``/``stop_s`` (S,): each sphere moves only between these times (default
        0 and forever), at rest at ``centers + velocities * (stop - start)`` after."""
        c = np.asarray(centers, dtype=float).reshape(-1, 3)
        r = np.asarray(radii, dtype=float).reshape(-1)
        if len(c) != len(r):
            raise ValueError(f"{len(c)} centres but {len(r)} radii")
        if np.any(~np.isfinite(r)) or np.any(r <= 0):
            raise ValueError("sphere radii must be finite and > 0")
        self.centers0: FloatArray = c.copy()
        self.radii: FloatArray = r.copy()
        if velocities is None:
            self.velocities: FloatArray | None = None
        else:
            v = np.asarray(velocities, dtype=float).reshape(-1, 3)
            if len(v) != len(c):
                raise ValueError(f"{len(c)} centres but {len(v)} velocities")
            self.velocities = v.copy()
        self.start_s = np.broadcast_to(
            np.asarray(0.0 if start_s is None else start_s, float), r.shape
        ).copy()
        self.stop_s = np.broadcast_to(
            np.asarray(np.inf if stop_s is None else stop_s, float), r.shape
        ).copy()
        if np.any(self.stop_s < self.start_s):
            raise ValueError("a moving sphere must stop after it starts")
        self.moving = bool(self.velocities is not None and np.any(self.velocities != 0.0))
        self.t_s = 0.0
        self.centers: FloatArray = self.centers0.copy()
        self._rmax = float(r.max()) if len(r) else 0.0
        self._rebuild()

    def __len__(self) -> int:
        return len(self.radii)

    def _rebuild(self) -> None:
        self._tree = cKDTree(self.centers) if len(self.centers) else None

    def advance(self, t_s: float) -> None:
        """Move the spheres to their positions at absolute time ``t_s``."""
        if not self.moving or t_s == self.t_s:
            return
        assert self.velocities is not None
        self.t_s = float(t_s)
        self.centers = self.centers_at(self.t_s)
        self._rebuild()

    def centers_at(self, t_s: float) -> FloatArray:
        """The centres at absolute time ``t_s`` (each moves between its start and stop)."""
        if self.velocities is None:
            return self.centers0.copy()
        run = np.clip(float(t_s), self.start_s, self.stop_s) - self.start_s
        return self.centers0 + self.velocities * run[:, None]

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        if not len(self.radii):
            return np.full(3, np.inf), np.full(3, -np.inf)
        r = self.radii[:, None]
        return (self.centers - r).min(axis=0), (self.centers + r).max(axis=0)

    # -- candidate pairs ---------------------------------------------------------------

    def _pairs(self, q: FloatArray, reach: FloatArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """Index pairs (query, sphere) with |q - c| <= reach, from the KD-tree."""
        m = len(q)
        assert self._tree is not None
        lists = self._tree.query_ball_point(q, reach)
        counts = np.fromiter(map(len, lists), dtype=np.intp, count=m)
        qi = np.repeat(np.arange(m, dtype=np.intp), counts)
        si = np.fromiter(
            itertools.chain.from_iterable(lists), dtype=np.intp, count=int(counts.sum())
        )
        return qi, si

    # -- queries -----------------------------------------------------------------------

    def _brute(self, m: int) -> bool:
        return self._tree is None or m * len(self.radii) <= self.brute_force_pairs

    def segment_blocked(self, a: ArrayLike, b: ArrayLike) -> BoolArray:
        """True where min distance from a sphere centre to the segment is < its radius."""
        a_, b_ = _segments(a, b)
        out = np.zeros(len(a_), dtype=bool)
        if not len(self.radii) or not len(a_):
            return out
        r2 = self.radii**2
        for lo in range(0, len(a_), self.chunk):
            sa, sb = a_[lo : lo + self.chunk], b_[lo : lo + self.chunk]
            d = sb - sa
            dd = np.einsum("ij,ij->i", d, d)
            inv = 1.0 / np.where(dd > 0, dd, 1.0)
            if self._brute(len(sa)):  # all (segment, sphere) pairs by broadcasting
                ac = self.centers[None, :, :] - sa[:, None, :]
                t = np.clip(np.einsum("msk,mk->ms", ac, d) * inv[:, None], 0.0, 1.0)
                diff = ac - t[..., None] * d[:, None, :]
                hit = np.einsum("msk,msk->ms", diff, diff) < r2[None, :]
                out[lo : lo + len(sa)] = hit.any(axis=1)
                continue
            qi, si = self._pairs(sa + 0.5 * d, 0.5 * np.sqrt(dd) + self._rmax)
            if not len(qi):
                continue
            ac = self.centers[si] - sa[qi]
            dq = d[qi]
            t = np.clip(np.einsum("ij,ij->i", ac, dq) * inv[qi], 0.0, 1.0)
            diff = ac - t[:, None] * dq
            hit = np.einsum("ij,ij->i", diff, diff) < r2[si]
            out[lo + qi[hit]] = True
        return out

    def _nearest(self, p: FloatArray) -> tuple[FloatArray, NDArray[np.intp]]:
        """Signed distance to the nearest sphere surface and that sphere's index."""
        m = len(p)
        sd = np.full(m, np.inf)
        idx = np.full(m, -1, dtype=np.intp)
        if not len(self.radii) or not m:
            return sd, idx
        for lo in range(0, m, self.chunk):
            q = p[lo : lo + self.chunk]
            if self._brute(len(q)):
                v = q[:, None, :] - self.centers[None, :, :]
                dist = np.sqrt(np.einsum("msk,msk->ms", v, v)) - self.radii[None, :]
                j = np.argmin(dist, axis=1)
                sd[lo : lo + len(q)] = dist[np.arange(len(q)), j]
                idx[lo : lo + len(q)] = j
                continue
            assert self._tree is not None
            d1, i1 = self._tree.query(q, k=1)
            # any sphere nearer (in surface distance) than sphere i1 has its centre
            # within d1 - r[i1] + rmax of q
            reach = d1 - self.radii[i1] + self._rmax
            qi, si = self._pairs(q, reach * (1 + 1e-12) + 1e-12)
            dist = np.linalg.norm(q[qi] - self.centers[si], axis=1) - self.radii[si]
            # sort by (query, distance) and keep the first of each query
            order = np.lexsort((dist, qi))
            qi, si, dist = qi[order], si[order], dist[order]
            first = np.ones(len(qi), dtype=bool)
            first[1:] = qi[1:] != qi[:-1]
            sd[lo + qi[first]] = dist[first]
            idx[lo + qi[first]] = si[first]
        return sd, idx

    def signed_distance(self, p: ArrayLike) -> FloatArray:

        return self._nearest(_points(p))[0]

    def contains(self, p: ArrayLike, margin: float = 0.0) -> BoolArray:
        q = _points(p)
        out = np.zeros(len(q), dtype=bool)
        if not len(self.radii) or not len(q):
            return out
        grown2 = (self.radii + margin) ** 2
        for lo in range(0, len(q), self.chunk):
            c = q[lo : lo + self.chunk]
            if self._brute(len(c)):
                v = c[:, None, :] - self.centers[None, :, :]
                out[lo : lo + len(c)] = (np.einsum("msk,msk->ms", v, v) < grown2).any(axis=1)
                continue
            qi, si = self._pairs(c, np.full(len(c), self._rmax + margin))
            v = c[qi] - self.centers[si]
            hit = np.einsum("ij,ij->i", v, v) < grown2[si]
            out[lo + qi[hit]] = True
        return out

    def push_out(self, p: ArrayLike, margin: float) -> tuple[FloatArray, BoolArray]:
        """Move each point within ``margin`` of a sphere radially out to ``r + margin``.

        Overlapping spheres: the push is repeated against the deepest sphere a few times,
        then any point still inside is moved along the ray from that sphere's centre to
        the first spot outside every (grown) sphere, so every point ends outside.
        """

        q = _points(p).copy()
        sd, idx = self._nearest(q)
        touched = sd < margin
        active = np.flatnonzero(touched)
        for _ in range(self.push_iterations):
            if not len(active):
                break
            q[active] = self._radial(q[active], idx[active], margin)
            sd_a, idx_a = self._nearest(q[active])
            idx[active] = idx_a
            active = active[sd_a < margin]
        for i in active:
            q[i] = self._sweep_out(q[i], int(idx[i]), margin)
        return q, touched

    def _radial(self, q: FloatArray, j: NDArray[np.intp], margin: float) -> FloatArray:
        c = self.centers[j]
        v = q - c
        n = np.linalg.norm(v, axis=1)
        # a point exactly at a centre leaves along +z (down)
        unit = np.where(n[:, None] > 0, v / np.where(n > 0, n, 1.0)[:, None], [0.0, 0.0, 1.0])
        target = (self.radii[j] + margin) * (1 + _PUSH_REL) + _PUSH_ABS
        return c + unit * target[:, None]

    def _sweep_out(self, q: FloatArray, j: int, margin: float) -> FloatArray:
        """First point along the ray centre_j -> q (beyond q) outside all grown spheres."""
        c0 = self.centers[j]
        v = q - c0
        n = float(np.linalg.norm(v))
        u = v / n if n > 0 else np.array([0.0, 0.0, 1.0])
        w = c0 - self.centers
        big_r = self.radii + margin
        uw = w @ u
        disc = uw**2 - np.einsum("ij,ij->i", w, w) + big_r**2
        ok = disc > 0
        root = np.sqrt(disc[ok])
        lo_s, hi_s = -uw[ok] - root, -uw[ok] + root
        order = np.argsort(lo_s)
        s = n
        for a_s, b_s in zip(lo_s[order], hi_s[order], strict=True):
            if a_s > s:
                break
            s = max(s, b_s)
        s = s * (1 + _PUSH_REL) + _PUSH_ABS
        return c0 + u * s


class MeshObstacle(Obstacle):
    """A triangle-mesh obstacle (trimesh).

    Segments are tested with one ray each (``mesh.ray``, Embree when available): a hit
    counts when it lies within the segment's length; a segment with no surface hit is
    blocked only if it lies inside a watertight mesh. For a mesh that is not watertight
    (an open sheet, e.g. a seabed) there is no inside: distances are unsigned and
    ``contains`` means "within margin of the surface".

    Near-surface queries (``contains`` with a margin, ``push_out``) use a KD-tree over
    the triangles' centroids (of a copy whose long edges are split, so that the culling
    radius stays small) and exact point-triangle distances for the candidates only.
    """

    push_iterations: int = 4

    def __init__(self, mesh: trimesh.Trimesh) -> None:
        import trimesh  # imported on use: only mesh scenarios need it

        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("MeshObstacle needs a non-empty trimesh.Trimesh")
        self.mesh = mesh
        self.watertight = bool(mesh.is_watertight)
        self._lo, self._hi = (np.asarray(x, dtype=float) for x in mesh.bounds)
        self._eps = 1e-7 * max(float(mesh.scale), 1.0)
        self._near: tuple[FloatArray, FloatArray, cKDTree, float] | None = None

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        return self._lo.copy(), self._hi.copy()

    def _in_box(self, p: FloatArray, pad: float = 0.0) -> BoolArray:
        return np.all((p >= self._lo - pad) & (p <= self._hi + pad), axis=1)

    def _inside(self, p: FloatArray) -> BoolArray:
        out = np.zeros(len(p), dtype=bool)
        if not self.watertight or not len(p):
            return out
        box = np.flatnonzero(self._in_box(p))
        if len(box):
            out[box] = self.mesh.contains(p[box])
        return out

    def segment_blocked(self, a: ArrayLike, b: ArrayLike) -> BoolArray:
        a_, b_ = _segments(a, b)
        out = np.zeros(len(a_), dtype=bool)
        if not len(a_):
            return out
        d = b_ - a_
        length = np.linalg.norm(d, axis=1)
        # cull segments whose bounding box misses the mesh's
        lo = np.minimum(a_, b_)
        hi = np.maximum(a_, b_)
        near = np.all((hi >= self._lo) & (lo <= self._hi), axis=1)
        cast = np.flatnonzero(near & (length > 0))
        if len(cast):
            locs, ray, _ = self.mesh.ray.intersects_location(
                a_[cast], d[cast] / length[cast, None], multiple_hits=False
            )
            if len(ray):
                dist = np.linalg.norm(locs - a_[cast[ray]], axis=1)
                out[cast[ray[dist <= length[cast[ray]]]]] = True
        if self.watertight:
            rest = np.flatnonzero(near & ~out)
            if len(rest):
                out[rest] = self._inside(a_[rest])
        return out

    def _near_index(self) -> tuple[FloatArray, FloatArray, cKDTree, float]:
        """(triangles (F, 3, 3), normals (F, 3), centroid tree, max centroid radius)."""
        import trimesh  # imported on use: only mesh scenarios need it

        if self._near is None:
            v, f = np.asarray(self.mesh.vertices), np.asarray(self.mesh.faces)
            edges = np.linalg.norm(v[f] - v[np.roll(f, 1, axis=1)], axis=2)
            max_edge = max(4.0 * float(np.median(edges)), float(self.mesh.scale) / 100.0)
            if edges.max() > max_edge:
                v, f = trimesh.remesh.subdivide_to_size(v, f, max_edge=max_edge, max_iter=16)
            tris = v[f]
            normals = np.asarray(trimesh.triangles.normals(tris)[0], dtype=float)
            if len(normals) != len(tris):  # degenerate faces: fall back per face
                normals = np.asarray(self.mesh.face_normals, dtype=float)
                tris = np.asarray(self.mesh.triangles)
            centroid = tris.mean(axis=1)
            rad = float(np.linalg.norm(tris - centroid[:, None], axis=2).max())
            self._near = (tris, normals, cKDTree(centroid), rad)
        return self._near

    def _near_surface(
        self, p: FloatArray, reach: float
    ) -> tuple[FloatArray, FloatArray, FloatArray, BoolArray]:
        """Closest surface point, distance and face normal for points within ``reach``.

        Returns ``(closest (M, 3), dist (M,), normal (M, 3), found (M,))``; where
        ``found`` is False the surface is farther than ``reach`` and the rest is unset.
        """
        import trimesh  # imported on use: only mesh scenarios need it

        m = len(p)
        closest = np.zeros((m, 3))
        dist = np.full(m, np.inf)
        normal = np.zeros((m, 3))
        if not m:
            return closest, dist, normal, np.zeros(0, dtype=bool)
        tris, normals, tree, rad = self._near_index()
        d1, _ = tree.query(p, k=1)
        cand = np.flatnonzero(d1 <= reach + rad)
        if len(cand):
            lists = tree.query_ball_point(p[cand], reach + rad)
            counts = np.fromiter(map(len, lists), dtype=np.intp, count=len(cand))
            pi = np.repeat(cand, counts)
            ti = np.fromiter(
                itertools.chain.from_iterable(lists), dtype=np.intp, count=counts.sum()
            )
            cp = trimesh.triangles.closest_point(tris[ti], p[pi])
            dd = np.linalg.norm(cp - p[pi], axis=1)
            order = np.lexsort((dd, pi))
            pi, ti, cp, dd = pi[order], ti[order], cp[order], dd[order]
            first = np.ones(len(pi), dtype=bool)
            first[1:] = pi[1:] != pi[:-1]
            pf = pi[first]
            closest[pf], dist[pf], normal[pf] = cp[first], dd[first], normals[ti[first]]
        return closest, dist, normal, dist <= reach

    def signed_distance(self, p: ArrayLike) -> FloatArray:
        import trimesh  # imported on use: only mesh scenarios need it

        q = _points(p)
        if not len(q):
            return np.zeros(0)
        if not self.watertight:
            return np.asarray(trimesh.proximity.closest_point(self.mesh, q)[1], dtype=float)
        # trimesh's convention is positive INSIDE; ours is positive outside
        return -np.asarray(trimesh.proximity.signed_distance(self.mesh, q), dtype=float)

    def contains(self, p: ArrayLike, margin: float = 0.0) -> BoolArray:
        q = _points(p)
        out = self._inside(q)
        if margin > 0 and len(q):
            cand = np.flatnonzero(~out & self._in_box(q, margin))
            if len(cand):
                _, dist, _, found = self._near_surface(q[cand], margin)
                out[cand] = found & (dist < margin)
        return out

    def push_out(self, p: ArrayLike, margin: float) -> tuple[FloatArray, BoolArray]:
        """Move points within ``margin`` (or inside) to ``margin`` outside the surface.

        The point moves along the line through its closest surface point (the outward
        normal there; the face normal when it sits on the surface), repeated a few times
        for points that land near another part of the mesh.
        """
        import trimesh  # imported on use: only mesh scenarios need it

        q = _points(p).copy()
        touched = np.zeros(len(q), dtype=bool)
        target = margin + self._eps + _PUSH_REL * margin
        active = np.flatnonzero(self._in_box(q, target))
        for _ in range(self.push_iterations):
            if not len(active):
                break
            pa = q[active]
            inside = self._inside(pa)
            closest, dist, normal, found = self._near_surface(pa, target)
            deep = np.flatnonzero(inside & ~found)
            if len(deep):  # far inside: exact closest point over the whole mesh
                cp, dd, _ = trimesh.proximity.closest_point(self.mesh, pa[deep])
                closest[deep], dist[deep] = cp, dd
                normal[deep] = (np.asarray(cp) - pa[deep]) / np.asarray(dd)[:, None]
            viol = inside | (found & (dist < margin))
            if not viol.any():
                break
            active, pa, closest, dist, normal, inside = (
                x[viol] for x in (active, pa, closest, dist, normal, inside)
            )
            touched[active] = True
            sign = np.where(inside, -1.0, 1.0)[:, None]
            unit = np.where(
                (dist > self._eps)[:, None],
                sign * (pa - closest) / np.where(dist > 0, dist, 1.0)[:, None],
                normal,
            )
            q[active] = closest + unit * target
        return q, touched


class ObstacleField(Obstacle):
    """Several obstacles as one: blocked/contains are ORs, distances the minimum."""

    push_rounds: int = 6

    def __init__(self, parts: list[Obstacle]) -> None:
        self.parts: list[Obstacle] = list(parts)

    @property
    def moving(self) -> bool:
        return any(part.moving for part in self.parts)

    def segment_blocked(self, a: ArrayLike, b: ArrayLike) -> BoolArray:
        a_, b_ = _segments(a, b)
        out = np.zeros(len(a_), dtype=bool)
        for part in self.parts:
            todo = np.flatnonzero(~out)
            if not len(todo):
                break
            out[todo] = part.segment_blocked(a_[todo], b_[todo])
        return out

    def contains(self, p: ArrayLike, margin: float = 0.0) -> BoolArray:
        q = _points(p)
        out = np.zeros(len(q), dtype=bool)
        for part in self.parts:
            todo = np.flatnonzero(~out)
            if not len(todo):
                break
            out[todo] = part.contains(q[todo], margin)
        return out

    def signed_distance(self, p: ArrayLike) -> FloatArray:

        q = _points(p)
        out = np.full(len(q), np.inf)
        for part in self.parts:
            out = np.minimum(out, part.signed_distance(q))
        return out

    def push_out(self, p: ArrayLike, margin: float) -> tuple[FloatArray, BoolArray]:
        """Push out of each part in turn, a few rounds until no part moves a point."""

        q = _points(p).copy()
        touched = np.zeros(len(q), dtype=bool)
        for _ in range(self.push_rounds):
            moved = False
            for part in self.parts:
                q, t = part.push_out(q, margin)
                if t.any():
                    moved = True
                    touched |= t
            if not moved or len(self.parts) <= 1:
                break
        return q, touched

    def advance(self, t_s: float) -> None:
        for part in self.parts:
            part.advance(t_s)

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for part in self.parts:
            plo, phi = part.bounds()
            lo, hi = np.minimum(lo, plo), np.maximum(hi, phi)
        return lo, hi

    def _sphere_sets(self) -> list[SphereSet]:
        out: list[SphereSet] = []
        for part in self.parts:
            if isinstance(part, SphereSet):
                out.append(part)
            elif isinstance(part, ObstacleField):
                out.extend(part._sphere_sets())
        return out

    @staticmethod
    def _stack(sets: list[SphereSet]) -> tuple[FloatArray, FloatArray]:
        if not sets:
            return np.zeros((0, 3)), np.zeros(0)
        return np.vstack([s.centers for s in sets]), np.concatenate([s.radii for s in sets])

    def spheres(self) -> tuple[FloatArray, FloatArray]:
        """``(centers (K, 3), radii (K,))`` of every static sphere."""
        return self._stack([s for s in self._sphere_sets() if not s.moving])

    def moving_spheres(self) -> tuple[FloatArray, FloatArray]:
        """``(centers (K, 3), radii (K,))`` of every moving sphere, at the current time."""
        return self._stack([s for s in self._sphere_sets() if s.moving])

    def meshes(self) -> list[tuple[FloatArray, NDArray[np.int64]]]:
        """``[(vertices (V, 3), faces (F, 3))]`` of every mesh obstacle."""
        out: list[tuple[FloatArray, NDArray[np.int64]]] = []
        for part in self.parts:
            if isinstance(part, MeshObstacle):
                out.append((np.asarray(part.mesh.vertices), np.asarray(part.mesh.faces)))
            elif isinstance(part, ObstacleField):
                out.extend(part.meshes())
        return out


def mesh_suffixes() -> tuple[str, ...]:
    """The file suffixes of the mesh formats trimesh reads (no archives, no point clouds)."""
    from trimesh.exchange.load import mesh_formats

    return tuple(sorted(f".{f}" for f in mesh_formats() if f not in ("xyz", "stl_ascii")))


def mesh_file_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` is not a mesh file to read (the wrong suffix, not a regular file, a
    system file), or None; checked before the file is opened."""
    return file_problem(path, mesh_suffixes(), "a mesh file")


def load_mesh(
    path: str | os.PathLike[str], scale: float = 1.0, translate_m: ArrayLike = (0.0, 0.0, 0.0)
) -> trimesh.Trimesh:
    """Load a mesh file with trimesh, scale it, then translate it.

    Raises ValueError naming the path when the file is missing, unreadable or empty.
    """
    import trimesh  # imported on use: only mesh scenarios need it

    path = Path(path)
    why = mesh_file_problem(path)
    if why is not None:
        raise ValueError(f"mesh file {path}: {why}")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many kinds for bad files
        # the reader's words may quote the file: name the file and the kind of failure only
        raise ValueError(
            f"cannot read mesh file {path} as {path.suffix.lstrip('.').upper()} "
            f"({type(exc).__name__})"
        ) from exc
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"mesh file {path} holds no triangles")
    if not np.isfinite(mesh.vertices).all():
        raise ValueError(f"mesh file {path} has vertices that are not finite numbers")
    mesh.apply_scale(float(scale))
    mesh.apply_translation(np.asarray(translate_m, dtype=float))
    return mesh


def build_obstacles(
    scenario: Scenario, rng: np.random.Generator, base_dir: str | os.PathLike[str] | None
) -> ObstacleField:
    """The obstacle field of ``scenario.obstacles`` (model §1).

    Random static spheres first (centres uniform in the workspace box, drawn before
    the radii, radius uniform in [radius_min_m, radius_max_m]), then each mesh (path
    relative to ``base_dir``, the current directory when None; scale, then translate),
    then the moving spheres as one :class:`SphereSet`.
    """
    oc = scenario.obstacles
    size = np.asarray(scenario.workspace.size_m, dtype=float)
    parts: list[Obstacle] = []
    centers = rng.uniform(0.0, 1.0, size=(oc.n_spheres, 3)) * size
    radii = rng.uniform(oc.radius_min_m, oc.radius_max_m, size=oc.n_spheres)
    if oc.n_spheres:
        parts.append(SphereSet(centers, radii))
    base = Path(base_dir) if base_dir is not None else Path.cwd()
    for spec in oc.meshes:
        parts.append(MeshObstacle(load_mesh(base / spec.path, spec.scale, spec.translate_m)))
    ms = [m for m in oc.moving_spheres if m.aim == "none"]  # aimed: after deployment
    if ms:
        parts.append(
            SphereSet(
                [m.center_m for m in ms],
                [m.radius_m for m in ms],
                velocities=[m.velocity_m_s for m in ms],
            )
        )
    return ObstacleField(parts)
