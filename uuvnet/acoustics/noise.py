"""Ambient-noise models of the acoustic channel (docs/model.md §5).

The Wenz (1962) curves in the empirical form of Coates (1989) as used by M. Stojanovic,
"On the relationship between capacity and distance in an underwater acoustic
communication channel", ACM SIGMOBILE MC2R 11(4), 34-43 (2007), eqs 6-7. Power spectral
densities in dB re 1 uPa^2/Hz, frequency ``f`` in kHz::

    turbulence  N_t = 17 - 30 log10 f
    shipping    N_s = 40 + 20 (s - 0.5) + 26 log10 f - 60 log10(f + 0.03)
    wind        N_w = 50 + 7.5 w^0.5 + 20 log10 f - 40 log10(f + 0.4)
    thermal     N_th = -15 + 20 log10 f

with shipping activity ``s`` in [0, 1] and wind speed ``w`` in m/s; the total is their
power sum. The noise a receiver sees is the total integrated over the modem's band.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uuvnet.core.config import ChannelConfig

__all__ = ["NoiseModel", "WenzNoise"]

#: frequency points of the band integration (the curves are smooth over a modem's band)
BAND_POINTS = 257


@runtime_checkable
class NoiseModel(Protocol):
    """Ambient noise at the receiver (ns-3 ``UanNoiseModel``)."""

    def psd_db(self, f_khz: ArrayLike) -> NDArray[np.float64]:
        """Noise power spectral density, dB re 1 uPa^2/Hz, at ``f_khz``."""
        ...

    def band_level_db(self, f_lo_khz: float, f_hi_khz: float) -> float:
        """Noise power in the band [f_lo, f_hi], dB re 1 uPa^2."""
        ...


class WenzNoise:
    """Turbulence, shipping, wind and thermal noise (Wenz curves, Coates' fit)."""

    def __init__(self, shipping_activity: float = 0.5, wind_speed_m_s: float = 0.0) -> None:
        if not 0.0 <= shipping_activity <= 1.0:
            raise ValueError(f"shipping activity must be in [0, 1], got {shipping_activity}")
        if wind_speed_m_s < 0:
            raise ValueError(f"wind speed must be >= 0, got {wind_speed_m_s}")
        self.shipping_activity = float(shipping_activity)
        self.wind_speed_m_s = float(wind_speed_m_s)

    @classmethod
    def from_config(cls, cfg: ChannelConfig) -> WenzNoise:
        """``channel.shipping_activity`` and ``channel.wind_speed_m_s``."""
        return cls(cfg.shipping_activity, cfg.wind_speed_m_s)

    def components_db(self, f_khz: ArrayLike) -> dict[str, NDArray[np.float64]]:
        """The four Wenz terms, dB re 1 uPa^2/Hz."""
        f = np.asarray(f_khz, dtype=float)
        lf = np.log10(f)
        s, w = self.shipping_activity, self.wind_speed_m_s
        return {
            "turbulence": 17.0 - 30.0 * lf,
            "shipping": 40.0 + 20.0 * (s - 0.5) + 26.0 * lf - 60.0 * np.log10(f + 0.03),
            "wind": 50.0 + 7.5 * np.sqrt(w) + 20.0 * lf - 40.0 * np.log10(f + 0.4),
            "thermal": -15.0 + 20.0 * lf,
        }

    def psd_db(self, f_khz: ArrayLike) -> NDArray[np.float64]:
        """Power sum of the four terms, dB re 1 uPa^2/Hz."""
        terms = self.components_db(f_khz)
        return 10.0 * np.log10(sum(10.0 ** (v / 10.0) for v in terms.values()))

    def band_level_db(self, f_lo_khz: float, f_hi_khz: float) -> float:
        """``10 log10(int_{f_lo}^{f_hi} 10^(N(f)/10) df)`` with ``df`` in Hz (trapezoid)."""
        if not 0.0 < f_lo_khz < f_hi_khz:
            raise ValueError(
                f"noise band must satisfy 0 < f_lo < f_hi, got [{f_lo_khz}, {f_hi_khz}]"
            )
        f = np.linspace(f_lo_khz, f_hi_khz, BAND_POINTS)
        power = np.trapezoid(10.0 ** (self.psd_db(f) / 10.0), f * 1000.0)
        return float(10.0 * np.log10(power))
