"""Signal model (eqs 5-7, model §2-3): the numbers in docs/model.md and docs/signal-model.md."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from uuvnet.core.config import FleetConfig, SignalConfig
from uuvnet.physics.signal import SignalModel, Thresholds, thorp_db_per_km, thresholds


@pytest.fixture
def paper() -> SignalModel:
    return SignalModel(SignalConfig())


def _eq5(d: float, p0: float = 100.0, ep: float = 2.0, a: float = 0.05) -> float:
    """Eq 5 written out independently (scalar, log10)."""
    return p0 - 10 * ep * math.log10(d) + a * (d - 1)


def test_paper_values(paper: SignalModel) -> None:
    assert paper.absorption_db_m == 0.05
    assert float(paper.mean_power(1.0)) == pytest.approx(100.0, abs=1e-12)
    assert float(paper.mean_power(10.0)) == pytest.approx(80.45, abs=1e-12)
    d = np.linspace(0.1, 500, 1001)
    np.testing.assert_allclose(paper.mean_power(d), [_eq5(x) for x in d], atol=1e-12)


def test_distance_clamped_at_d_min(paper: SignalModel) -> None:
    at_min = _eq5(0.1)  # 119.955
    assert at_min == pytest.approx(119.955)
    np.testing.assert_allclose(paper.mean_power([0.0, 0.05, 0.1]), at_min)
    assert np.isfinite(paper.mean_power(0.0))


def test_broadcasting_over_emitter_powers(paper: SignalModel) -> None:
    d = np.array([[1.0, 10.0, 20.0], [2.0, 3.0, 4.0]])
    p0 = np.array([[100.0], [110.0]])
    out = paper.mean_power(d, p0)
    assert out.shape == (2, 3)
    np.testing.assert_allclose(out[1], [_eq5(x, 110.0) for x in d[1]])
    assert paper.mean_power(5.0, 110.0) == pytest.approx(paper.mean_power(5.0) + 10.0)


def test_natural_log_evaluation_matches_paper_pairs(paper: SignalModel) -> None:
    """model §3: the paper's (52 dB, 10 m), (20 dB, 60 m) match eq 5 with ln, not log10."""
    assert float(paper.mean_power_ln(11.3)) == pytest.approx(52.0, abs=0.05)
    assert float(paper.mean_power_ln(64.0)) == pytest.approx(20.0, abs=0.05)
    d52 = brentq(lambda x: float(paper.mean_power_ln(x)) - 52.0, 1.0, 100.0)
    d20 = brentq(lambda x: float(paper.mean_power_ln(x)) - 20.0, 1.0, 150.0)
    assert d52 == pytest.approx(11.3, abs=0.05)
    assert d20 == pytest.approx(64.0, abs=0.5)
    # the log10 model is nowhere near 52 dB at 10 m
    assert float(paper.mean_power(10.0)) - 52.0 > 28.0


def test_plus_gamma_minimum_and_turning_point(paper: SignalModel) -> None:
    d_star = 20.0 / (0.05 * math.log(10.0))  # dPbar/dd = 0
    assert d_star == pytest.approx(173.7, abs=0.05)
    assert paper.turning_distance_m == pytest.approx(d_star, rel=1e-12)
    grid = np.linspace(0.1, 2000.0, 200_001)
    p = paper.mean_power(grid)
    assert p.min() == pytest.approx(63.84, abs=0.005)
    assert grid[p.argmin()] == pytest.approx(173.7, abs=0.05)
    assert paper.min_power() == pytest.approx(63.839, abs=1e-3)
    # at P0 = 120 the field never falls below 83.84 dB (> P_thres = 80.45: reaches all)
    assert float(paper.mean_power(grid, 120.0).min()) == pytest.approx(83.84, abs=0.005)
    assert paper.min_power(120.0) == pytest.approx(83.839, abs=1e-3)
    # gradient sign flips at 173.7 m: decreasing before, increasing beyond
    slope = np.gradient(p, grid)
    assert np.all(slope[grid < 173.0] < 0) and np.all(slope[grid > 174.5] > 0)


def test_range_for_power(paper: SignalModel) -> None:
    # model §8: 110 dB reaches 36.9 m at P_thres = 80.45 dB
    r = paper.range_for_power(80.45, 110.0)
    assert r == pytest.approx(36.9, abs=0.05)
    assert _eq5(r, 110.0) == pytest.approx(80.45, abs=1e-9)
    assert paper.range_for_power(80.45) == pytest.approx(10.0, abs=1e-9)
    assert paper.range_for_power(100.0) == pytest.approx(1.0, abs=1e-9)
    # never that low with +gamma: infinite range
    assert paper.range_for_power(63.0) == math.inf
    assert paper.range_for_power(52.0) == math.inf
    assert paper.range_for_power(80.45, 120.0) == math.inf
    # just above the minimum: finite, on the decreasing branch
    r64 = paper.range_for_power(64.0)
    assert r64 < 173.7 and _eq5(r64) == pytest.approx(64.0, abs=1e-9)
    # above the power at d_min: no distance reaches it
    assert paper.range_for_power(130.0) == 0.0


