"""Reception models: whether a packet heard by a receiver survives (docs/model.md §5).

The channel asks the model for each reception's packet error rate (PER) and draws one
uniform number per reception when any PER is above 0. Built in: ``none`` (nothing is
lost), ``bernoulli`` (a fixed PER, ``loss_probability``) and ``link_budget`` (the passive
sonar equation, ns-3's ``UanPhyGen`` with a ``UanPhyPerGenDefault``-like rate):

    TL  = k * 10 log10(d / 1 m) + a(f_c) * d / 1000     spreading + Thorp absorption, dB
    NL  = 10 log10(int_band N(f) df)                    ambient noise in the band, dB re uPa^2
    SNR = SL - TL - NL                                  dB, SL in dB re uPa at 1 m
    Eb/N0 = 10^(SNR/10) * B / R                         B bandwidth (Hz), R bit rate (bit/s)
    BER = 0.5 erfc(sqrt(Eb/N0))          BPSK and Gray-coded QPSK, coherent
        = 0.5 exp(-Eb/N0 / 2)            BFSK, non-coherent
    PER = 1 - (1 - BER)^bits

(the closed forms of J. G. Proakis, M. Salehi, *Digital Communications*, 5th ed., ch. 4;
Thorp's a(f) as in :func:`uuvnet.physics.signal.thorp_db_per_km`.)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuvnet.acoustics.header import Header
from uuvnet.acoustics.noise import NoiseModel
from uuvnet.physics.signal import thorp_db_per_km

__all__ = [
    "MODULATIONS",
    "BernoulliLoss",
    "LinkBudget",
    "NoLoss",
    "Phy",
    "ReceptionModel",
    "bit_error_rate",
    "never_loses",
    "packet_error_rate",
]

FloatArray = NDArray[np.float64]

MODULATIONS: tuple[str, ...] = ("bpsk", "qpsk", "bfsk")


@runtime_checkable
class ReceptionModel(Protocol):
    """Packet error rate of the receptions of one transmission (ns-3 ``UanPhy`` PER).

    ``uses_source_level``: when True the channel passes the sender's source level (dB re
    1 uPa at 1 m); otherwise it passes ``nan`` and saves the look-up. A model may also
    declare ``never_loses = True`` (optional, read by :func:`never_loses`): its PER is 0
    for every reception, so the channel neither calls it nor draws.
    """

    uses_source_level: bool

    def packet_error_rate(
        self, source_level_db: float, distance_m: FloatArray, bits: int
    ) -> FloatArray | float:
        """PER in [0, 1] per receiver (shape (K,)), or one value for all of them."""
        ...


def never_loses(model: ReceptionModel) -> bool:
    """Whether ``model`` declares that it loses nothing (``never_loses``); False for a
    model that does not say (a plug-in need not declare it)."""
    return bool(getattr(model, "never_loses", False))


def bit_error_rate(modulation: str, ebn0: ArrayLike) -> FloatArray:
    """BER at linear Eb/N0 for a named modulation (closed forms, AWGN)."""
    x = np.asarray(ebn0, dtype=float)
    if modulation in ("bpsk", "qpsk"):
        from scipy.special import erfc  # only a link budget needs it (start-up time)

        return 0.5 * erfc(np.sqrt(x))
    if modulation == "bfsk":
        return 0.5 * np.exp(-0.5 * x)
    raise ValueError(f"unknown modulation {modulation!r}; choose one of {', '.join(MODULATIONS)}")


def packet_error_rate(ber: ArrayLike, bits: int) -> FloatArray:
    """``1 - (1 - BER)^bits``, computed without cancellation for tiny BER."""
    b = np.asarray(ber, dtype=float)
    return -np.expm1(bits * np.log1p(-np.minimum(b, 1.0 - 1e-16)))


class NoLoss:
    """Every reception survives (the ``ideal`` and ``paper`` profiles)."""

    uses_source_level = False
    never_loses = True

    def packet_error_rate(self, source_level_db: float, distance_m: FloatArray, bits: int) -> float:
        return 0.0


class BernoulliLoss:
    """Independent loss per reception with probability ``p`` (distance-free)."""

    __slots__ = ("p", "rng")
    uses_source_level = False

    def __init__(self, p: float, rng: np.random.Generator | None = None) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"loss probability must be in [0, 1], got {p}")
        self.p = float(p)
        self.rng = rng

    @property
    def never_loses(self) -> bool:
        """p = 0 (the ``paper`` profile): nothing is lost, no number is drawn."""
        return self.p == 0.0

    def packet_error_rate(self, source_level_db: float, distance_m: FloatArray, bits: int) -> float:
        return self.p

    def draw(self, n: int) -> list[bool]:
        """``n`` independent loss flags (True = lost), from the ``rng`` given."""
        if self.p == 0.0:
            return [False] * n
        if self.rng is None:
            raise ValueError("BernoulliLoss.draw needs an rng")
        return (self.rng.random(n) < self.p).tolist()


class LinkBudget:
    """Sonar-equation reception: SNR from spreading, Thorp absorption and ambient noise."""

    uses_source_level = True
    never_loses = False

    def __init__(
        self,
        noise: NoiseModel,
        carrier_khz: float,
        bandwidth_khz: float,
        bitrate_bps: float,
        modulation: str = "bfsk",
        spreading_k: float = 1.5,
    ) -> None:
        if not math.isfinite(bitrate_bps) or bitrate_bps <= 0:
            raise ValueError(f"the link budget needs a finite bitrate_bps > 0, got {bitrate_bps}")
        if not 0 < bandwidth_khz < 2 * carrier_khz:
            raise ValueError(
                f"bandwidth_khz ({bandwidth_khz}) must be > 0 and < 2 * carrier_khz ({carrier_khz})"
            )
        if modulation not in MODULATIONS:
            raise ValueError(
                f"modulation must be one of {', '.join(MODULATIONS)}, got {modulation!r}"
            )
        self.noise = noise
        self.carrier_khz = float(carrier_khz)
        self.bandwidth_khz = float(bandwidth_khz)
        self.bitrate_bps = float(bitrate_bps)
        self.modulation = modulation
        self.spreading_k = float(spreading_k)
        self.absorption_db_km = thorp_db_per_km(self.carrier_khz)
        half = self.bandwidth_khz / 2.0
        self.noise_db = noise.band_level_db(self.carrier_khz - half, self.carrier_khz + half)
        self._bw_over_rate = self.bandwidth_khz * 1000.0 / self.bitrate_bps

    def transmission_loss_db(self, distance_m: ArrayLike) -> FloatArray:
        """Spreading (re 1 m, d clamped at 1 m) plus Thorp absorption, dB."""
        d = np.maximum(np.asarray(distance_m, dtype=float), 1.0)
        return self.spreading_k * 10.0 * np.log10(d) + self.absorption_db_km * d / 1000.0

    def snr_db(self, source_level_db: float, distance_m: ArrayLike) -> FloatArray:
        """SNR in the band, dB."""
        return source_level_db - self.transmission_loss_db(distance_m) - self.noise_db

    def bit_error_rate(self, source_level_db: float, distance_m: ArrayLike) -> FloatArray:
        """BER of the modulation at ``Eb/N0 = SNR * B / R``."""
        ebn0 = 10.0 ** (self.snr_db(source_level_db, distance_m) / 10.0) * self._bw_over_rate
        return bit_error_rate(self.modulation, ebn0)

    def packet_error_rate(
        self, source_level_db: float, distance_m: FloatArray, bits: int
    ) -> FloatArray:
        return packet_error_rate(self.bit_error_rate(source_level_db, distance_m), bits)


class Phy:
    """A reception model at work in one channel (ns-3's ``UanPhy``): which receptions of
    one transmission are lost.

    One uniform draw per reception against its packet error rate, and none when the model
    declares that it ``never_loses`` or when every PER is 0 (so the ``paper`` profile
    draws no number). A model with ``uses_source_level`` is given ``p0_db +
    sl_offset_db`` (the sender's power now, shifted to the channel's source level at the
    nominal power), the others ``nan``. ``check(value, n, lo, hi, rule)``, when given,
    turns a plug-in's PERs into an array or raises (the registry's ``checked_batch``).
    """

    __slots__ = ("model", "never_loses", "_rng", "_uses_sl", "_sl_offset", "_check")

    def __init__(
        self,
        model: ReceptionModel,
        rng: np.random.Generator,
        sl_offset_db: float = 0.0,
        check: Callable[[Any, int, float, float, str], FloatArray] | None = None,
    ) -> None:
        self.model = model
        self._rng = rng
        self.never_loses = never_loses(model)
        self._uses_sl = bool(model.uses_source_level)
        self._sl_offset = sl_offset_db
        self._check = check

    def losses(
        self, p0_db: float, msg: Header, links: Sequence[tuple[int, float, float]]
    ) -> set[int]:
        """The receivers whose reception of ``msg`` is lost, of ``links`` (receiver,
        distance, delay): one draw per link, in their order."""
        n = len(links)
        if not n or self.never_loses:
            return set()
        sl = p0_db + self._sl_offset if self._uses_sl else math.nan
        dists = np.fromiter((p[1] for p in links), dtype=float, count=n)
        per = self.model.packet_error_rate(sl, dists, msg.bits)
        if self._check is not None:
            per = self._check(per, n, 0.0, 1.0, "probabilities in [0, 1]")
        else:
            per = np.asarray(per, dtype=float)
        if not np.any(per > 0.0):
            return set()
        flags = (self._rng.random(n) < per).tolist()
        return {link[0] for link, lost in zip(links, flags, strict=True) if lost}
