"""Body-frame gradient of the signal field from six sensor readings (paper eqs 10-17).

First-order Taylor expansion about the UUV centre (eqs 10-11) gives, for the six
sensors at body offsets ``c^r`` (the rows of ``C``, eq 13) and the readings' deviations
from their mean ``P_S = P(c^r) - P(u_i)`` (eqs 6, 12)::

    P_S = C g                                    (eq 14)
    g   = (C^T C)^-1 C^T P_S                     (least squares)

Eq 15 as printed, ``(C^T C)^-1 C P_S^T``, is transposed (``C`` is 6x3, so ``C P_S^T``
does not conform); this module uses the least-squares solution above (model §4). The
pseudo-inverse of ``C`` is a constant of the sensor layout and is computed once per
layout. For the Figure 3 layout it reduces to central differences,
``g_x = (P_1 - P_2) / (2 dr)`` etc.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["follow_rows", "gradient_body", "heading_body", "pseudo_inverse", "speed"]

FloatArray = NDArray[np.float64]

_PINV_CACHE: dict[bytes, FloatArray] = {}


def pseudo_inverse(offsets: ArrayLike) -> FloatArray:
    """``(C^T C)^-1 C^T`` (3, 6) for the sensor offsets ``C`` (6, 3), cached per layout."""
    c = np.ascontiguousarray(offsets, dtype=float)
    key = c.tobytes() + repr(c.shape).encode()
    pinv = _PINV_CACHE.get(key)
    if pinv is None:
        if c.ndim != 2 or c.shape[1] != 3 or c.shape[0] < 3:
            raise ValueError(f"offsets must have shape (K>=3, 3), got {c.shape}")
        pinv = np.linalg.solve(c.T @ c, c.T)
        pinv.setflags(write=False)
        if len(_PINV_CACHE) > 64:
            _PINV_CACHE.clear()
        _PINV_CACHE[key] = pinv
    return pinv


def gradient_body(readings: ArrayLike, offsets: ArrayLike) -> FloatArray:
    """Least-squares body-frame gradient (dB/m) of eqs 10-15 (eq 15 corrected).

    ``readings`` (..., 6) in the sensor order of ``offsets`` (6, 3); returns (..., 3).
    """
    p = np.asarray(readings, dtype=float)
    p_s = p - p.mean(axis=-1, keepdims=True)  # eqs 6, 12
    return p_s @ pseudo_inverse(offsets).T


def heading_body(readings: ArrayLike, offsets: ArrayLike) -> FloatArray:
    """Unit body-frame heading ``g / |g|`` (eq 16 before rotation); zero where g = 0."""
    g = gradient_body(readings, offsets)
    n = np.linalg.norm(g, axis=-1, keepdims=True)
    safe = np.where(n > 0.0, n, 1.0)
    return np.where(n > 0.0, g / safe, 0.0)


def speed(p_mean: ArrayLike, p_e_db: ArrayLike, beta: float, s_max: float) -> float | FloatArray:
    """Speed law of eq 17, ``min(s_max, beta*(P_e - P))``, clipped at 0 above P_e (model §4)."""
    s = np.clip(
        beta * (np.asarray(p_e_db, dtype=float) - np.asarray(p_mean, dtype=float)), 0.0, s_max
    )
    return float(s) if np.ndim(s) == 0 else s


def follow_rows(
    readings: ArrayLike,
    pinv: ArrayLike,
    row_sums: ArrayLike,
    p_e_db: ArrayLike,
    beta: ArrayLike,
    s_max: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Eqs 6 and 10-17 for k UUVs at once, row r from row r of every argument only.

    ``readings`` (k, K); ``pinv`` (3, K) or per row (k, 3, K); ``row_sums`` its row sums
    (3,) or (k, 3); ``p_e_db``, ``beta``, ``s_max`` scalars or (k,). Returns the unit
    body-frame headings (k, 3), the eq 17 speeds (k,) and P(u_i) (k,). Every operation
    is the one :meth:`GradientEstimator.step` does, in the same order, so each row is
    bit-identical to that scalar path.
    """
    r = np.asarray(readings, dtype=float)
    a = np.asarray(pinv, dtype=float)
    sums = np.asarray(row_sums, dtype=float)
    m = r.shape[1]
    p_mean = r[:, 0].copy()
    for c in range(1, m):  # left to right, as sum()
        p_mean += r[:, c]
    p_mean /= m
    g = []
    for i in range(3):
        coef = a[..., i, :]  # (K,) or (k, K)
        acc = coef[..., 0] * r[:, 0]
        for c in range(1, m):
            acc = acc + coef[..., c] * r[:, c]
        g.append(acc - p_mean * sums[..., i])  # pinv @ (P_S - P(u_i)), eq 15 corrected
    g0, g1, g2 = g
    norm = np.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
    safe = np.where(norm > 0.0, norm, 1.0)
    heading = np.where((norm > 0.0)[:, None], np.stack(g, axis=1) / safe[:, None], 0.0)
    s = np.asarray(beta, dtype=float) * (np.asarray(p_e_db, dtype=float) - p_mean)
    s = np.minimum(np.maximum(s, 0.0), np.asarray(s_max, dtype=float))  # eq 17, clipped at 0
    return heading, s, p_mean


class GradientEstimator:
    """Eqs 6 and 10-17 for one UUV's six readings at a time, with the pseudo-inverse
    precomputed: the per-tick cost of a moving agent, in plain floats (a 3x6 product is
    cheaper in Python than the overhead of numpy calls on such small arrays)."""

    __slots__ = ("_pinv", "_row_sums", "beta", "s_max")

    def __init__(self, offsets: ArrayLike, beta: float, s_max: float) -> None:
        pinv = pseudo_inverse(offsets)
        self._pinv = [tuple(row) for row in pinv.tolist()]
        self._row_sums = [float(x) for x in pinv.sum(axis=1)]
        self.beta = float(beta)
        self.s_max = float(s_max)

    def step(self, readings: ArrayLike, p_e_db: float) -> tuple[tuple[float, ...], float, float]:
        """``(unit heading in the body frame, speed (eq 17), P(u_i) (eq 6))``."""
        r = readings.tolist() if isinstance(readings, np.ndarray) else list(readings)
        p_mean = sum(r) / len(r)
        (a0, a1, a2), (s0, s1, s2) = self._pinv, self._row_sums
        if len(r) == 6:  # the paper's six sensors, unrolled
            r0, r1, r2, r3, r4, r5 = r
            g0 = a0[0] * r0 + a0[1] * r1 + a0[2] * r2 + a0[3] * r3 + a0[4] * r4 + a0[5] * r5
            g1 = a1[0] * r0 + a1[1] * r1 + a1[2] * r2 + a1[3] * r3 + a1[4] * r4 + a1[5] * r5
            g2 = a2[0] * r0 + a2[1] * r1 + a2[2] * r2 + a2[3] * r3 + a2[4] * r4 + a2[5] * r5
        else:
            g0, g1, g2 = (sum(a * b for a, b in zip(row, r, strict=True)) for row in self._pinv)
        # pinv @ (P_S - P(u_i)), eq 15 corrected
        g0, g1, g2 = g0 - p_mean * s0, g1 - p_mean * s1, g2 - p_mean * s2
        norm = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)  # correctly rounded, as np.sqrt
        heading = (g0 / norm, g1 / norm, g2 / norm) if norm > 0.0 else (0.0, 0.0, 0.0)
        s = self.beta * (p_e_db - p_mean)
        s = 0.0 if s < 0.0 else (self.s_max if s > self.s_max else s)
        return heading, s, p_mean
