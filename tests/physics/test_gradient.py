"""Gradient controller (eqs 10-17): least squares, heading accuracy, speed law."""

from __future__ import annotations

import numpy as np
import pytest

from uuvnet.core.config import SignalConfig
from uuvnet.physics import frames
from uuvnet.physics.gradient import gradient_body, heading_body, pseudo_inverse, speed
from uuvnet.physics.signal import SignalModel

C = frames.sensor_offsets(1.0)


def test_pseudo_inverse_is_least_squares() -> None:
    np.testing.assert_allclose(pseudo_inverse(C), np.linalg.pinv(C), atol=1e-14)
    # Figure 3 layout: C^T C = 2 dr^2 I, so the pseudo-inverse is C^T / (2 dr^2)
    c2 = frames.sensor_offsets(0.5)
    np.testing.assert_allclose(pseudo_inverse(c2), c2.T / (2 * 0.25), atol=1e-14)
    # eq 15 as printed does not even conform: (C^T C)^-1 (3x3) @ C (6x3)
    with pytest.raises(ValueError):
        _ = np.linalg.inv(C.T @ C) @ C @ np.ones(6)


def test_linear_field_recovered_exactly() -> None:
    rng = np.random.default_rng(1)
    g0 = rng.normal(size=(200, 3))
    base = rng.uniform(50, 100, (200, 1))
    readings = base + g0 @ C.T  # a linear field sampled at the six sensors
    np.testing.assert_allclose(gradient_body(readings, C), g0, atol=1e-12)


def test_general_layout_matches_lstsq() -> None:
    rng = np.random.default_rng(2)
    offs = rng.normal(size=(6, 3))
    p = rng.normal(size=6) * 3 + 70
    ps = p - p.mean()
    expected = np.linalg.lstsq(offs, ps, rcond=None)[0]
    np.testing.assert_allclose(gradient_body(p, offs), expected, atol=1e-12)


def test_vectorised_over_leading_axes() -> None:
    rng = np.random.default_rng(3)
    r = rng.normal(80, 3, (4, 5, 6))
    g = gradient_body(r, C)
    assert g.shape == (4, 5, 3)
    for i in range(4):
        for j in range(5):
            np.testing.assert_allclose(g[i, j], gradient_body(r[i, j], C), atol=1e-12)
    # central differences for the Figure 3 layout
    np.testing.assert_allclose(g[..., 0], (r[..., 0] - r[..., 1]) / 2, atol=1e-12)
    np.testing.assert_allclose(g[..., 2], (r[..., 4] - r[..., 5]) / 2, atol=1e-12)
    h = heading_body(r, C)
    np.testing.assert_allclose(np.linalg.norm(h, axis=-1), 1.0)


def test_heading_zero_for_flat_field() -> None:
    h = heading_body(np.full((3, 6), 70.0), C)
    np.testing.assert_array_equal(h, 0.0)
    assert np.all(np.isfinite(h))


def _world_heading_errors(
    model: SignalModel, d: np.ndarray, rng: np.random.Generator, noisy: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Angle (deg) between R @ heading_body and the emitter, plus the world headings."""
    n = len(d)
    att = frames.random_attitudes(n, rng)
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pos = rng.uniform(0, 200, (n, 3))
    emitter = pos + u * d[:, None]
    sensors = frames.sensor_positions(pos, att, C)
    dist = np.linalg.norm(sensors - emitter[:, None, :], axis=2)
    readings = model.sample(dist, None, rng) if noisy else model.mean_power(dist)
    h_world = frames.body_to_world(att, heading_body(readings, C))
    cos = np.clip(np.einsum("ij,ij->i", h_world, u), -1, 1)
    return np.degrees(np.arccos(cos)), h_world


def test_noise_free_heading_points_at_emitter() -> None:
    """Measured worst case 4.45 deg at d = 2 m (first-order Taylor error, dr/d = 0.5)."""
    model = SignalModel(SignalConfig(sigma_db=0.0))
    rng = np.random.default_rng(4)
    d = rng.uniform(2.0, 10.0, 50_000)
    err, _ = _world_heading_errors(model, d, rng, noisy=False)
    assert err.max() < 5.0
    assert err[d > 5.0].max() < 1.0
    assert err[d > 9.0].max() < 0.3
    # the bound is tight: near d = 2 m the error does reach above 4 degrees
    assert err[d < 2.2].max() > 4.0


def test_noisy_mean_heading_points_at_emitter() -> None:
    """sigma = 1 dB: single headings are noisy (median error 12 deg at 2 m, 47 deg at 10 m),
    their mean is within 1.5 deg of the emitter (measured 0.16-0.25 deg)."""
    model = SignalModel(SignalConfig(sigma_db=1.0))
    rng = np.random.default_rng(5)
    n = 20_000
    u = np.array([0.3, -0.5, 0.81])
    u /= np.linalg.norm(u)
    for dist in (2.0, 5.0, 10.0):
        att = frames.random_attitudes(n, rng)
        pos = np.zeros((n, 3))
        sensors = frames.sensor_positions(pos, att, C)
        dd = np.linalg.norm(sensors - dist * u, axis=2)
        h = frames.body_to_world(att, heading_body(model.sample(dd, None, rng), C))
        mean = h.mean(axis=0)
        angle = np.degrees(np.arccos(mean @ u / np.linalg.norm(mean)))
        assert angle < 1.5, (dist, angle)
        single = np.degrees(np.arccos(np.clip(h @ u, -1, 1)))
        # individual headings are much noisier, more so far away
        assert np.median(single) > 5.0


def test_speed_law_eq17() -> None:
    p_e, beta, s_max = 100.0, 10.0, 2.0
    assert speed(80.45, p_e, beta, s_max) == 2.0
    assert speed(99.9, p_e, beta, s_max) == pytest.approx(1.0)
    assert speed(99.95, p_e, beta, s_max) == pytest.approx(0.5)
    assert speed(100.0, p_e, beta, s_max) == 0.0
    assert speed(100.5, p_e, beta, s_max) == 0.0  # clipped, eq 17 would be negative
    assert isinstance(speed(99.9, p_e, beta, s_max), float)
    p = np.array([50.0, 99.8, 99.85, 101.0])
    np.testing.assert_allclose(speed(p, p_e, beta, s_max), [2.0, 2.0, 1.5, 0.0])
    # per-emitter P_e broadcasts
    np.testing.assert_allclose(
        speed(p, np.array([100, 100, 110, 110]), 1.0, 20.0), [20.0, 0.2, 10.15, 9.0]
    )


def test_scalar_estimator_equals_the_vectorised_functions():
    """The agent's per-tick GradientEstimator gives eqs 10-17 exactly as the array API."""
    from uuvnet.physics.gradient import GradientEstimator

    rng = np.random.default_rng(9)
    offsets = frames.sensor_offsets(1.0)
    est = GradientEstimator(offsets, beta=10.0, s_max=2.0)
    readings = rng.normal(90, 5, (200, 6))
    p_e = rng.uniform(85, 100, 200)
    for r, pe in zip(readings, p_e, strict=True):
        h, s, p = est.step(r, pe)
        np.testing.assert_allclose(h, heading_body(r, offsets), atol=1e-12)
        assert s == pytest.approx(float(speed(r.mean(), pe, 10.0, 2.0)))
        assert p == pytest.approx(r.mean())
