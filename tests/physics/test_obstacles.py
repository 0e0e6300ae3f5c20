"""Obstacles: analytic spheres against trimesh ray casts on icospheres, push-out, loading."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_triangle import RayMeshIntersector as PurePythonRays

from uuvnet.core.config import MeshSpec, MovingSphereSpec, ObstaclesConfig, Scenario
from uuvnet.physics.obstacles import (
    MeshObstacle,
    ObstacleField,
    SphereSet,
    build_obstacles,
)

AMBIGUOUS = 0.01  # icospheres are inscribed: skip cases within 1 % of a radius


def _spheres(
    rng: np.random.Generator, n: int, box: float, rmin: float, rmax: float, overlap: bool
) -> tuple[np.ndarray, np.ndarray]:
    centers: list[np.ndarray] = []
    radii: list[float] = []
    while len(centers) < n:
        c = rng.uniform(0, box, 3)
        r = rng.uniform(rmin, rmax)
        if overlap or all(
            np.linalg.norm(c - c2) > r + r2 + 0.5 for c2, r2 in zip(centers, radii, strict=True)
        ):
            centers.append(c)
            radii.append(r)
    return np.array(centers), np.array(radii)


def _icospheres(centers: np.ndarray, radii: np.ndarray) -> trimesh.Trimesh:
    parts = [
        trimesh.creation.icosphere(subdivisions=4, radius=r).apply_translation(c)
        for c, r in zip(centers, radii, strict=True)
    ]
    return trimesh.util.concatenate(parts)


def _segment_center_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(M, S) min distance from every centre to every segment, written out directly."""
    d = b - a
    t = np.einsum("msk,mk->ms", c[None] - a[:, None], d) / np.einsum("mk,mk->m", d, d)[:, None]
    t = np.clip(t, 0, 1)
    closest = a[:, None] + t[..., None] * d[:, None]
    return np.linalg.norm(closest - c[None], axis=2)


