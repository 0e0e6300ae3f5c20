"""The transducer's duplex rule: may a modem hear while it transmits (docs/model.md §5)?

Acoustic modems share one transducer between sending and receiving, so they are
half-duplex: a reception that overlaps the receiver's own transmission is lost (counted
under ``half_duplex``). ``full`` lets a modem hear while it sends.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

__all__ = ["DuplexRule", "FullDuplex", "HalfDuplex"]


@runtime_checkable
class DuplexRule(Protocol):
    """Whether a reception is destroyed by the receiver's own transmission.

    ``hears_while_sending``: True means :meth:`deafened` is never True, and the channel
    skips keeping the transmissions.
    """

    hears_while_sending: bool

    def deafened(self, rx_start: float, rx_end: float, tx_start: float, tx_end: float) -> bool:
        """Does a reception on [rx_start, rx_end] fail against a transmission on
        [tx_start, tx_end] of the same modem?"""
        ...


class FullDuplex:
    """``full``: a modem hears while it sends."""

    hears_while_sending = True

    def deafened(self, rx_start: float, rx_end: float, tx_start: float, tx_end: float) -> bool:
        return False


class HalfDuplex:
    """``half``: any overlap (intervals that only touch do not overlap) deafens."""

    hears_while_sending = False

    def deafened(self, rx_start: float, rx_end: float, tx_start: float, tx_end: float) -> bool:
        return tx_start < rx_end and tx_end > rx_start
