"""Acoustic channel (model §5): who hears a message, when it arrives, and whether it survives.

The channel is composed of models, as ns-3's ``UanChannel`` is (docs/channel.md): a
propagation model (:mod:`uuvnet.acoustics.propagation`, ``GetDelay``), a reception model
(:mod:`uuvnet.acoustics.reception`: none, Bernoulli, or the link budget SNR -> BER -> PER
with an ambient-noise model of :mod:`uuvnet.acoustics.noise`), a medium-access model per
modem (:mod:`uuvnet.acoustics.mac`) and the transducer's duplex rule
(:mod:`uuvnet.acoustics.duplex`), chosen by name in the scenario
(:mod:`uuvnet.acoustics.registry`, :mod:`uuvnet.acoustics.profiles`). The channel asks the
:class:`Medium` (the world) who can hear a sender and schedules one delivery per receiver, at

    t_arrival = t_sent + (lead + delay(d) + bits / bitrate + processing_s)

(``bits / bitrate`` is 0 for an infinite bitrate; ``lead`` is the MAC's wait and the
modem's serialisation). With a finite bitrate a modem is on the air during
``[t_tx, t_tx + bits / bitrate]`` (``t_tx = t_sent + lead``: sends of one modem go back to
back) and a reception occupies the receiver during ``[t_tx + delay, t_tx + delay + bits /
bitrate]``; two overlapping receptions at one receiver both fail (``collisions``) and a
reception that the duplex rule deafens fails (``half_duplex``). Intervals that only touch
do not overlap, so with an infinite bitrate (zero durations) nothing ever collides.

A :class:`Modem` is the agent's only handle: it holds its ``inbox`` and an outgoing sink,
nothing of the channel or of the world. In a simulation every modem has its own
:class:`~uuvnet.acoustics.modem.Outbox`, which the simulation hands to :meth:`drain` at the
instant of the send (:meth:`attach` registers such a modem); a channel used on its own
makes modems that share one outgoing ``Mailbox``, drained by one channel process. A
sender's transmit power is its physical state, asked of the medium
(:meth:`Medium.power_db`), never read from the message. Each delivery is a ``Timeout``
with a callback (no process per delivery), one timeout per distinct arrival time, and
deliveries due at the same instant are made in receiver-id order (then send order), so
identical seeds give identical runs."""

from __future__ import annotations

import math
import numbers
from collections import deque
from collections.abc import Callable, Generator, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
import simpy

from uuvnet.acoustics.header import Header
from uuvnet.acoustics.mailbox import Mailbox
from uuvnet.acoustics.modem import Modem, Outbox
from uuvnet.acoustics.propagation import (
    NoDelay,
    PropagationDelay,
    mackenzie_sound_speed,
    sound_speed,
)
from uuvnet.acoustics.reception import BernoulliLoss, NoLoss
from uuvnet.acoustics.registry import ChannelModels, ModelOutputError, build_all, is_builtin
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
    "lost",  # reception dropped by the reception model's packet-error draw
    "collided",  # reception overlapped another reception at the same receiver
    "half_duplex",  # reception overlapped the receiver's own transmission
    "unreachable",  # unicast whose addressee was not in the audience at send time
    "disabled",  # reception due at a disabled (dead) receiver
)
"""Keys of :meth:`AcousticChannel.stats`; each maps every kind carried (and the rest of
its protocol's ``vocabulary``, :class:`~uuvnet.acoustics.header.Header`) to a count."""


# --------------------------------------------------------------------------- medium


@runtime_checkable
class Medium(Protocol):
    """Who can hear a sender now, and how loud it is; implemented by the world.

    A medium whose propagation model needs depths also has ``positions`` (N, 3), NED
    (z down, m below the plane at ``channel.depth_m``).
    """

    def audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        """Receivers (int ids, shape (K,)) and their distances (m, shape (K,)) from ``sender``.

        A receiver is in the audience when the line of sight is clear and the noise-free
        power at emission power ``p0_db`` is >= P_thres - comm_margin_db; the sender is
        excluded.
        """
        ...

    def power_db(self, sender: int) -> float:
        """The emission power P0 (dB, eq 5) of ``sender``'s beacon now: its physical state,
        set through its body (a message's ``p0_db`` field is information, never the power)."""
        ...


class _Rx:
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
        self.lost = lost
        self.hd = False
        self.col = False


# --------------------------------------------------------------------------- channel


