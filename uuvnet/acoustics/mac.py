"""Medium access (MAC) models: when a modem may start a packet (docs/model.md §5).

One model object serves every modem of a run and holds no per-modem state: the
channel's :class:`Mac` puts it to work, keeps a carrier-sensing modem's packets waiting
for the medium and runs its attempts; what a modem hears is its transducer's
(:mod:`uuvnet.acoustics.transducer`). :meth:`MediumAccess.first_attempt` is asked when a
packet is handed over, then, for a model with ``senses_carrier``,
:meth:`MediumAccess.retry` at each attempt with the end of the reception the modem is
hearing (``busy_until == now`` when its receiver is idle). Built in (ns-3's
``UanMacAloha`` / ``UanMacCw`` family):

* ``none``: send at once (packets of one modem go back to back);
* ``aloha``: the same as ``none`` here (pure ALOHA: no sensing; the protocol's own
  retries play the role of ALOHA's retransmissions);
* ``aloha_backoff``: a uniform random wait in ``[0, mac_backoff_s]`` before each packet;
* ``carrier_sense``: listen before talk: while the modem hears an ongoing reception it
  defers until that reception ends, plus a uniform random wait in ``[0, mac_backoff_s]``,
  and listens again.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from uuvnet.acoustics.header import Header

if TYPE_CHECKING:
    import simpy

    from uuvnet.acoustics.transducer import Transducer

__all__ = ["AlohaBackoff", "CarrierSense", "Immediate", "Mac", "MediumAccess"]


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


class Mac:
    """A medium-access model at work in one channel (ns-3's ``UanMac``): when each packet
    handed over goes on the air, through its modem's transducer.

    The model's :meth:`MediumAccess.first_attempt` is asked when a packet is handed over
    (``check_first``: its time checked, for a plug-in). Without carrier sense the packet
    goes out then, or back to back after the modem's packet on the air. With it the
    modem's packets wait in send order (its per-modem state, the queue of ns-3's
    ``UanMacCw``): at each attempt :meth:`MediumAccess.retry` is asked with the end of
    what the modem's transducer hears; ``None`` puts the head packet on the air now, a
    time (always checked) defers it, and the next packet is attempted when the
    transmitter is free again, not before its own first attempt. A packet on the air is
    ``emit(sender, packet, t_sent, duration, lead)``, the channel's emission (``t_sent``
    the time of its send, ``lead`` the wait from now). ``check(method, value, now,
    now_ok)`` validates a time (the registry's ``checked_time``). It uses only
    ``env.now`` and ``env.timeout(delay).callbacks``, as the channel does.
    """

    __slots__ = (
        "model",
        "_env",
        "_rng",
        "_transducers",
        "_bitrate",
        "_emit",
        "_check",
        "_check_first",
        "_sensing",
        "_queues",
    )

    def __init__(
        self,
        env: simpy.Environment,
        model: MediumAccess,
        rng: np.random.Generator,
        transducers: Mapping[int, Transducer],
        bitrate_bps: float,
        emit: Callable[[int, Header, float, float, float], None],
        check: Callable[[str, Any, float, bool], float],
        check_first: bool = False,
    ) -> None:
        self.model = model
        self._env = env
        self._rng = rng
        self._transducers = transducers
        self._bitrate = float(bitrate_bps)
        self._emit = emit
        self._check = check
        self._check_first = check_first
        self._sensing = bool(model.senses_carrier)
        #: per carrier-sensing modem: (packet, time of its send, time of its first attempt)
        self._queues: dict[int, deque[tuple[Header, float, float]]] = {}

    def hand_over(self, sender: int, msg: Header) -> None:
        """A packet of ``sender`` handed over now."""
        now = self._env.now
        dur = msg.bits / self._bitrate
        start = self.model.first_attempt(now, self._rng)
        if self._check_first:
            start = self._check("first_attempt", start, now, True)
        transducer = self._transducers[sender]
        queue = self._queues.get(sender)
        if not self._sensing and not queue and transducer.free_at(start) <= start:
            transducer.transmit(start, dur, now)  # the transmitter is free then: on the air
            self._emit(sender, msg, now, dur, start - now)
            return
        # A modem sends one packet at a time: a packet handed over while another is on
        # the air (or, with carrier sense, any packet) waits in the modem's queue; the next
        # one out is the most urgent of those ready (Header.priority: the protocol's
        # messages before probes), then the oldest.
        if queue is None:
            queue = self._queues[sender] = deque()
        queue.append((msg, now, start))
        if len(queue) == 1:  # the modem was idle: attempt when its transmitter is free
            self._attempt_at(sender, transducer.free_at(start))

    def waiting(self, sender: int) -> int:
        """How many packets of ``sender`` wait for the medium (carrier sense)."""
        return len(self._queues.get(sender, ()))

    def _attempt_at(self, sender: int, t: float) -> None:
        """Carrier sense: listen at time ``t`` (now or later) before the head packet."""
        env = self._env
        if t <= env.now:
            self._attempt(sender)
        else:
            env.timeout(t - env.now).callbacks.append(lambda _ev: self._attempt(sender))

    def _attempt(self, sender: int) -> None:
        now = self._env.now
        transducer = self._transducers[sender]
        later = self.model.retry(now, transducer.busy_until(now), self._rng)
        if later is not None:
            self._attempt_at(sender, self._check("retry", later, now, False))
            return
        queue = self._queues[sender]
        k = _next(queue, now)
        if k is None:  # (without carrier sense, woken when the transmitter freed)
            self._attempt_at(sender, min(item[2] for item in queue))
            return
        msg, t_sent, _ = queue[k]
        del queue[k]
        dur = msg.bits / self._bitrate
        transducer.transmit(now, dur, now)
        self._emit(sender, msg, t_sent, dur, 0.0)
        if queue:
            self._attempt_at(sender, max(now + dur, min(item[2] for item in queue)))


def _next(queue: deque[tuple[Header, float, float]], now: float) -> int | None:
    """The index of the packet to send now: of those whose first attempt is due, the
    lowest ``priority``, then the oldest; None when none is due yet."""
    best, rank = None, None
    for i, (msg, _t_sent, start) in enumerate(queue):
        if start > now + 1e-12:
            continue
        r = getattr(msg, "priority", 0)
        if rank is None or r < rank:
            best, rank = i, r
    return best
