"""Acoustic channel (model §5): who hears a message, when it arrives, and whether it survives.

The channel is composed as ns-3's UAN is (docs/channel.md). It reads a message's header
only (:mod:`uuvnet.acoustics.header`: sender, addressee, kind, size), asks the
:class:`Medium` (the world) who can hear the sender and the propagation model
(:mod:`uuvnet.acoustics.propagation`, ``GetDelay``) how long sound takes, and schedules one
reception per listener, delivered at

    t_arrival = t_sent + (lead + delay(d) + bits / bitrate + processing_s)

(``bits / bitrate`` is 0 for an infinite bitrate). The reception model, ns-3's PHY
(:mod:`uuvnet.acoustics.reception`: none, Bernoulli, or the link budget SNR -> BER -> PER
with an ambient-noise model of :mod:`uuvnet.acoustics.noise`), decides losses. The
medium-access model (:mod:`uuvnet.acoustics.mac`) decides when a packet goes out
(``lead``; a carrier-sensing modem's waiting packets are its
:class:`~uuvnet.acoustics.mac.SendQueue`). Each modem's transducer
(:mod:`uuvnet.acoustics.transducer`, with the duplex rule of :mod:`uuvnet.acoustics.duplex`)
owns its occupancy: with a finite bitrate a modem is on the air during ``[t_tx, t_tx +
bits / bitrate]`` (``t_tx = t_sent + lead``: sends of one modem go back to back) and a
reception occupies the receiver during ``[t_tx + delay, t_tx + delay + bits / bitrate]``;
two overlapping receptions at one receiver both fail (``collisions``) and a reception that
the duplex rule deafens fails (``half_duplex``). Intervals that only touch do not overlap,
so with an infinite bitrate (zero durations) nothing ever collides. The models are chosen
by name in the scenario (:mod:`uuvnet.acoustics.registry`,
:mod:`uuvnet.acoustics.profiles`) and declare what the channel may skip (``never_loses``,
``scalar_delay``, ``uses_source_level``, ``uses_depth``); a plug-in that declares nothing
optional takes the general path.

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
from collections.abc import Callable, Generator, Sequence
from typing import Any, Protocol, runtime_checkable

import numpy as np
import simpy

from uuvnet.acoustics.header import Header
from uuvnet.acoustics.mailbox import Mailbox
from uuvnet.acoustics.modem import Modem, Outbox
from uuvnet.acoustics.propagation import PropagationDelay, mackenzie_sound_speed, sound_speed
from uuvnet.acoustics.reception import BernoulliLoss
from uuvnet.acoustics.registry import ChannelModels, build_all
from uuvnet.acoustics.transducer import Reception, Transducers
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

#: A link of one transmission: (receiver, distance m, propagation delay s).
Link = tuple[int, float, float]


# --------------------------------------------------------------------------- medium


@runtime_checkable
class Medium(Protocol):
    """Who can hear a sender now, and how loud it is; implemented by the world.

    A medium whose propagation model needs depths also has ``positions`` (N, 3), NED
    (z down, m below the plane at ``channel.depth_m``). A medium may also have
    ``reach(sender, receiver, p0_db) -> distance | None``, the audience's rule for one
    pair (the channel's fast path for a unicast when it tracks no occupancy).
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


# --------------------------------------------------------------------------- channel


class AcousticChannel:
    """Schedules acoustic deliveries between modems (model §5).

    Who hears a message is asked of the ``medium`` when the packet goes out, with the
    positions the world holds then: UUVs move at <= 2 m/s and sound at ~1500 m/s, so
    motion during the flight (< 2 cm over 14 m) is neglected. Each reception ends under
    exactly one counter, by precedence ``disabled`` > ``half_duplex`` > ``collided`` >
    ``lost`` > ``delivered``; a unicast with no addressee in the audience counts under
    ``unreachable``. The source level of a sender is ``channel.source_level_db +
    medium.power_db(sender) - nominal_power_db``, or ``medium.power_db(sender)`` when
    ``source_level_db`` is unset. ``allow_import``: honour import paths in ``cfg``
    (docs/channel.md, "User models and trust").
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
        self.models = models = models if models is not None else build_all(cfg, allow_import)
        self.cfg = cfg = models.cfg  # the profile resolved
        self.medium = medium
        self._reach = getattr(medium, "reach", None)  # optional fast path for unicasts
        self.propagation, self.reception = models.propagation, models.reception
        self.mac, self.duplex = models.mac, models.duplex
        self._processing = float(cfg.processing_s)
        self._finite = finite = math.isfinite(float(cfg.bitrate_bps))  # type: ignore[arg-type]
        # the models at work; a plug-in's outputs are checked where they enter
        self._delays = models.propagation_at_work(medium)
        self._phy = models.reception_at_work(rng, nominal_power_db)
        self._never_lost = self._phy.never_loses  # declared by the model: no call, no draw
        half_duplex = (not self.duplex.hears_while_sending) and finite
        collisions = bool(cfg.collisions) and finite
        # Occupancy (each modem's transducer), only kept when half-duplex, collisions or
        # carrier sense can happen; a unicast with none to keep needs only its one link.
        self._track = half_duplex or collisions or (bool(self.mac.senses_carrier) and finite)
        self._transducers = Transducers(self.duplex.deafened if half_duplex else None, collisions)
        self._mac = models.mac_at_work(env, rng, self._transducers, self._emit)
        self._unicast_fast = not self._track and self._reach is not None
        self._msg_observers = [o for o in observers if o.wants_messages]
        self._outbox = Mailbox(env)
        self._modems: dict[int, Modem] = {}
        self._disabled: set[int] = set()
        self._counts: dict[str, dict[str, int]] = {name: {} for name in COUNTERS}
        self._sent = self._counts["sent"]  # the two counts of every message, at hand
        self._delivered = self._counts["delivered"]
        self._groups: dict[float, list[tuple[int, int, Reception]]] = {}
        self._seq = 0
        self._in_flight = 0
        # where each receiver's deliveries go: its modem's inbox (a channel used on its
        # own), or what the simulation attached (that UUV's driver shell)
        self._sinks: dict[int, Callable[[Header], None]] = {}
        self._process = None  # the channel's own process, when it makes the modems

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
            if self._process is None:
                self._process = self.env.process(self._run())
            m = Modem(uuv_id, Mailbox(self.env), self._outbox)
            m.enabled = uuv_id not in self._disabled
            self._modems[uuv_id] = m
            self._sinks[uuv_id] = m.inbox.put
        return m

    def attach(self, modem: Modem, sink: Callable[[Header], None]) -> None:
        """Register a modem made elsewhere (its own :class:`Outbox`, drained through
        :meth:`drain`); ``sink(msg)`` takes each message delivered to it."""
        if modem.uuv_id in self._modems:
            raise ValueError(f"u{modem.uuv_id} already has a modem")
        modem.enabled = modem.uuv_id not in self._disabled
        self._modems[modem.uuv_id] = modem
        self._sinks[modem.uuv_id] = sink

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
        """A kind sent for the first time: each counter lists its vocabulary, then it, at 0."""
        for kind in (*getattr(msg, "vocabulary", ()), msg.kind):
            for by_kind in self._counts.values():
                by_kind.setdefault(kind, 0)

    def _count(self, counter: str, kind: str, n: int = 1) -> None:
        self._counts[counter][kind] += n  # every kind counted was sent, hence listed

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
        """A send handed over now: count it; the MAC decides when it goes out (a packet
        has no duration and goes out at once with an infinite bitrate)."""
        sent = self._sent
        if msg.kind not in sent:
            self._learn(msg)
        sent[msg.kind] += 1
        if self._finite:
            self._mac.hand_over(sender, msg)
        else:
            self._emit(sender, msg, self.env.now, 0.0, 0.0)

    def _emit(self, sender: int, msg: Header, t_sent: float, dur: float, lead: float) -> None:
        """On the air ``lead`` s from now for ``dur`` s: occupy the listeners, deliver."""
        now = self.env.now
        to = msg.to
        p0 = self.medium.power_db(sender)  # the beacon's physical power, never a message's
        if to is None or not self._unicast_fast:
            links = self._audience(sender, p0)
            targets = links if to is None else [p for p in links if p[0] == to]
        else:  # nothing to occupy: the addressee's link is all a unicast needs
            links = targets = self._link(sender, to, p0)
        modems = self._modems
        for r, _, _ in links:
            if r not in modems:  # every UUV the medium names has a modem
                self.modem(r)
        if to is not None and not targets:
            self._count("unreachable", msg.kind)
        disabled = self._disabled
        live = targets
        if disabled:
            live = [p for p in targets if p[0] not in disabled]
            if len(live) < len(targets):
                self._count("disabled", msg.kind, len(targets) - len(live))
        # the receivers whose reception is lost (the PHY's draws; none for a lossless model)
        lost = self._phy.losses(p0, msg, live) if live and not self._never_lost else ()
        proc = self._processing
        if self._track:  # every listener is occupied (a unicast too), the live targets served
            transducers = self._transducers
            for r, _, dl in links:
                if r not in disabled:
                    start = now + (lead + dl)
                    deliver = to is None or r == to
                    rx = Reception(r, msg, t_sent, start, start + dur, deliver, r in lost)
                    transducers[r].receive(rx, now)
                    if deliver:
                        self._schedule(rx, lead + dl + dur + proc)
        else:
            for r, _, dl in live:
                rx = Reception(r, msg, t_sent, 0.0, 0.0, True, r in lost)
                self._schedule(rx, lead + dl + dur + proc)

    def _audience(self, sender: int, p0: float) -> list[Link]:
        """Every listener of ``sender`` now by receiver id, with its delay (one model call)."""
        ids, dists = self.medium.audience(sender, p0)
        if not len(ids):
            return []
        delays = self._delays.batch(sender, ids, dists)
        return sorted(zip(ids.tolist(), dists.tolist(), delays.tolist(), strict=True))

    def _link(self, sender: int, to: int, p0: float) -> list[Link]:
        """The addressee's link alone, on floats (``Medium.reach``), or none; a dead one's
        delay is not asked (it is never used)."""
        d = self._reach(sender, to, p0)  # type: ignore[misc]
        if d is None:
            return []
        if to in self._disabled:
            return [(to, d, math.nan)]
        one = self._delays.scalar  # a link's delay on floats, when the model declares one
        return [(to, d, one(d) if one is not None else self._delays.one(sender, to, d))]

    def _schedule(self, rx: Reception, delay: float) -> None:
        """One delivery ``delay`` from now; one Timeout per distinct arrival time."""
        t_arr = self.env.now + delay  # the same float the Timeout is keyed on
        group = self._groups.get(t_arr)
        if group is None:
            group = self._groups[t_arr] = []
            self.env.timeout(delay, t_arr).callbacks.append(self._arrive)
        self._seq += 1
        group.append((rx.receiver, self._seq, rx))
        self._in_flight += 1

    def _arrive(self, entry: simpy.Event) -> None:
        group = self._groups.pop(entry._value)  # its arrival time (no property call)
        if len(group) > 1:
            group.sort(key=_group_key)
        for _, _, rx in group:
            self._resolve(rx)

    def _resolve(self, rx: Reception) -> None:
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
            self._sinks[r](msg)
            delivered = self._delivered
            delivered[kind] = delivered.get(kind, 0) + 1
            if self._msg_observers:
                t = self.env.now
                for obs in self._msg_observers:
                    obs.on_message(rx.t_sent, t, kind, msg.sender, r)


def _group_key(item: tuple[int, int, Reception]) -> tuple[int, int]:
    return item[0], item[1]
