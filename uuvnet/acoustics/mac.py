"""Medium access (MAC) models: when a modem may start a packet (docs/model.md §5).

One model object serves every modem of a run (it holds no per-modem state; the channel
keeps the queues). The channel asks :meth:`MediumAccess.first_attempt` when a packet is
handed over, then, for a model with ``senses_carrier``, :meth:`MediumAccess.retry` at each
attempt with the end of the reception the modem is hearing (``busy_until == now`` when its
receiver is idle). Built in (ns-3's ``UanMacAloha`` / ``UanMacCw`` family):

* ``none``: send at once (packets of one modem go back to back);
* ``aloha``: the same as ``none`` here (pure ALOHA: no sensing; the protocol's own
  retries play the role of ALOHA's retransmissions);
* ``aloha_backoff``: a uniform random wait in ``[0, mac_backoff_s]`` before each packet;
* ``carrier_sense``: listen before talk: while the modem hears an ongoing reception it
  defers until that reception ends, plus a uniform random wait in ``[0, mac_backoff_s]``,
  and listens again.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

__all__ = ["AlohaBackoff", "CarrierSense", "Immediate", "MediumAccess"]


@runtime_checkable
class MediumAccess(Protocol):
    """When a modem transmits a packet handed to it at ``now``."""

    senses_carrier: bool

    def first_attempt(self, now: float, rng: np.random.Generator) -> float:
        """Time (>= now) of the first attempt to send."""
        ...

    def retry(self, now: float, busy_until: float, rng: np.random.Generator) -> float | None:
        """At an attempt: ``None`` to transmit now, or the time of the next attempt (> now).

        Only called when ``senses_carrier``; ``busy_until > now`` while the modem hears a
        reception in progress.
        """
        ...


class Immediate:
    """``none`` / ``aloha``: transmit as soon as the modem's previous packet is out."""

    senses_carrier = False

    def first_attempt(self, now: float, rng: np.random.Generator) -> float:
        return now

    def retry(self, now: float, busy_until: float, rng: np.random.Generator) -> float | None:
        return None


class AlohaBackoff:
    """``aloha_backoff``: wait U[0, backoff_s] before each packet, without listening."""

    senses_carrier = False

    def __init__(self, backoff_s: float) -> None:
        if backoff_s < 0:
            raise ValueError(f"mac_backoff_s must be >= 0, got {backoff_s}")
        self.backoff_s = float(backoff_s)

    def first_attempt(self, now: float, rng: np.random.Generator) -> float:
        return now + (rng.uniform(0.0, self.backoff_s) if self.backoff_s > 0 else 0.0)

    def retry(self, now: float, busy_until: float, rng: np.random.Generator) -> float | None:
        return None


class CarrierSense:
    """``carrier_sense``: defer while a reception is heard, then U[0, backoff_s] more."""

    senses_carrier = True

    def __init__(self, backoff_s: float = 0.0) -> None:
        if backoff_s < 0:
            raise ValueError(f"mac_backoff_s must be >= 0, got {backoff_s}")
        self.backoff_s = float(backoff_s)

    def first_attempt(self, now: float, rng: np.random.Generator) -> float:
        return now

    def retry(self, now: float, busy_until: float, rng: np.random.Generator) -> float | None:
        if busy_until <= now:
            return None
        extra = rng.uniform(0.0, self.backoff_s) if self.backoff_s > 0 else 0.0
        return busy_until + extra