def _unambiguous(a: np.ndarray, b: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    seg = _segment_center_distance(a, b, c)
    ea = np.linalg.norm(a[:, None] - c[None], axis=2)
    eb = np.linalg.norm(b[:, None] - c[None], axis=2)
    band = AMBIGUOUS * r[None]
    near = (np.abs(seg - r) < band) | (np.abs(ea - r) < band) | (np.abs(eb - r) < band)
    return ~near.any(axis=1)


def _outside_all(p: np.ndarray, c: np.ndarray, r: np.ndarray) -> np.ndarray:
    return (np.linalg.norm(p[:, None] - c[None], axis=2) > r[None]).all(axis=1)


def _ray_reference(rays, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Blocked iff trimesh reports a surface hit within the segment (all hits)."""
    d = b - a
    length = np.linalg.norm(d, axis=1)
    _, ray, loc = rays.intersects_id(
        a, d / length[:, None], multiple_hits=True, return_locations=True
    )
    out = np.zeros(len(a), dtype=bool)
    hit = np.linalg.norm(loc - a[ray], axis=1) <= length[ray]
    out[ray[hit]] = True
    return out


@pytest.fixture(scope="module")
def scene() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(2024)
    c, r = _spheres(rng, 40, 80.0, 3.0, 12.0, overlap=True)
    m = 8000
    a = rng.uniform(-10, 90, (m, 3))
    # half long chords across the scene, half short hops
    b = np.where(
        (np.arange(m) % 2 == 0)[:, None],
        rng.uniform(-10, 90, (m, 3)),
        a + rng.normal(size=(m, 3)) * rng.uniform(1, 20, (m, 1)),
    )
    keep = _outside_all(a, c, r) & _outside_all(b, c, r)
    return {"c": c, "r": r, "a": a[keep], "b": b[keep]}


def test_sphere_segments_agree_with_embree_ray_casts(scene: dict[str, np.ndarray]) -> None:
    c, r, a, b = scene["c"], scene["r"], scene["a"], scene["b"]
    mesh = _icospheres(c, r)
    ref = _ray_reference(mesh.ray, a, b)
    ok = _unambiguous(a, b, c, r)
    assert ok.sum() > 3000
    got = SphereSet(c, r).segment_blocked(a, b)
    np.testing.assert_array_equal(got[ok], ref[ok])
    assert 0.2 < ref[ok].mean() < 0.8  # both outcomes well represented


def test_sphere_segments_agree_with_pure_python_ray_casts() -> None:
    """Independent of Embree: trimesh's numpy ray-triangle code on a smaller scene."""
    rng = np.random.default_rng(7)
    c, r = _spheres(rng, 4, 30.0, 3.0, 8.0, overlap=True)
    a = rng.uniform(-5, 35, (800, 3))
    b = rng.uniform(-5, 35, (800, 3))
    keep = _outside_all(a, c, r) & _outside_all(b, c, r)
    a, b = a[keep][:300], b[keep][:300]
    ref = _ray_reference(PurePythonRays(_icospheres(c, r)), a, b)
    ok = _unambiguous(a, b, c, r)
    got = SphereSet(c, r).segment_blocked(a, b)
    np.testing.assert_array_equal(got[ok], ref[ok])
    assert ref[ok].any() and not ref[ok].all()


def test_tree_culling_equals_brute_force() -> None:
    rng = np.random.default_rng(8)
    c = rng.uniform(0, 500, (1500, 3))
    r = rng.uniform(1, 15, 1500)
    a = rng.uniform(0, 500, (2000, 3))
    b = a + rng.normal(size=(2000, 3)) * rng.uniform(1, 150, (2000, 1))
    brute, tree = SphereSet(c, r), SphereSet(c, r)
    brute.brute_force_pairs = 10**12
    tree.brute_force_pairs = 0
    tree.chunk = 700  # exercise chunking
    np.testing.assert_array_equal(tree.segment_blocked(a, b), brute.segment_blocked(a, b))
    np.testing.assert_allclose(tree.signed_distance(a), brute.signed_distance(a), atol=1e-12)
    np.testing.assert_array_equal(tree.contains(a, 2.0), brute.contains(a, 2.0))
    expected = (np.linalg.norm(a[:, None] - c[None], axis=2) - r[None]).min(axis=1)
    np.testing.assert_allclose(tree.signed_distance(a), expected, atol=1e-12)


def test_segment_semantics() -> None:
    s = SphereSet([[0.0, 0.0, 0.0]], [1.0])
    a = np.array([[-2, 0, 0], [-2, 1.5, 0], [-0.5, 0, 0], [-2, 0, 0], [-2, 0, 0], [3, 3, 3]])
    b = np.array([[2, 0, 0], [2, 1.5, 0], [0.5, 0, 0], [-1.5, 0, 0], [-2, 0, 0], [3, 3, 3]])
    # through, miss, inside the ball, stops short, zero length outside, far away
    np.testing.assert_array_equal(
        s.segment_blocked(a.astype(float), b.astype(float)),
        [True, False, True, False, False, False],
    )
    empty = SphereSet(np.zeros((0, 3)), np.zeros(0))
    assert not empty.segment_blocked(a, b).any()
    assert np.all(np.isinf(empty.signed_distance(a)))


def test_mesh_obstacle_agrees_with_sphere_set() -> None:
    rng = np.random.default_rng(9)
    c, r = _spheres(rng, 12, 70.0, 3.0, 10.0, overlap=False)
    mesh_obs = MeshObstacle(_icospheres(c, r))
    assert mesh_obs.watertight
    spheres = SphereSet(c, r)
    a = rng.uniform(-5, 75, (4000, 3))
    b = a + rng.normal(size=(4000, 3)) * 15
    ok = _unambiguous(a, b, c, r)
    # includes segments with one or both ends inside a sphere
    np.testing.assert_array_equal(
        mesh_obs.segment_blocked(a, b)[ok], spheres.segment_blocked(a, b)[ok]
    )
    # contains vs trimesh's own contains and vs the analytic answer
    dist = np.linalg.norm(a[:, None] - c[None], axis=2) - r[None]
    clear = (np.abs(dist) > AMBIGUOUS * r[None]).all(axis=1)
    truth = (dist < 0).any(axis=1)
    assert truth[clear].sum() > 50
    np.testing.assert_array_equal(spheres.contains(a)[clear], truth[clear])
    np.testing.assert_array_equal(mesh_obs.mesh.contains(a)[clear], truth[clear])
    np.testing.assert_array_equal(mesh_obs.contains(a)[clear], truth[clear])
    near = (np.abs(dist - 1.0) > AMBIGUOUS * r[None] + 0.01).all(axis=1)
    np.testing.assert_array_equal(mesh_obs.contains(a, 1.0)[near], spheres.contains(a, 1.0)[near])
    # signed distances: > 0 outside, equal up to the icosphere's inscribed gap
    sd = mesh_obs.signed_distance(a[:500])
    np.testing.assert_allclose(sd, spheres.signed_distance(a[:500]), atol=0.002 * r.max())


def test_sphere_push_out_overlapping() -> None:
    rng = np.random.default_rng(10)
    # a tight cluster of heavily overlapping spheres plus isolated ones
    c = np.vstack([rng.normal(50, 3, (15, 3)), [[0, 0, 0], [100, 100, 100]]])
    r = np.concatenate([rng.uniform(2, 6, 15), [5.0, 5.0]])
    s = SphereSet(c, r)
    p = np.vstack(
        [rng.normal(50, 6, (3000, 3)), rng.uniform(-10, 110, (3000, 3)), c[:3]]
    )  # points exactly at centres
    margin = 0.5
    sd0 = (np.linalg.norm(p[:, None] - c[None], axis=2) - r[None]).min(axis=1)
    q, touched = s.push_out(p, margin)
    np.testing.assert_array_equal(touched, sd0 < margin)
    assert touched.sum() > 1000 and (~touched).sum() > 1000
    sd1 = (np.linalg.norm(q[:, None] - c[None], axis=2) - r[None]).min(axis=1)
    assert np.all(sd1 >= margin)
    assert not s.contains(q, margin).any()
    np.testing.assert_array_equal(q[~touched], p[~touched])
    # around the isolated sphere the push is radial, to exactly r + margin
    iso = touched & (np.linalg.norm(p - c[-2], axis=1) < 8)
    assert iso.any()
    v0, v1 = p[iso] - c[-2], q[iso] - c[-2]
    np.testing.assert_allclose(np.linalg.norm(v1, axis=1), 5.5, rtol=1e-6)
    cos = np.einsum("ij,ij->i", v0, v1) / np.linalg.norm(v0, axis=1) / 5.5
    np.testing.assert_allclose(cos, 1.0, atol=1e-9)


def test_mesh_push_out() -> None:
    box = MeshObstacle(trimesh.creation.box(extents=(10, 10, 10)))
    rng = np.random.default_rng(11)
    p = rng.uniform(-7, 7, (2000, 3))
    margin = 0.3
    sd0 = box.signed_distance(p)
    # analytic signed distance of the box, > 0 outside
    ex = np.abs(p) - 5
    analytic = np.linalg.norm(np.maximum(ex, 0), axis=1) + np.minimum(ex.max(axis=1), 0)
    np.testing.assert_allclose(sd0, analytic, atol=1e-9)
    q, touched = box.push_out(p, margin)
    np.testing.assert_array_equal(touched, analytic < margin)
    ex1 = np.abs(q) - 5
    sd1 = np.linalg.norm(np.maximum(ex1, 0), axis=1) + np.minimum(ex1.max(axis=1), 0)
    assert np.all(sd1 >= margin - 1e-9)
    np.testing.assert_array_equal(q[~touched], p[~touched])
    assert not box.contains(q, margin - 1e-6).any()


def test_field_combines_parts() -> None:
    spheres = SphereSet([[20.0, 0, 0]], [3.0])
    box = MeshObstacle(trimesh.creation.box(extents=(4, 4, 4)))
    mover = SphereSet([[0.0, 20, 0]], [2.0], velocities=[[0.0, -1.0, 0]])
    field = ObstacleField([spheres, box, mover])
    assert field.moving and mover.moving and not spheres.moving
    a = np.array([[-10.0, 0, 0], [10, 0, 0], [0, 30, 5], [0, 10, 0]])
    b = np.array([[-5.0, 0, 0], [30, 0, 0], [0, 30, -5], [0, -10, 0]])
    np.testing.assert_array_equal(field.segment_blocked(a, b), [False, True, False, True])
    np.testing.assert_array_equal(
        field.contains([[0, 0, 0], [20, 1, 0], [0, 19, 0], [9, 9, 9]]), [True, True, True, False]
    )
    np.testing.assert_allclose(field.signed_distance([[0, 0, 10.0]]), [8.0])
    lo, hi = field.bounds()
    np.testing.assert_allclose(lo, [-2, -3, -3])
    np.testing.assert_allclose(hi, [23, 22, 3])
    c, r = field.spheres()
    np.testing.assert_allclose(c, [[20, 0, 0]])
    np.testing.assert_allclose(r, [3.0])
    assert len(field.meshes()) == 1 and field.meshes()[0][1].shape == (12, 3)
    q, touched = field.push_out(np.array([[0.0, 0, 1], [21, 0, 0], [50, 50, 50]]), 0.5)
    np.testing.assert_array_equal(touched, [True, True, False])
    assert not field.contains(q, 0.5 - 1e-6).any()


def test_moving_sphere_advance() -> None:
    s = SphereSet([[0.0, 10, 0]], [2.0], velocities=[[0.0, -1.0, 0.0]])
    field = ObstacleField([s])
    a, b = np.array([[-10.0, 0, 0]]), np.array([[10.0, 0, 0]])
    assert not field.segment_blocked(a, b)[0]
    field.advance(10.0)
    np.testing.assert_allclose(s.centers, [[0, 0, 0]])
    assert field.segment_blocked(a, b)[0]
    np.testing.assert_allclose(field.moving_spheres()[0], [[0, 0, 0]])
    assert field.contains([[0.0, 1.0, 0]])[0]
    field.advance(13.0)
    np.testing.assert_allclose(s.centers, [[0, -3, 0]])
    assert not field.segment_blocked(a, b)[0]
    field.advance(0.0)
    np.testing.assert_allclose(s.centers, s.centers0)
    assert field.spheres()[0].shape == (0, 3)


def test_build_obstacles_paper_spheres() -> None:
    scen = Scenario()
    field = build_obstacles(scen, np.random.default_rng(1), None)
    c, r = field.spheres()
    assert c.shape == (100, 3) and r.shape == (100,)
    assert np.all((r >= 3.0) & (r <= 12.0))
    assert np.all((c >= 0) & (c <= 200))
    c2, r2 = build_obstacles(scen, np.random.default_rng(1), None).spheres()
    np.testing.assert_array_equal(c, c2)
    np.testing.assert_array_equal(r, r2)
    c3, _ = build_obstacles(scen, np.random.default_rng(2), None).spheres()
    assert not np.allclose(c, c3)
    none = Scenario(obstacles=ObstaclesConfig(n_spheres=0))
    assert not build_obstacles(none, np.random.default_rng(1), None).segment_blocked(
        [[0.0, 0, 0]], [[200.0, 200, 200]]
    )[0]


def test_build_obstacles_meshes_and_movers(tmp_path) -> None:
    trimesh.creation.icosphere(subdivisions=2, radius=1.0).export(tmp_path / "ball.stl")
    cfg = ObstaclesConfig(
        n_spheres=3,
        meshes=[MeshSpec(path="ball.stl", scale=5.0, translate_m=(50.0, 60.0, 70.0))],
        moving_spheres=[MovingSphereSpec(center_m=(1, 2, 3), radius_m=2.0, velocity_m_s=(1, 0, 0))],
    )
    field = build_obstacles(Scenario(obstacles=cfg), np.random.default_rng(0), tmp_path)
    assert len(field.parts) == 3
    ((verts, faces),) = field.meshes()
    np.testing.assert_allclose(np.linalg.norm(verts - [50, 60, 70], axis=1), 5.0, rtol=1e-6)
    assert field.contains([[50.0, 60, 70]])[0]
    assert field.moving_spheres()[1].tolist() == [2.0]
    field.advance(2.0)
    np.testing.assert_allclose(field.moving_spheres()[0], [[3, 2, 3]])


def test_build_obstacles_bad_mesh_paths(tmp_path) -> None:
    missing = Scenario(obstacles=ObstaclesConfig(meshes=[MeshSpec(path="nope/rock.stl")]))
    with pytest.raises(ValueError, match="rock.stl"):
        build_obstacles(missing, np.random.default_rng(0), tmp_path)
    (tmp_path / "junk.stl").write_bytes(b"\x00\x01 this is not a mesh")
    junk = Scenario(obstacles=ObstaclesConfig(meshes=[MeshSpec(path="junk.stl")]))
    with pytest.raises(ValueError, match="junk.stl"):
        build_obstacles(junk, np.random.default_rng(0), tmp_path)


def test_open_sheet_mesh_and_near_surface_index() -> None:
    """A non-watertight seabed sheet plus a small rock: distances unsigned, push to a side.

    The sheet's long edges are split for the near-surface index; its answers must match
    trimesh's exact closest-point query.
    """
    sheet = trimesh.Trimesh(
        vertices=[[0, 0, 50], [100, 0, 50], [100, 100, 50], [0, 100, 50]],
        faces=[[0, 1, 2], [0, 2, 3]],
    )
    rock = trimesh.creation.icosphere(subdivisions=3, radius=2.0).apply_translation([50, 50, 45])
    mesh = trimesh.util.concatenate([sheet, rock])
    obs = MeshObstacle(mesh)
    assert not obs.watertight
    rng = np.random.default_rng(12)
    p = np.column_stack([rng.uniform(0, 100, (3000, 2)), rng.uniform(47, 53, 3000)])
    exact = trimesh.proximity.closest_point(mesh, p)[1]
    margin = 1.0
    clear = np.abs(exact - margin) > 1e-6
    np.testing.assert_array_equal(obs.contains(p, margin)[clear], (exact < margin)[clear])
    np.testing.assert_allclose(obs.signed_distance(p[:200]), exact[:200], atol=1e-9)
    a = np.array([[10.0, 10, 40], [10, 10, 40], [50, 50, 40]])
    b = np.array([[10.0, 10, 60], [10, 10, 49], [50, 50, 44]])
    np.testing.assert_array_equal(obs.segment_blocked(a, b), [True, False, True])
    q, touched = obs.push_out(p, margin)
    np.testing.assert_array_equal(touched[clear], (exact < margin)[clear])
    after = trimesh.proximity.closest_point(mesh, q)[1]
    assert np.all(after >= margin - 1e-6)
    # points near the sheet stay on their own side of it
    far_from_rock = np.linalg.norm(p - [50, 50, 45], axis=1) > 6
    side = np.sign(p[:, 2] - 50) == np.sign(q[:, 2] - 50)
    assert side[far_from_rock & touched].all()