class AcousticChannel:
    """Schedules acoustic deliveries between modems (model §5).

    Who hears a message is asked of the ``medium`` when the packet goes out, with the
    positions the world holds then: UUVs move at <= 2 m/s and sound at ~1500 m/s, so
    motion during the flight (< 2 cm over 14 m) is neglected. A message's fate is decided
    once, with precedence disabled > half_duplex > collided > lost; each reception counts
    under exactly one of ``delivered``, ``lost``, ``collided``, ``half_duplex``,
    ``disabled``; a unicast with no addressee in the audience counts under ``unreachable``.
    The source level of a sender is ``channel.source_level_db + medium.power_db(sender) -
    nominal_power_db`` (a UUV that raises its power by 10 dB is 10 dB louder), or
    ``medium.power_db(sender)`` when ``source_level_db`` is unset. ``allow_import``:
    honour import paths in ``cfg`` (docs/channel.md, "User models and trust").
    """

    def __init__(
        self,
        env: simpy.Environment,
        cfg: ChannelConfig,
        medium: Medium,
        rng: np.random.Generator,
        observers: Sequence[Observer] = (),
        nominal_power_db: float = 100.0,
        models: ChannelModels | None = None,
        allow_import: bool = False,
    ) -> None:
        self.env = env
        self.models = models if models is not None else build_all(cfg, allow_import)
        self.cfg = cfg = self.models.cfg  # the profile resolved
        self.medium = medium
        self._reach = getattr(medium, "reach", None)  # optional fast path for unicasts
        self.propagation = self.models.propagation
        self.reception = self.models.reception
        self.mac = self.models.mac
        self.duplex = self.models.duplex
        rec = self.reception
        self._never_lost = isinstance(rec, NoLoss) or (
            isinstance(rec, BernoulliLoss) and rec.p == 0.0
        )
        self._uses_sl = bool(getattr(rec, "uses_source_level", False))
        sl = cfg.source_level_db
        self._sl_offset = 0.0 if sl is None else float(sl) - float(nominal_power_db)
        self._uses_depth = bool(getattr(self.propagation, "uses_depth", False))
        # a plug-in's outputs are checked where they enter; the built-ins' need no check
        self._check_delays = not is_builtin(self.propagation)
        self._check_per = not is_builtin(rec)
        self._check_mac = not is_builtin(self.mac)
        self._depth0 = float(cfg.depth_m)
        self._rng = rng
        self._bitrate = float(cfg.bitrate_bps)  # type: ignore[arg-type]
        self._processing = float(cfg.processing_s)
        self._finite = finite = math.isfinite(self._bitrate)
        self._half_duplex = (not self.duplex.hears_while_sending) and finite
        self._collisions = bool(cfg.collisions) and finite
        self._sensing = bool(self.mac.senses_carrier) and finite
        self._track = self._half_duplex or self._collisions or self._sensing
        # a unicast with nothing to track needs only its one link; the delay of one
        # distance is a plain float division for the constant-speed and no-delay models
        self._unicast_fast = not self._track and self._reach is not None
        prop = self.propagation
        if type(prop) is PropagationDelay:
            speed = prop.speed_m_s
            self._scalar_delay: Callable[[int, int, float], float] = lambda _s, _r, d: d / speed
        elif type(prop) is NoDelay:
            self._scalar_delay = lambda _s, _r, d: 0.0
        else:
            self._scalar_delay = self._model_delay
        self._msg_observers = [o for o in observers if o.wants_messages]
        self._outbox = Mailbox(env)
        self._modems: dict[int, Modem] = {}
        self._disabled: set[int] = set()
        self._counts: dict[str, dict[str, int]] = {name: {} for name in COUNTERS}
        self._sent = self._counts["sent"]  # the two counts of every message, at hand
        self._delivered = self._counts["delivered"]
        self._groups: dict[float, list[tuple[int, int, _Rx]]] = {}
        self._seq = 0
        self._in_flight = 0
        self._tx_free: dict[int, float] = {}  # when each transmitter is next idle
        # carrier sense: packets waiting per modem (message, t_sent, first attempt)
        self._queue: dict[int, deque[tuple[Header, float, float]]] = {}
        # Occupancy, only kept when half-duplex, collisions or carrier sense can happen.
        self._rx: dict[int, list[_Rx]] = {}
        self._tx: dict[int, list[tuple[float, float]]] = {}
        #: called with a receiver's id after each delivery into its inbox (the
        #: simulation's scheduler uses it to wake that UUV's environment)
        self.wake: Callable[[int], None] | None = None
        self._process = env.process(self._run())

    # ----------------------------------------------------------------- public API

    @property
    def sound_speed_m_s(self) -> float:
        """Sound speed of a constant-speed propagation model (m/s); nan for the others."""
        return float(getattr(self.propagation, "speed_m_s", math.nan))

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

    def _learn(self, msg: Header) -> None:
        """A kind sent for the first time: every counter lists it (and the other kinds of
        its protocol's vocabulary, in that order) at 0."""
        for kind in (*getattr(msg, "vocabulary", ()), msg.kind):
            for by_kind in self._counts.values():
                by_kind.setdefault(kind, 0)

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

    def _transmit(self, sender: int, msg: Header) -> None:
        """A send handed over now: ask the MAC when it goes out, then emit it."""
        now = self.env.now
        sent = self._sent
        if msg.kind not in sent:
            self._learn(msg)
        sent[msg.kind] += 1
        if not self._finite:
            self._emit(sender, msg, now, 0.0, 0.0)
            return
        dur = msg.bits / self._bitrate
        start = self.mac.first_attempt(now, self._rng)
        if self._check_mac:
            start = self._checked_time("first_attempt", start, now, True)
        if self._sensing:
            queue = self._queue.get(sender)
            if queue is None:
                queue = self._queue[sender] = deque()
            queue.append((msg, now, start))
            if len(queue) == 1:
                self._attempt_at(sender, max(start, self._tx_free.get(sender, start)))
            return
        # A modem sends one packet at a time: a send made while it is still transmitting
        # starts when the previous packet is out (back-to-back, never overlapping).
        t_tx = max(start, self._tx_free.get(sender, start))
        self._tx_free[sender] = t_tx + dur
        if self._half_duplex:
            self._register_tx(sender, t_tx, t_tx + dur)
        self._emit(sender, msg, now, t_tx - now, dur)

    def _attempt_at(self, sender: int, t: float) -> None:
        """Carrier sense: listen at time ``t`` (now or later) before the head packet."""
        if t <= self.env.now:
            self._attempt(sender)
        else:
            self.env.timeout(t - self.env.now).callbacks.append(lambda _ev: self._attempt(sender))

    def _attempt(self, sender: int) -> None:
        now = self.env.now
        queue = self._queue[sender]
        later = self.mac.retry(now, self._busy_until(sender, now), self._rng)
        if later is not None:
            later = self._checked_time("retry", later, now, False)
            self._attempt_at(sender, later)
            return
        msg, t_sent, _ = queue.popleft()
        dur = msg.bits / self._bitrate
        self._tx_free[sender] = now + dur
        if self._half_duplex:
            self._register_tx(sender, now, now + dur)
        self._emit(sender, msg, t_sent, 0.0, dur)
        if queue:
            self._attempt_at(sender, max(now + dur, queue[0][2]))

    def _checked_time(self, method: str, value: Any, now: float, now_ok: bool) -> float:
        """A MAC's time: a finite number >= now (``first_attempt``) or > now (``retry``)."""
        ok = isinstance(value, numbers.Real) and not isinstance(value, bool)
        t = float(value) if ok else math.nan
        if not (math.isfinite(t) and (t >= now if now_ok else t > now)):
            rule = ">= now" if now_ok else "> now, or None"
            raise ModelOutputError(
                "channel.mac",
                self.cfg.mac,
                f"{method} returned {value!r} at t = {now:g} s: expected a finite time {rule}",
            )
        return t

    def _busy_until(self, uuv: int, t: float) -> float:
        """End of the receptions ``uuv`` hears at ``t`` (``t`` when it hears none)."""
        busy = t
        for rx in self._rx.get(uuv, ()):
            if rx.start <= t < rx.end and rx.end > busy:
                busy = rx.end
        return busy

    def _model_delay(self, sender: int, receiver: int, d: float) -> float:
        """The propagation model's delay of one link, asked as a one-receiver array."""
        ids = np.array([receiver], dtype=np.int64)
        return float(self._delays(sender, ids, np.array([d], dtype=float))[0])

    def _delays(self, sender: int, ids: np.ndarray, dists: np.ndarray) -> np.ndarray:
        """The propagation model's delays, one call for every receiver of a transmission."""
        if self._uses_depth:
            z = self.medium.positions[:, 2]  # type: ignore[attr-defined]
            out = self.propagation.delay(dists, self._depth0 + z[sender], self._depth0 + z[ids])
        else:
            out = self.propagation.delay(dists, None, None)
        if self._check_delays:
            return self._checked(
                "propagation", "delay", out, len(ids), 0.0, math.inf, "finite delays >= 0 s"
            )
        return out

    def _checked(
        self, slot: str, method: str, value: Any, n: int, lo: float, hi: float, rule: str
    ) -> np.ndarray:
        """A plug-in's batch of ``n`` values (one value for all is allowed only for the
        PER) as a float array, or :class:`ModelOutputError` naming the key and the value."""
        name = getattr(self.cfg, slot)
        try:
            arr = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            raise ModelOutputError(
                f"channel.{slot}", name, f"{method} returned {value!r}: expected {rule}"
            ) from None
        if arr.shape != (n,) and not (arr.shape == () and slot == "reception"):
            raise ModelOutputError(
                f"channel.{slot}",
                name,
                f"{method} returned shape {arr.shape} for {n} receivers: expected {n} values",
            )
        bad = ~(np.isfinite(arr) & (arr >= lo) & (arr <= hi))
        if bad.any():
            v = float(arr.flat[int(np.flatnonzero(bad)[0])])
            raise ModelOutputError(
                f"channel.{slot}", name, f"{method} returned {v!r}: expected {rule}"
            )
        return arr

    def _emit(self, sender: int, msg: Header, t_sent: float, lead: float, dur: float) -> None:
        """The packet leaves ``lead`` s from now: occupy the listeners, schedule deliveries."""
        now = self.env.now
        kind = msg.kind
        to = msg.to
        p0 = self.medium.power_db(sender)  # the beacon's physical power, not msg.p0_db
        if to is not None and self._unicast_fast:
            self._emit_unicast(sender, msg, t_sent, lead, dur, p0)
            return
        ids, dists = self.medium.audience(sender, p0)
        modems = self._modems
        if len(ids):
            delays = self._delays(sender, ids, dists)
            pairs = sorted(zip(ids.tolist(), dists.tolist(), delays.tolist(), strict=True))
        else:
            pairs = []
        for r, _, _ in pairs:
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
        lost = self._draw_losses(sender, msg, live)

        if self._track:
            # Every listener is occupied (a unicast too); only the live targets get a delivery.
            lost_of = {p[0]: flag for p, flag in zip(live, lost, strict=True)}
            for r, _, dl in pairs:
                if r in disabled:
                    continue
                start = now + (lead + dl)
                deliver = r in lost_of
                rx = _Rx(r, msg, t_sent, start, start + dur, deliver, deliver and lost_of[r])
                self._register_rx(rx)
                if deliver:
                    self._schedule(rx, lead + dl + dur + self._processing)
        else:
            proc = self._processing
            for (r, _, dl), is_lost in zip(live, lost, strict=True):
                rx = _Rx(r, msg, t_sent, 0.0, 0.0, True, is_lost)
                self._schedule(rx, lead + dl + dur + proc)

    def _emit_unicast(
        self, sender: int, msg: Header, t_sent: float, lead: float, dur: float, p0: float
    ) -> None:
        """:meth:`_emit` for a unicast with no occupancy to track, on plain floats: only
        its one link is asked (:meth:`Medium.reach`, the audience's rule for one pair);
        the same counts, draws and arrival time as the general path."""
        to = msg.to
        d = self._reach(sender, to, p0)  # type: ignore[misc]
        if d is None:
            self._count("unreachable", msg.kind)
            return
        if to not in self._modems:  # every UUV the medium names has a modem
            self.modem(to)
        if to in self._disabled:
            self._count("disabled", msg.kind)
            return
        dl = self._scalar_delay(sender, to, d)
        is_lost = not self._never_lost and self._draw_losses(sender, msg, [(to, d, dl)])[0]
        rx = _Rx(to, msg, t_sent, 0.0, 0.0, True, is_lost)
        self._schedule(rx, lead + dl + dur + self._processing)

    def _draw_losses(
        self, sender: int, msg: Header, live: list[tuple[int, float, float]]
    ) -> list[bool]:
        """One uniform draw per live reception against its packet error rate (none at PER 0)."""
        n = len(live)
        if not n or self._never_lost:
            return [False] * n
        sl = self.medium.power_db(sender) + self._sl_offset if self._uses_sl else math.nan
        dists = np.fromiter((p[1] for p in live), dtype=float, count=n)
        per = self.reception.packet_error_rate(sl, dists, msg.bits)
        if self._check_per:
            per = self._checked(
                "reception", "packet_error_rate", per, n, 0.0, 1.0, "probabilities in [0, 1]"
            )
        else:
            per = np.asarray(per, dtype=float)
        if not np.any(per > 0.0):
            return [False] * n
        return (self._rng.random(n) < per).tolist()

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
            delivered = self._delivered
            delivered[kind] = delivered.get(kind, 0) + 1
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
        deafened = self.duplex.deafened
        for rx in self._rx.get(sender, ()):
            if deafened(rx.start, rx.end, start, end):
                rx.hd = True

    def _register_rx(self, rx: _Rx) -> None:
        """Record an occupancy at its receiver and mark what it overlaps."""
        now = self.env.now
        r = rx.receiver
        if self._half_duplex:
            deafened = self.duplex.deafened
            for ts, te in self._tx.get(r, ()):
                if deafened(rx.start, rx.end, ts, te):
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
