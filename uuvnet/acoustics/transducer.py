"""A modem's transducer: when it is on the air and what it hears (docs/channel.md).

In the spirit of ns-3's ``UanTransducerHd``, one :class:`Transducer` per modem keeps that
modem's occupancy, and nothing else of the channel:

* ``tx_free``, the end of its last packet on the air: a modem sends one packet at a
  time, so a packet ready before then goes out back to back (:meth:`Transducer.free_at`);
* its transmissions, kept only under a duplex rule that deafens (half-duplex): a
  reception that the rule says overlaps one of them is marked ``hd``, whether the
  transmission or the reception was recorded first;
* its receptions (:class:`Reception`), kept only when the channel tracks occupancy
  (collisions, half-duplex or carrier sense): with ``collisions`` two receptions whose
  intervals overlap at one transducer are both marked ``col`` (a failed one still
  destroys the others), and :meth:`Transducer.busy_until` tells a carrier-sensing MAC
  how long the modem still hears one.

Intervals are closed-open in effect: two that only touch do not overlap, so with an
infinite bit rate (zero durations) nothing is ever marked. The marks are the only
outcome; the channel reads them when the reception arrives (its fate: disabled >
half_duplex > collided > lost > delivered). Intervals that have ended are dropped as
new ones are recorded. :class:`Transducers` is the table of one channel: a
transducer per modem, made on first use with the channel's rules.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from uuvnet.acoustics.header import Header

__all__ = ["Deafened", "Reception", "Transducer", "Transducers"]

#: The duplex rule's test: does a reception on [rx_start, rx_end] fail against the same
#: modem's transmission on [tx_start, tx_end]? (``DuplexRule.deafened``)
Deafened = Callable[[float, float, float, float], bool]


class Reception:
    """One reception at one receiver: its occupancy interval and its fate."""

    __slots__ = ("receiver", "msg", "t_sent", "start", "end", "deliver", "lost", "hd", "col")

    def __init__(
        self,
        receiver: int,
        msg: Header,
        t_sent: float,
        start: float,
        end: float,
        deliver: bool,
        lost: bool,
    ) -> None:
        self.receiver = receiver
        self.msg = msg
        self.t_sent = t_sent
        self.start = start
        self.end = end
        self.deliver = deliver  # False: a unicast's occupancy at a non-addressee
        self.lost = lost  # the reception model's draw
        self.hd = False  # deafened by the receiver's own transmission
        self.col = False  # overlapped another reception at the receiver


class Transducer:
    """One modem's occupancy (module docstring). ``deafened``: the duplex rule's test, or
    None when the modem hears while it sends (its transmissions are then not kept);
    ``collisions``: whether overlapping receptions destroy each other."""

    __slots__ = ("tx_free", "receptions", "transmissions", "_deafened", "_collisions")

    def __init__(self, deafened: Deafened | None = None, collisions: bool = False) -> None:
        self.tx_free = -math.inf
        self.receptions: list[Reception] = []
        self.transmissions: list[tuple[float, float]] = []
        self._deafened = deafened
        self._collisions = collisions

    def free_at(self, t: float) -> float:
        """When a packet ready at ``t`` may go on the air: ``t``, or the end of the packet
        still on the air then."""
        return self.tx_free if self.tx_free > t else t

    def transmit(self, start: float, duration: float, now: float) -> None:
        """Record a packet on the air from ``start`` (not before :meth:`free_at`) for
        ``duration`` s; it deafens the receptions the duplex rule says it overlaps."""
        end = self.tx_free = start + duration
        deafened = self._deafened
        if deafened is not None:
            txs = self.transmissions
            txs[:] = [iv for iv in txs if iv[1] > now]
            txs.append((start, end))
            for rx in self.receptions:
                if deafened(rx.start, rx.end, start, end):
                    rx.hd = True

    def receive(self, rx: Reception, now: float) -> None:
        """Record a reception (its interval ``[rx.start, rx.end]``) and mark what it
        overlaps: the modem's own transmissions, and with collisions the other receptions."""
        deafened = self._deafened
        if deafened is not None:
            for ts, te in self.transmissions:
                if deafened(rx.start, rx.end, ts, te):
                    rx.hd = True
        rxs = self.receptions
        rxs[:] = [o for o in rxs if o.end > now]
        if self._collisions:
            for other in rxs:
                if other.start < rx.end and other.end > rx.start:
                    other.col = True
                    rx.col = True
        rxs.append(rx)

    def busy_until(self, t: float) -> float:
        """End of the receptions the modem hears at ``t`` (``t`` when it hears none)."""
        busy = t
        for rx in self.receptions:
            if rx.start <= t < rx.end and rx.end > busy:
                busy = rx.end
        return busy


class Transducers(dict[int, Transducer]):
    """The transducers of one channel by modem id, each made on first use with the
    channel's rules (``deafened`` and ``collisions``, as for :class:`Transducer`)."""

    def __init__(self, deafened: Deafened | None = None, collisions: bool = False) -> None:
        super().__init__()
        self.deafened = deafened
        self.collisions = collisions

    def __missing__(self, node: int) -> Transducer:
        t = self[node] = Transducer(self.deafened, self.collisions)
        return t
