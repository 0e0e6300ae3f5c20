"""Acoustic channel (model §5): who hears a message, when it arrives, and whether it survives.

The split follows ns-3's ``UanChannel``: a propagation-delay model
(:class:`PropagationDelay`: a fixed sound speed, or Mackenzie (1981) from temperature,
salinity and depth), a loss model (:class:`BernoulliLoss`: one independent draw per
delivery) and the channel (:class:`AcousticChannel`) that asks the :class:`Medium` (the
world) who can hear a sender and schedules one delivery per receiver, at

    t_arrival = t_sent + (distance / c + bits / bitrate + processing_s)

(``bits / bitrate`` is 0 for an infinite bitrate). With a finite bitrate a modem is on
the air during ``[t_tx, t_tx + bits / bitrate]`` (``t_tx = t_sent`` unless it is still
sending an earlier packet: sends are serialised back to back) and a reception occupies the
receiver during ``[t_tx + distance / c, t_tx + distance / c + bits / bitrate]``; two
overlapping receptions at one receiver both fail (``collisions``) and a reception that
overlaps the receiver's own transmission fails (``half_duplex``). Intervals that only
touch do not overlap, so with an infinite bitrate (zero durations) nothing ever collides.

A :class:`Modem` is the agent's only handle: it holds its ``inbox`` and an outgoing sink,
nothing of the channel or of the world. In a simulation every modem has its own
:class:`~uuvnet.acoustics.modem.Outbox`, which the simulation hands to :meth:`drain` at the
instant of the send (:meth:`attach` registers such a modem); a channel used on its own
makes modems that share one outgoing ``Mailbox``, drained by one channel process. A
sender's transmit power is its physical state, asked of the medium
(:meth:`Medium.power_db`), never read from the message. Each delivery is a ``Timeout``
with a callback (no process per delivery), one timeout per distinct arrival time, and
deliveries due at the same instant are made in receiver-id order (then send order), so
identical seeds give identical runs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Generator, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
import simpy

from uuvnet.acoustics.mailbox import Mailbox
from uuvnet.acoustics.messages import MESSAGE_KINDS, Message
from uuvnet.acoustics.modem import Modem, Outbox
from uuvnet.core.config import ChannelConfig
from uuvnet.core.observe import Observer

__all__ = [
    "COUNTERS",
    "AcousticChannel",
    "BernoulliLoss",
    "Medium",
    "Modem",
    "PropagationDelay",
    "mackenzie_sound_speed",
    "sound_speed",
]

COUNTERS: tuple[str, ...] = (
    "sent",  # one per accepted send
    "delivered",  # one per message put into an inbox (a broadcast: one per receiver)
    "lost",  # reception dropped by the Bernoulli loss draw
    "collided",  # reception overlapped another reception at the same receiver
    "half_duplex",  # reception overlapped the receiver's own transmission
    "unreachable",  # unicast whose addressee was not in the audience at send time
    "disabled",  # reception due at a disabled (dead) receiver
)
"""Keys of :meth:`AcousticChannel.stats`; each maps every message kind to a count."""


# --------------------------------------------------------------------------- propagation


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


class PropagationDelay:
    """Constant-speed propagation delay (ns-3 ``ConstantSpeedPropagationDelayModel``)."""

    __slots__ = ("speed_m_s",)

    def __init__(self, speed_m_s: float) -> None:
        if not speed_m_s > 0:
            raise ValueError(f"sound speed must be > 0, got {speed_m_s}")
        self.speed_m_s = float(speed_m_s)

    @classmethod
    def from_config(cls, cfg: ChannelConfig) -> PropagationDelay:
        """Fixed speed, or Mackenzie (1981) when ``cfg.temperature_c`` is set."""
        return cls(sound_speed(cfg))

    def delay(self, distance_m: float) -> float:
        """Travel time (s) over ``distance_m``."""
        return distance_m / self.speed_m_s


class BernoulliLoss:
    """Independent loss per delivery with probability ``p`` (draws nothing when p = 0)."""

    __slots__ = ("p", "rng")

    def __init__(self, p: float, rng: np.random.Generator) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"loss probability must be in [0, 1], got {p}")
        self.p = float(p)
        self.rng = rng

    def draw(self, n: int) -> list[bool]:
        """``n`` independent loss flags (True = lost)."""
        if self.p == 0.0:
            return [False] * n
        return (self.rng.random(n) < self.p).tolist()


# --------------------------------------------------------------------------- medium, modem


@runtime_checkable
class Medium(Protocol):
    """Who can hear a sender now, and how loud it emits; implemented by the world."""

    def power_db(self, sender: int) -> float:
        """The emission power P0 (dB) of ``sender``'s beacon now: its physical state, set
        through its body (a message's ``p0_db`` field is information, never the power)."""
        ...

    def audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        """Receivers (int ids, shape (K,)) and their distances (m, shape (K,)) from ``sender``.

        A receiver is in the audience when the line of sight is clear and the noise-free
        power at emission power ``p0_db`` is >= P_thres - comm_margin_db; the sender is
        excluded.
        """
        ...


class _Rx:
    """One reception at one receiver: its occupancy interval and its fate."""

    __slots__ = ("receiver", "msg", "t_sent", "start", "end", "deliver", "lost", "hd", "col")

    def __init__(
        self,
        receiver: int,
        msg: Message,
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
        self.lost = lost
        self.hd = False
        self.col = False


# --------------------------------------------------------------------------- channel


class AcousticChannel:
    """Schedules acoustic deliveries between modems (model §5).

    Who hears a message is asked of the ``medium`` when the channel handles the send, at
    the send's simulated instant, with the positions the world holds then: UUVs move at
    <= 2 m/s and sound at ~1500 m/s, so motion during the flight (< 2 cm over 14 m) is
    neglected. A message's fate is decided once, with precedence disabled > half_duplex >
    collided > lost; each reception counts under exactly one of ``delivered``, ``lost``,
    ``collided``, ``half_duplex``, ``disabled``; a unicast with no addressee in the
    audience counts under ``unreachable``.
    """

    def __init__(
        self,
        env: simpy.Environment,
        cfg: ChannelConfig,
        medium: Medium,
        rng: np.random.Generator,
        observers: Sequence[Observer] = (),
    ) -> None:
        self.env = env
        self.cfg = cfg
        self.medium = medium
        self._reach = getattr(medium, "reach", None)  # optional fast path for unicasts
        self.propagation = PropagationDelay.from_config(cfg)
        self.loss = BernoulliLoss(cfg.loss_probability, rng)
        self._rng = rng
        self._backoff = float(cfg.mac_backoff_s)
        self._c = self.propagation.speed_m_s
        self._bitrate = float(cfg.bitrate_bps)
        self._processing = float(cfg.processing_s)
        self._finite = finite = math.isfinite(self._bitrate)
        self._half_duplex = bool(cfg.half_duplex) and finite
        self._collisions = bool(cfg.collisions) and finite
        self._track = self._half_duplex or self._collisions
        self._msg_observers = [o for o in observers if o.wants_messages]
        self._outbox = Mailbox(env)
        self._modems: dict[int, Modem] = {}
        self._disabled: set[int] = set()
        self._counts: dict[str, dict[str, int]] = {
            name: dict.fromkeys(MESSAGE_KINDS, 0) for name in COUNTERS
        }
        self._groups: dict[float, list[tuple[int, int, _Rx]]] = {}
        self._seq = 0
        self._in_flight = 0
        self._tx_free: dict[int, float] = {}  # when each transmitter is next idle
        # Occupancy, only kept when half-duplex or collisions can happen.
        self._rx: dict[int, list[_Rx]] = {}
        self._tx: dict[int, list[tuple[float, float]]] = {}
        #: called with a receiver's id after each delivery into its inbox (the
        #: simulation's scheduler uses it to wake that UUV's environment)
        self.wake: Callable[[int], None] | None = None
        self._process = env.process(self._run())

    # ----------------------------------------------------------------- public API

    @property
    def sound_speed_m_s(self) -> float:
        """Sound speed used for propagation delays (m/s)."""
        return self._c

    @property
    def in_flight(self) -> int:
        """Deliveries scheduled and not yet resolved (delivered, lost, collided, ...)."""
        return self._in_flight

    def modem(self, uuv_id: int) -> Modem:
        """The modem of ``uuv_id`` (created on first call; the same object afterwards)."""
        m = self._modems.get(uuv_id)
        if m is None:
            m = Modem(uuv_id, Mailbox(self.env), self._outbox)
            m.enabled = uuv_id not in self._disabled
            self._modems[uuv_id] = m
        return m

    def attach(self, modem: Modem) -> None:
        """Register a modem made elsewhere (its own inbox and :class:`Outbox`); its sends
        reach the channel through :meth:`drain`."""
        if modem.uuv_id in self._modems:
            raise ValueError(f"u{modem.uuv_id} already has a modem")
        modem.enabled = modem.uuv_id not in self._disabled
        self._modems[modem.uuv_id] = modem

    def drain(self, outbox: Outbox) -> None:
        """Transmit every message queued in ``outbox`` now, in send order."""
        items = outbox.items
        while items:
            sender, msg = items.popleft()
            self._transmit(sender, msg)

    def disable(self, uuv_id: int) -> None:
        """A dead UUV: its modem neither sends nor receives from now on."""
        self._disabled.add(uuv_id)
        m = self._modems.get(uuv_id)
        if m is not None:
            m.enabled = False

    def is_disabled(self, uuv_id: int) -> bool:
        """Whether ``disable(uuv_id)`` has been called."""
        return uuv_id in self._disabled

    def stats(self) -> dict[str, dict[str, int]]:
        """Counts by counter (see :data:`COUNTERS`) and message kind; a fresh copy."""
        return {name: dict(by_kind) for name, by_kind in self._counts.items()}

    # ----------------------------------------------------------------- internals

    def _count(self, counter: str, kind: str) -> None:
        by_kind = self._counts[counter]
        by_kind[kind] = by_kind.get(kind, 0) + 1

    def _run(self) -> Generator[simpy.Event, Any, None]:
        """The one channel process: drain the outbox at each send's instant."""
        outbox = self._outbox
        items = outbox.items
        while True:
            sender, msg = yield outbox.get()
            self._transmit(sender, msg)
            while items:  # further sends made at the same instant
                sender, msg = items.popleft()
                self._transmit(sender, msg)

    def _transmit(self, sender: int, msg: Message) -> None:
        now = self.env.now
        kind = msg.kind
        self._count("sent", kind)
        to = msg.to
        c = self._c
        # A modem sends one packet at a time: a send made while it is still transmitting
        # starts when the previous packet is out (back-to-back, never overlapping).
        if not self._finite:
            dur = 0.0
            lead = 0.0
        else:
            dur = msg.bits / self._bitrate
            # ALOHA-style random access: a uniform backoff before each transmission, so
            # that neighbours answering the same broadcast do not all collide.
            start = now + (self._rng.uniform(0.0, self._backoff) if self._backoff > 0 else 0.0)
            t_tx = max(start, self._tx_free.get(sender, start))
            self._tx_free[sender] = t_tx + dur
            lead = t_tx - now
            if self._half_duplex:
                self._register_tx(sender, t_tx, t_tx + dur)

        p0 = self.medium.power_db(sender)  # the beacon's physical power, not msg.p0_db
        if to is not None and not self._track and self._reach is not None:
            # No occupancy to track: a unicast only needs its one link (cheaper than the
            # whole audience; same decision, see Medium.reach).
            d = self._reach(sender, to, p0)
            ids = np.array([to] if d is not None else [], dtype=np.int64)
            dists = np.array([d] if d is not None else [], dtype=float)
        else:
            ids, dists = self.medium.audience(sender, p0)
        modems = self._modems
        pairs = sorted(zip(ids.tolist(), dists.tolist(), strict=True))
        for r, _ in pairs:
            if r not in modems:  # every UUV the medium names has a modem
                self.modem(r)
        if to is None:
            targets = pairs
        else:
            targets = [p for p in pairs if p[0] == to]
            if not targets:
                self._count("unreachable", kind)

        disabled = self._disabled
        live = [p for p in targets if p[0] not in disabled] if disabled else targets
        for _ in range(len(targets) - len(live)):
            self._count("disabled", kind)
        lost = self.loss.draw(len(live)) if live else []

        if self._track:
            # Every listener is occupied (a unicast too); only the live targets get a delivery.
            lost_of = {r: flag for (r, _), flag in zip(live, lost, strict=True)}
            for r, d in pairs:
                if r in disabled:
                    continue
                start = now + (lead + d / c)
                deliver = r in lost_of
                rx = _Rx(r, msg, now, start, start + dur, deliver, deliver and lost_of[r])
                self._register_rx(rx)
                if deliver:
                    self._schedule(rx, lead + d / c + dur + self._processing)
        else:
            proc = self._processing
            for (r, d), is_lost in zip(live, lost, strict=True):
                rx = _Rx(r, msg, now, 0.0, 0.0, True, is_lost)
                self._schedule(rx, lead + d / c + dur + proc)

    def _schedule(self, rx: _Rx, delay: float) -> None:
        """One delivery ``delay`` from now; one Timeout per distinct arrival time."""
        t_arr = self.env.now + delay  # the same float the Timeout is keyed on
        group = self._groups.get(t_arr)
        if group is None:
            group = self._groups[t_arr] = []
            self.env.timeout(delay).callbacks.append(self._arrive)
        self._seq += 1
        group.append((rx.receiver, self._seq, rx))
        self._in_flight += 1

    def _arrive(self, _event: simpy.Event) -> None:
        group = self._groups.pop(self.env.now)
        if len(group) > 1:
            group.sort(key=_group_key)
        for _, _, rx in group:
            self._resolve(rx)

    def _resolve(self, rx: _Rx) -> None:
        self._in_flight -= 1
        msg = rx.msg
        kind = msg.kind
        r = rx.receiver
        if r in self._disabled:
            self._count("disabled", kind)
        elif rx.hd:
            self._count("half_duplex", kind)
        elif rx.col:
            self._count("collided", kind)
        elif rx.lost:
            self._count("lost", kind)
        else:
            self._modems[r].inbox.put(msg)
            if self.wake is not None:
                self.wake(r)
            self._count("delivered", kind)
            if self._msg_observers:
                t = self.env.now
                for obs in self._msg_observers:
                    obs.on_message(rx.t_sent, t, kind, msg.sender, r)

    def _register_tx(self, sender: int, start: float, end: float) -> None:
        """Record a transmission; it deafens the sender's overlapping receptions."""
        now = self.env.now
        txs = self._tx.get(sender)
        if txs is None:
            txs = self._tx[sender] = []
        else:
            txs[:] = [iv for iv in txs if iv[1] > now]
        txs.append((start, end))
        for rx in self._rx.get(sender, ()):
            if rx.start < end and rx.end > start:
                rx.hd = True

    def _register_rx(self, rx: _Rx) -> None:
        """Record an occupancy at its receiver and mark what it overlaps."""
        now = self.env.now
        r = rx.receiver
        if self._half_duplex:
            for ts, te in self._tx.get(r, ()):
                if ts < rx.end and te > rx.start:
                    rx.hd = True
        rxs = self._rx.get(r)
        if rxs is None:
            rxs = self._rx[r] = []
        else:
            rxs[:] = [o for o in rxs if o.end > now]
        if self._collisions:
            for other in rxs:
                if other.start < rx.end and other.end > rx.start:
                    other.col = True
                    rx.col = True
        rxs.append(rx)


def _group_key(item: tuple[int, int, _Rx]) -> tuple[int, int]:
    return item[0], item[1]