def test_thorp_against_independent_formula() -> None:
    def thorp_ref(f_hz: float) -> float:  # f in Hz, converted here, dB/km
        f = f_hz / 1000.0
        return 0.11 * f * f / (1 + f * f) + 44 * f * f / (4100 + f * f) + 2.75e-4 * f * f + 0.003

    for f_khz in (0.1, 1.0, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0):
        assert thorp_db_per_km(f_khz) == pytest.approx(thorp_ref(f_khz * 1000.0), rel=1e-12)
    # hand-evaluated values
    assert thorp_db_per_km(1.0) == pytest.approx(0.0690, abs=1e-4)
    assert thorp_db_per_km(10.0) == pytest.approx(1.187, abs=1e-3)
    assert thorp_db_per_km(20.0) == pytest.approx(4.134, abs=1e-3)
    assert thorp_db_per_km(25.0) == pytest.approx(6.105, abs=1e-3)


def test_physical_profile() -> None:
    m = SignalModel(SignalConfig(profile="physical", carrier_khz=25.0, gamma_db_m=0.05))
    assert m.absorption_db_m == pytest.approx(-thorp_db_per_km(25.0) / 1000.0)
    assert float(m.mean_power(10.0)) == pytest.approx(80.0 - 9 * 0.0061048, abs=1e-6)
    assert m.turning_distance_m == math.inf and m.min_power() == -math.inf
    d = np.linspace(0.1, 5000, 10_000)
    assert np.all(np.diff(m.mean_power(d)) < 0)
    r = m.range_for_power(52.0)
    assert math.isfinite(r) and float(m.mean_power(r)) == pytest.approx(52.0, abs=1e-9)
    assert r == pytest.approx(216.0, abs=0.1)


def test_noise_statistics(paper: SignalModel) -> None:
    rng = np.random.default_rng(42)
    n = 200_000
    d = np.full(n, 10.0)
    x = paper.sample(d, None, rng) - 80.45
    # 5-sigma bounds from the sample size
    assert abs(x.mean()) < 5 * 1.0 / math.sqrt(n)
    assert abs(x.std(ddof=1) - 1.0) < 5 * 1.0 / math.sqrt(2 * n)
    assert abs(np.corrcoef(x[:-1], x[1:])[0, 1]) < 5 / math.sqrt(n)
    # independent per entry of a (N, 6) array too, and per call
    y = paper.sample(np.full((n // 6, 6), 10.0), 100.0, rng) - 80.45
    assert abs(np.corrcoef(y[:, 0], y[:, 1])[0, 1]) < 5 / math.sqrt(n // 6)
    # a larger sigma scales the noise
    x3 = SignalModel(SignalConfig(sigma_db=3.0)).sample(d, None, rng) - 80.45
    assert abs(x3.std(ddof=1) - 3.0) < 5 * 3.0 / math.sqrt(2 * n)


def test_noise_off_is_exact() -> None:
    m = SignalModel(SignalConfig(sigma_db=0.0))
    rng = np.random.default_rng(0)
    d = np.array([1.0, 10.0, 30.0])
    np.testing.assert_array_equal(m.sample(d, None, rng), m.mean_power(d))


def test_thresholds_default_and_override(paper: SignalModel) -> None:
    th = thresholds(paper, FleetConfig())
    assert isinstance(th, Thresholds)
    assert th.p_thres_db == pytest.approx(80.45)
    assert th.p_e_db == pytest.approx(100.0)
    assert (th.r_s_m, th.epsilon_m) == (10.0, 1.0)
    th2 = thresholds(paper, FleetConfig(r_s_m=20.0, epsilon_m=0.5))
    assert th2.p_thres_db == pytest.approx(_eq5(20.0))
    assert th2.p_e_db == pytest.approx(_eq5(0.5))
    th3 = thresholds(paper, FleetConfig(p_thres_db=70.0))
    assert th3.p_thres_db == 70.0
    assert _eq5(th3.r_s_m) == pytest.approx(70.0, abs=1e-9)
    # the paper's 52 dB is never reached by the log10 model: unlimited range
    assert thresholds(paper, FleetConfig(p_thres_db=52.0)).r_s_m == math.inf
