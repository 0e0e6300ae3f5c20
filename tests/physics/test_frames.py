"""Frames (eqs 1-4, Figure 3): checked against scipy's Rotation and hand-built matrices."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from uuvnet.physics import frames


def _rz(a: float) -> np.ndarray:  # eq 1
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def _ry(a: float) -> np.ndarray:  # eq 2
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _rx(a: float) -> np.ndarray:  # eq 3
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


@pytest.fixture
def angles() -> np.ndarray:
    rng = np.random.default_rng(11)
    n = 500
    return np.stack(
        [rng.uniform(-4, 4, n), rng.uniform(-np.pi / 2, np.pi / 2, n), rng.uniform(-4, 4, n)],
        axis=1,
    )


def test_rotation_matches_eq4_product(angles: np.ndarray) -> None:
    r = frames.rotation(angles[:, 0], angles[:, 1], angles[:, 2])
    assert r.shape == (len(angles), 3, 3)
    for (psi, theta, phi), ri in zip(angles[:50], r[:50], strict=True):
        np.testing.assert_allclose(ri, _rz(psi) @ _ry(theta) @ _rx(phi), atol=1e-14)


def test_rotation_matches_scipy_intrinsic_zyx_and_extrinsic_xyz(angles: np.ndarray) -> None:
    r = frames.rotation(angles[:, 0], angles[:, 1], angles[:, 2])
    intrinsic = Rotation.from_euler("ZYX", angles).as_matrix()
    extrinsic = Rotation.from_euler("xyz", angles[:, ::-1]).as_matrix()
    np.testing.assert_allclose(r, intrinsic, atol=1e-13)
    np.testing.assert_allclose(r, extrinsic, atol=1e-13)
    # and it is NOT the extrinsic zyx composition (the common mistake)
    wrong = Rotation.from_euler("zyx", angles).as_matrix()
    assert np.abs(r - wrong).max() > 0.1


def test_rotation_is_proper_orthonormal(angles: np.ndarray) -> None:
    r = frames.rotation(angles[:, 0], angles[:, 1], angles[:, 2])
    np.testing.assert_allclose(
        r @ np.swapaxes(r, 1, 2), np.broadcast_to(np.eye(3), r.shape), atol=1e-13
    )
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-13)


def test_rotation_shapes() -> None:
    assert frames.rotation(0.1, 0.2, 0.3).shape == (3, 3)
    np.testing.assert_allclose(frames.rotation(0.0, 0.0, 0.0), np.eye(3))
    assert frames.rotation(np.zeros(4), 0.2, np.zeros(4)).shape == (4, 3, 3)
    assert frames.rotation(np.zeros((2, 5)), 0.0, 0.0).shape == (2, 5, 3, 3)


def test_sensor_offsets_figure3() -> None:
    c = frames.sensor_offsets(1.0)
    expected = [[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
    np.testing.assert_array_equal(c, expected)
    np.testing.assert_allclose(frames.sensor_offsets(0.25), 0.25 * np.array(expected))
    with pytest.raises(ValueError):
        frames.sensor_offsets(0.0)


def test_body_world_round_trip_and_scipy(angles: np.ndarray) -> None:
    rng = np.random.default_rng(3)
    v = rng.normal(size=(len(angles), 3))
    w = frames.body_to_world(angles, v)
    np.testing.assert_allclose(w, Rotation.from_euler("ZYX", angles).apply(v), atol=1e-12)
    np.testing.assert_allclose(frames.world_to_body(angles, w), v, atol=1e-12)
    # single UUV
    np.testing.assert_allclose(
        frames.body_to_world(angles[0], v[0]), Rotation.from_euler("ZYX", angles[0]).apply(v[0])
    )


def test_sensor_positions(angles: np.ndarray) -> None:
    rng = np.random.default_rng(4)
    pos = rng.uniform(0, 200, (len(angles), 3))
    c = frames.sensor_offsets(1.0)
    sp = frames.sensor_positions(pos, angles, c)
    assert sp.shape == (len(angles), 6, 3)
    rot = Rotation.from_euler("ZYX", angles)
    for r in range(6):
        np.testing.assert_allclose(sp[:, r], pos + rot.apply(c[r]), atol=1e-12)


def test_attitudes_from_rotation_round_trip(angles: np.ndarray) -> None:
    r = frames.rotation(angles[:, 0], angles[:, 1], angles[:, 2])
    back = frames.attitudes_from_rotation(r)
    np.testing.assert_allclose(frames.rotation(*back.T), r, atol=1e-12)
    assert np.all(np.abs(back[:, 1]) <= np.pi / 2)
    assert np.all((back[:, [0, 2]] >= -np.pi) & (back[:, [0, 2]] < np.pi))
    # gimbal lock: theta = +-90 deg
    for theta in (np.pi / 2, -np.pi / 2):
        rl = frames.rotation(0.7, theta, -0.4)
        np.testing.assert_allclose(
            frames.rotation(*frames.attitudes_from_rotation(rl)), rl, atol=1e-7
        )


def _haar_angle_cdf(w: np.ndarray) -> np.ndarray:
    """CDF of the rotation angle of a Haar-uniform rotation: (w - sin w) / pi."""
    return (w - np.sin(w)) / np.pi


def test_random_attitudes_uniform_on_so3() -> None:
    rng = np.random.default_rng(5)
    n = 20_000
    att = frames.random_attitudes(n, rng)
    assert att.shape == (n, 3)
    assert np.all((att[:, [0, 2]] >= -np.pi) & (att[:, [0, 2]] < np.pi))
    assert np.all(np.abs(att[:, 1]) <= np.pi / 2)
    r = frames.rotation(*att.T)
    angle = Rotation.from_matrix(r).magnitude()
    assert stats.kstest(angle, _haar_angle_cdf).pvalue > 1e-3
    # each column of R is uniform on the sphere: mean 0, second moments 1/3
    tol = 5.0 / np.sqrt(n)
    np.testing.assert_allclose(r.mean(axis=0), 0.0, atol=tol)
    np.testing.assert_allclose((r**2).mean(axis=0), 1 / 3, atol=5 * np.sqrt(4 / 45 / n))
    # the check has power: theta uniform (not arcsin) is detected
    bad = att.copy()
    bad[:, 1] = rng.uniform(-np.pi / 2, np.pi / 2, n)
    bad_angle = Rotation.from_matrix(frames.rotation(*bad.T)).magnitude()
    assert stats.kstest(bad_angle, _haar_angle_cdf).pvalue < 1e-6


def test_drift_rotates_by_rate_times_dt_about_random_axes() -> None:
    rng = np.random.default_rng(6)
    att = frames.random_attitudes(3000, rng)
    rate, dt = np.radians(2.0), 0.3
    new = frames.drift_attitudes(att, rate, dt, rng)
    assert new.shape == att.shape
    r0 = Rotation.from_euler("ZYX", att)
    r1 = Rotation.from_euler("ZYX", new)
    rel = r0.inv() * r1  # body-frame increment
    np.testing.assert_allclose(rel.magnitude(), rate * dt, rtol=1e-9)
    axes = rel.as_rotvec() / (rate * dt)
    np.testing.assert_allclose(axes.mean(axis=0), 0.0, atol=5 / np.sqrt(3 * len(att)))
    # rate 0: unchanged, and no random numbers consumed
    state = rng.bit_generator.state
    np.testing.assert_array_equal(frames.drift_attitudes(att, 0.0, dt, rng), att)
    assert rng.bit_generator.state == state
    # single attitude works too
    assert frames.drift_attitudes(att[0], rate, dt, rng).shape == (3,)


def test_drift_accumulates_as_random_walk() -> None:
    rng = np.random.default_rng(7)
    att0 = np.zeros((2000, 3))
    att = att0
    step, k = np.radians(1.0), 100
    for _ in range(k):
        att = frames.drift_attitudes(att, step, 1.0, rng)
    total = Rotation.from_euler("ZYX", att).magnitude()
    # a random walk of k small steps of size s on SO(3): RMS angle ~ s*sqrt(k)
    rms = np.sqrt(np.mean(total**2))
    assert 0.8 * step * np.sqrt(k) < rms < 1.2 * step * np.sqrt(k)
