"""Received signal strength model (paper eqs 5-7; model §2-3).

Eq 5, at one sensor a distance ``d`` from the emitter::

    P = P0 - 10*Ep*log10(d) + a*(d - 1) + n,      n ~ N(0, sigma^2)

with ``a = +gamma`` in the ``paper`` profile (eq 5 as printed) and ``a = -alpha`` in the
``physical`` profile, alpha being Thorp's absorption at the carrier frequency. ``d`` is
clamped below at ``d_min``. The thresholds are the noise-free model at the sensing range
and at the encounter distance (eq 7, model §3). See ``docs/signal-model.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuvnet.core.config import FleetConfig, SignalConfig

__all__ = ["SignalModel", "Thresholds", "thorp_db_per_km", "thresholds"]

FloatArray = NDArray[np.float64]


def thorp_db_per_km(f_khz: float) -> float:
    """Thorp's absorption coefficient in dB/km at frequency ``f_khz`` (kHz)."""
    f2 = float(f_khz) ** 2
    return 0.11 * f2 / (1.0 + f2) + 44.0 * f2 / (4100.0 + f2) + 2.75e-4 * f2 + 0.003


class SignalModel:
    """Eq 5 with one of the two absorption profiles (model §2), vectorised over distances."""

    def __init__(self, cfg: SignalConfig) -> None:
        self.cfg = cfg
        self.p0_db = float(cfg.p0_db)
        self.ep = float(cfg.ep)
        self.sigma_db = float(cfg.sigma_db)
        self.d_min_m = float(cfg.d_min_m)
        if cfg.profile == "paper":
            self._a = float(cfg.gamma_db_m)
        else:
            self._a = -thorp_db_per_km(cfg.carrier_khz) / 1000.0

    @property
    def absorption_db_m(self) -> float:
        """Coefficient of ``(d - 1)`` in eq 5: ``+gamma`` (paper) or ``-alpha/1000`` (physical)."""
        return self._a

    @property
    def turning_distance_m(self) -> float:
        """Distance where d Pbar/dd = 0: ``10*Ep/(a*ln 10)`` when a > 0, else inf.

        With the paper profile (a = +gamma = 0.05) this is 173.7 m: beyond it the
        noise-free field grows with distance and its gradient points away from the emitter.
        """
        if self._a <= 0.0:
            return math.inf
        return 10.0 * self.ep / (self._a * math.log(10.0))

    def _p0(self, p0_db: ArrayLike | None) -> ArrayLike:
        return self.p0_db if p0_db is None else np.asarray(p0_db, dtype=float)

    def mean_power(self, d: ArrayLike, p0_db: ArrayLike | None = None) -> FloatArray:
        """Noise-free eq 5, ``d`` clamped at ``d_min``; ``d`` and ``p0_db`` broadcast."""
        dc = np.maximum(np.asarray(d, dtype=float), self.d_min_m)
        return self._p0(p0_db) - 10.0 * self.ep * np.log10(dc) + self._a * (dc - 1.0)

    def sample(self, d: ArrayLike, p0_db: ArrayLike | None, rng: np.random.Generator) -> FloatArray:
        """Eq 5 with noise: ``mean_power(d, p0) + N(0, sigma^2)``, independent per entry."""
        mean = np.asarray(self.mean_power(d, p0_db), dtype=float)
        if self.sigma_db == 0.0:
            return mean
        return mean + rng.normal(0.0, self.sigma_db, size=mean.shape)

    def mean_power_ln(self, d: ArrayLike, p0_db: ArrayLike | None = None) -> FloatArray:
        """Eq 5 evaluated with the natural log instead of log10 (docs/tests only, model §3).

        This evaluation reproduces the paper's Figure 4 pairs (52 dB near 10 m, 20 dB
        near 60 m); the simulator itself always uses :meth:`mean_power`.
        """
        dc = np.maximum(np.asarray(d, dtype=float), self.d_min_m)
        return self._p0(p0_db) - 10.0 * self.ep * np.log(dc) + self._a * (dc - 1.0)

    def min_power(self, p0_db: float | None = None) -> float:
        """Lowest noise-free power on the decreasing branch (-inf if it never turns)."""
        d_star = self.turning_distance_m
        if math.isinf(d_star):
            return -math.inf
        return float(self.mean_power(max(d_star, self.d_min_m), p0_db))

    def range_for_power(self, p_db: float, p0_db: float | None = None) -> float:
        """Largest d with ``mean_power(d) >= p_db`` on the monotone-decreasing branch.

        Returns inf when the noise-free power never falls to ``p_db`` (paper profile:
        ``p_db <= min_power``), and 0.0 when even ``d_min`` does not reach it. Cached:
        the world asks for the same few ranges every tick.
        """
        p_db = float(p_db)
        p0 = self.p0_db if p0_db is None else float(p0_db)
        cache = self.__dict__.setdefault("_range_cache", {})
        key = (p_db, p0)
        if key not in cache:
            cache[key] = self._range_for_power(p_db, p0)
        return cache[key]

    def _range_for_power(self, p_db: float, p0: float) -> float:
        lo = self.d_min_m
        if float(self.mean_power(lo, p0)) < p_db:
            return 0.0
        hi = self.turning_distance_m
        if math.isinf(hi):
            hi = max(2.0 * lo, 1.0)
            while float(self.mean_power(hi, p0)) >= p_db:
                hi *= 2.0
                if hi > 1e300:  # pragma: no cover - would need absurd parameters
                    return math.inf
        elif hi <= lo or float(self.mean_power(hi, p0)) >= p_db:
            return math.inf
        f = lambda x: float(self.mean_power(x, p0)) - p_db  # noqa: E731
        # maxiter: bisection over [d_min, turning distance] can need ~1000 halvings when
        # gamma is tiny (the turning distance is then astronomically far)
        from scipy.optimize import brentq  # loaded when a range is first asked for

        return float(brentq(f, lo, hi, xtol=1e-12, maxiter=2000))


@dataclass(frozen=True, slots=True)
class Thresholds:
    """Neighbour and encounter thresholds (eq 7, model §3).

    ``r_s_m`` is the sensing range that matches ``p_thres_db`` at the nominal P0 (the
    scenario's ``r_s_m`` unless ``p_thres_db`` was given explicitly).
    """

    p_thres_db: float
    p_e_db: float
    r_s_m: float
    epsilon_m: float


def thresholds(signal: SignalModel, fleet: FleetConfig) -> Thresholds:
    """``P_thres = Pbar(r_s)`` (or ``fleet.p_thres_db``) and ``P_e = Pbar(epsilon)`` (model §3)."""
    p_e = float(signal.mean_power(fleet.epsilon_m))
    if fleet.p_thres_db is None:
        p_thres = float(signal.mean_power(fleet.r_s_m))
        r_s = float(fleet.r_s_m)
    else:
        p_thres = float(fleet.p_thres_db)
        r_s = signal.range_for_power(p_thres)
    return Thresholds(p_thres_db=p_thres, p_e_db=p_e, r_s_m=r_s, epsilon_m=float(fleet.epsilon_m))
