"""The rule of a true link (model §3): who hears whom, noise-free.

An emitter of power P0 is *heard* at distance d above a level p_db when the noise-free
eq 5 power is >= p_db on the decreasing branch of eq 5 (with +gamma the power rises
again beyond the turning distance, 173.7 m in the paper profile, and that rising branch
never counts). Two UUVs are *linked* when each hears the other, each at its own P0, and
the line of sight between them is clear. Deployment, the medium's audience, the Theorem 1
monitor and the graph checks all ask these two functions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuvnet.physics.signal import SignalModel

#: ``blocked(i, j)``: is the segment between UUVs i[k] and j[k] blocked? (K,) bool.
BlockedTest = Callable[[NDArray[np.intp], NDArray[np.intp]], NDArray[np.bool_]]


def heard_range(signal: SignalModel, p_db: float, p0_db: ArrayLike) -> NDArray[np.float64]:
    """Decreasing-branch range at ``p_db`` for each emitter power (few distinct values)."""
    p0 = np.asarray(p0_db, dtype=float)
    if p0.ndim == 0:
        return np.asarray(signal.range_for_power(p_db, float(p0)))
    values, inverse = np.unique(p0, return_inverse=True)
    r = np.array([signal.range_for_power(p_db, float(v)) for v in values])
    return r[inverse.reshape(p0.shape)]


def heard(signal: SignalModel, d: ArrayLike, p0_db: ArrayLike, p_db: float) -> NDArray[np.bool_]:
    """One way: an emitter of power ``p0_db`` at distance ``d`` is above ``p_db``."""
    d = np.asarray(d, dtype=float)
    return (d <= heard_range(signal, p_db, p0_db)) & (signal.mean_power(d, p0_db) >= p_db)


def linked(
    signal: SignalModel,
    positions: NDArray[np.float64],
    p0_db: NDArray[np.float64],
    i: NDArray[np.intp],
    j: NDArray[np.intp],
    p_db: float,
    blocked: BlockedTest,
) -> NDArray[np.bool_]:
    """Both ways, each at its own P0, and line of sight clear: the true link i[k]-j[k].

    ``blocked`` is asked only for the pairs loud enough both ways (it is the costly part).
    """
    i = np.asarray(i, dtype=np.intp)
    j = np.asarray(j, dtype=np.intp)
    if i.size == 0:
        return np.zeros(0, dtype=bool)
    d = np.linalg.norm(positions[i] - positions[j], axis=1)
    ok = heard(signal, d, p0_db[i], p_db) & heard(signal, d, p0_db[j], p_db)
    if ok.any():
        idx = np.flatnonzero(ok)
        ok[idx] = ~np.asarray(blocked(i[idx], j[idx]), dtype=bool)
    return ok


def segment_test(obstacles, positions: NDArray[np.float64]) -> BlockedTest:
    """The plain line-of-sight test of ``obstacles`` between UUVs at ``positions``."""

    def blocked(i: NDArray[np.intp], j: NDArray[np.intp]) -> NDArray[np.bool_]:
        return np.asarray(obstacles.segment_blocked(positions[i], positions[j]), dtype=bool)

    return blocked
