"""Propagation-delay models of the acoustic channel (docs/model.md §5).

A model turns the straight-line distances from one sender to its receivers (and, when it
needs them, their depths) into travel times, vectorised over the receivers. The channel
calls :meth:`PropagationModel.delay` once per transmission with every receiver of it.
Built in: ``none`` (zero delay, the ideal profile), ``constant`` (fixed sound speed),
``mackenzie`` (a constant speed from Mackenzie (1981) at the channel's depth) and
``sound_speed_profile`` (a table of (depth, c): the travel time along the straight path is
its length times the mean slowness over the segment's depth range, i.e. over the harmonic
mean of c).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuvnet.core.config import ChannelConfig

__all__ = [
    "Delays",
    "NoDelay",
    "PropagationDelay",
    "PropagationModel",
    "SoundSpeedProfile",
    "mackenzie_sound_speed",
    "scalar_delay",
    "sound_speed",
]

FloatArray = NDArray[np.float64]


@runtime_checkable
class PropagationModel(Protocol):
    """Travel time of sound from one sender to K receivers (ns-3 ``UanPropModel::GetDelay``).

    ``uses_depth``: when True the channel passes the depths (m, positive down) of the
    sender and of each receiver; otherwise it passes ``None`` for both. A model whose
    delay depends on the distance alone may also declare ``scalar_delay(d) -> float``
    (optional, read by :func:`scalar_delay`): the same delay for one float distance, the
    channel's fast path for a unicast's one link.
    """

    uses_depth: bool

    def delay(
        self,
        distance_m: FloatArray,
        sender_depth_m: float | None,
        receiver_depth_m: FloatArray | None,
    ) -> FloatArray:
        """Travel times (s), shape (K,), for distances (m), shape (K,)."""
        ...


def scalar_delay(model: PropagationModel) -> Callable[[float], float] | None:
    """``model``'s one-link delay ``scalar_delay(d)``, or None when it declares none (a
    plug-in need not) or needs depths."""
    if getattr(model, "uses_depth", False):
        return None
    return getattr(model, "scalar_delay", None)


def mackenzie_sound_speed(temperature_c: float, salinity_ppt: float, depth_m: float) -> float:
    """Speed of sound in sea water (m/s), Mackenzie (1981) nine-term equation.

    K. V. Mackenzie, "Nine-term equation for sound speed in the oceans", J. Acoust. Soc.
    Am. 70(3), 807-812 (1981). Valid for 2-30 degC, 25-40 ppt, 0-8000 m; its check value
    is c(25 degC, 35 ppt, 1000 m) = 1550.744 m/s.
    """
    t = temperature_c
    ds = salinity_ppt - 35.0
    d = depth_m
    return (
        1448.96
        + 4.591 * t
        - 5.304e-2 * t**2
        + 2.374e-4 * t**3
        + 1.340 * ds
        + 1.630e-2 * d
        + 1.675e-7 * d**2
        - 1.025e-2 * t * ds
        - 7.139e-13 * t * d**3
    )


def sound_speed(cfg: ChannelConfig) -> float:
    """Sound speed of a channel config: Mackenzie when ``temperature_c`` is set, else fixed."""
    if cfg.temperature_c is not None:
        return mackenzie_sound_speed(cfg.temperature_c, cfg.salinity_ppt, cfg.depth_m)
    if cfg.sound_speed_m_s is None:
        raise ValueError("channel: set sound_speed_m_s, or temperature_c for Mackenzie (1981)")
    return float(cfg.sound_speed_m_s)


class NoDelay:
    """Sound arrives at once (the ``ideal`` profile: the paper's instantaneous messages)."""

    uses_depth = False
    speed_m_s = math.inf

    def delay(
        self,
        distance_m: FloatArray,
        sender_depth_m: float | None = None,
        receiver_depth_m: FloatArray | None = None,
    ) -> FloatArray:
        """Zeros, one per receiver."""
        return np.zeros(np.shape(distance_m))

    def scalar_delay(self, distance_m: float) -> float:
        """Zero, for one link."""
        return 0.0


class PropagationDelay:
    """Constant-speed delay ``d / c`` (ns-3 ``ConstantSpeedPropagationDelayModel``)."""

    __slots__ = ("speed_m_s",)
    uses_depth = False

    def __init__(self, speed_m_s: float) -> None:
        if not speed_m_s > 0:
            raise ValueError(f"sound speed must be > 0, got {speed_m_s}")
        self.speed_m_s = float(speed_m_s)

    @classmethod
    def from_config(cls, cfg: ChannelConfig) -> PropagationDelay:
        """Fixed speed, or Mackenzie (1981) when ``cfg.temperature_c`` is set."""
        return cls(sound_speed(cfg))

    def delay(
        self,
        distance_m: ArrayLike,
        sender_depth_m: float | None = None,
        receiver_depth_m: FloatArray | None = None,
    ) -> FloatArray:
        """Travel time (s) over ``distance_m`` (scalars or arrays)."""
        return distance_m / self.speed_m_s  # type: ignore[operator,return-value]

    def scalar_delay(self, distance_m: float) -> float:
        """``d / c`` for one link: the same IEEE division as :meth:`delay`'s."""
        return distance_m / self.speed_m_s


class SoundSpeedProfile:
    """Straight-path delay through a depth-dependent sound speed c(z), a table of (z, c).

    c is linear between the table's depths and constant beyond its ends. Along a straight
    segment from depth z1 to z2 of length L, ``dz = (z2 - z1) ds / L``, so the travel time
    is ``L / (z2 - z1) * (S(z2) - S(z1))`` with the slowness integral ``S(z) = int dz / c``;
    on a linear piece ``c = c_k + b (z - z_k)``, ``int dz / c = ln(c(z) / c_k) / b``. That is
    L over the harmonic mean of c on [z1, z2]; a level path (z1 = z2) takes ``L / c(z1)``.
    Rays bend in a real profile (Snell's law); the straight path ignores that.
    """

    uses_depth = True

    def __init__(self, table: Sequence[tuple[float, float]]) -> None:
        z = np.asarray([p[0] for p in table], dtype=float)
        c = np.asarray([p[1] for p in table], dtype=float)
        if z.size < 1:
            raise ValueError("sound_speed_profile needs at least one (depth, c) pair")
        if np.any(np.diff(z) <= 0):
            raise ValueError("sound_speed_profile depths must increase strictly")
        if np.any(c <= 0):
            raise ValueError("sound_speed_profile speeds must be > 0")
        self.z = z
        self.c = c
        self._b = np.diff(c) / np.diff(z)  # slope per piece
        pieces = np.where(
            self._b == 0.0,
            np.diff(z) / c[:-1],
            np.log(c[1:] / c[:-1]) / np.where(self._b == 0.0, 1.0, self._b),
        )
        self._s = np.concatenate(([0.0], np.cumsum(pieces)))  # S at each knot

    def speed(self, depth_m: ArrayLike) -> FloatArray:
        """c(z) (m/s): linear between the knots, constant beyond the ends."""
        return np.interp(depth_m, self.z, self.c)

    def slowness_integral(self, depth_m: ArrayLike) -> FloatArray:
        """``S(z) = int_{z_0}^{z} dz' / c(z')`` (s), exact for the piecewise-linear c."""
        zq = np.asarray(depth_m, dtype=float)
        z, c, s = self.z, self.c, self._s
        if z.size == 1:
            return (zq - z[0]) / c[0]
        k = np.clip(np.searchsorted(z, zq, side="right") - 1, 0, z.size - 2)
        below = zq < z[0]
        above = zq > z[-1]
        b = self._b[k]
        cz = c[k] + b * (np.clip(zq, z[0], z[-1]) - z[k])
        flat = b == 0.0
        inner = np.where(
            flat,
            (np.clip(zq, z[0], z[-1]) - z[k]) / c[k],
            np.log(cz / c[k]) / np.where(flat, 1.0, b),
        )
        out = s[k] + inner
        out = np.where(below, (zq - z[0]) / c[0], out)
        return np.where(above, s[-1] + (zq - z[-1]) / c[-1], out)

    def delay(
        self,
        distance_m: FloatArray,
        sender_depth_m: float | None,
        receiver_depth_m: FloatArray | None,
    ) -> FloatArray:
        """``L * mean slowness over [z_sender, z_receiver]`` per receiver."""
        d = np.asarray(distance_m, dtype=float)
        if sender_depth_m is None or receiver_depth_m is None:
            raise ValueError("SoundSpeedProfile needs the sender's and receivers' depths")
        z1 = float(sender_depth_m)
        z2 = np.asarray(receiver_depth_m, dtype=float)
        dz = z2 - z1
        level = np.abs(dz) < 1e-9
        ds = self.slowness_integral(z2) - self.slowness_integral(z1)
        mean_slowness = np.where(
            level, 1.0 / self.speed(np.where(level, z1, z2)), ds / np.where(level, 1.0, dz)
        )
        return d * mean_slowness


class Delays:
    """A propagation model at work in one channel (ns-3's ``GetDelay``): the delays of a
    transmission's links, one call of the model for all of them (:meth:`batch`) or one
    link (:meth:`one`; ``scalar``, the model's ``scalar_delay`` when it declares one, or
    None).

    A model with ``uses_depth`` is given the depths ``depth_m + z`` (m, positive down) of
    the sender and of each receiver, ``z`` read from ``medium.positions`` (N, 3), NED;
    the others ``None``. ``check(value, n, lo, hi, rule)`` and ``check_one(scalar_delay)``,
    when given, validate a plug-in's values (the registry's ``checked_batch`` and
    ``checked_scalar_delay``).
    """

    __slots__ = ("model", "scalar", "_medium", "_depth0", "_uses_depth", "_check")

    def __init__(
        self,
        model: PropagationModel,
        medium: Any,
        depth_m: float = 0.0,
        check: Callable[[Any, int, float, float, str], FloatArray] | None = None,
        check_one: Callable[[Callable[[float], float]], Callable[[float], float]] | None = None,
    ) -> None:
        self.model = model
        self._medium = medium
        self._depth0 = float(depth_m)
        self._uses_depth = bool(model.uses_depth)
        one = scalar_delay(model)
        self.scalar = one if one is None or check_one is None else check_one(one)
        self._check = check

    def batch(self, sender: int, ids: NDArray[np.int64], dists: FloatArray) -> FloatArray:
        """Delays (s) from ``sender`` to receivers ``ids`` at distances ``dists`` (m)."""
        if self._uses_depth:
            z = self._medium.positions[:, 2]
            out = self.model.delay(dists, self._depth0 + z[sender], self._depth0 + z[ids])
        else:
            out = self.model.delay(dists, None, None)
        if self._check is not None:
            return self._check(out, len(ids), 0.0, math.inf, "finite delays >= 0 s")
        return out

    def one(self, sender: int, receiver: int, distance_m: float) -> float:
        """The delay (s) of one link."""
        if self.scalar is not None:
            return self.scalar(distance_m)
        ids = np.array([receiver], dtype=np.int64)
        return float(self.batch(sender, ids, np.array([distance_m], dtype=float))[0])
