"""Tests of the acoustic channel (model §5) against a tiny fake medium."""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence

import numpy as np
import pytest
import simpy

from uuvnet.acoustics import mac as mac_mod
from uuvnet.acoustics.channel import (
    COUNTERS,
    AcousticChannel,
    BernoulliLoss,
    Medium,
    Modem,
    PropagationDelay,
    mackenzie_sound_speed,
    sound_speed,
)
from uuvnet.acoustics.mailbox import Mailbox
from uuvnet.acoustics.modem import Outbox
from uuvnet.acoustics.registry import build_all
from uuvnet.core.config import ChannelConfig
from uuvnet.core.observe import Observer
from uuvnet.robot.messages import MESSAGE_KINDS, HopCount, Message, Ping, Start


class FakeMedium:
    """Fixed positions and a matrix ``hears[s, r]``: receiver r hears sender s."""

    def __init__(self, positions: Sequence[Sequence[float]], hears: np.ndarray | None = None):
        self.positions = np.asarray(positions, dtype=float)
        n = len(self.positions)
        self.hears = np.ones((n, n), dtype=bool) if hears is None else np.asarray(hears, bool)
        np.fill_diagonal(self.hears, False)
        self.calls: list[tuple[int, float]] = []
        self.reverse = False  # return the audience in descending id order
        self.power = np.full(n, 100.0)  # each beacon's physical P0 (dB)

    def power_db(self, sender: int) -> float:
        return float(self.power[sender])

    def audience(self, sender: int, p0_db: float) -> tuple[np.ndarray, np.ndarray]:
        self.calls.append((sender, p0_db))
        ids = np.flatnonzero(self.hears[sender])
        if self.reverse:
            ids = ids[::-1]
        d = np.linalg.norm(self.positions[ids] - self.positions[sender], axis=1)
        return ids, d


class Log(Observer):
    """Records every delivery the channel reports."""

    wants_messages = True

    def __init__(self) -> None:
        self.rows: list[tuple[float, float, str, int, int]] = []

    def on_message(
        self, t_sent: float, t_arrival: float, kind: str, sender: int, receiver: int
    ) -> None:
        self.rows.append((t_sent, t_arrival, kind, sender, receiver))


def build(
    positions: Sequence[Sequence[float]],
    hears: np.ndarray | None = None,
    seed: int = 0,
    **cfg: object,
) -> tuple[simpy.Environment, AcousticChannel, FakeMedium, Log, list[Modem]]:
    env = simpy.Environment()
    medium = FakeMedium(positions, hears)
    log = Log()
    ch = AcousticChannel(
        env, ChannelConfig(**cfg), medium, np.random.default_rng(seed), observers=[log]
    )
    modems = [ch.modem(i) for i in range(len(medium.positions))]
    return env, ch, medium, log, modems


def at(env: simpy.Environment, t: float, fn: Callable[[], None]) -> None:
    """Call ``fn`` at simulated time ``t`` (a timeout callback, no process)."""
    env.timeout(t - env.now).callbacks.append(lambda _ev: fn())


def hop(sender: int, to: int | None = None, p0: float = 100.0) -> HopCount:
    return HopCount(sender=sender, epoch=0, p0_db=p0, to=to, hops=1)


def ping(sender: int, to: int | None) -> Ping:
    return Ping(sender=sender, epoch=0, p0_db=100.0, to=to, seq=1)


def inbox(m: Modem) -> list[Message]:
    return list(m.inbox.items)


LINE = [[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [0.0, 0.0, 12.0], [30.0, 0.0, 0.0]]


# --------------------------------------------------------------------------- timing


def test_delivery_time_is_distance_over_c_paper_profile() -> None:
    env, ch, _, log, m = build(LINE)
    at(env, 2.0, lambda: m[0].send(hop(0)))
    env.run(until=10)
    got = {r: t_arr for (t_s, t_arr, _, _, r) in log.rows}
    assert {t_s for (t_s, *_rest) in log.rows} == {2.0}
    assert got == {1: 2.0 + 5.0 / 1500.0, 2: 2.0 + 12.0 / 1500.0, 3: 2.0 + 30.0 / 1500.0}
    assert got[3] == pytest.approx(2.02, rel=1e-12)
    assert ch.sound_speed_m_s == 1500.0


def test_delivery_time_with_bitrate_and_processing() -> None:
    env, _, _, log, m = build(LINE, bitrate_bps=1000.0, processing_s=0.25)
    msg = hop(0)
    at(env, 1.5, lambda: m[0].send(msg))
    env.run(until=10)
    for t_s, t_arr, kind, sender, r in log.rows:
        d = float(np.linalg.norm(np.subtract(LINE[r], LINE[0])))
        assert (t_s, kind, sender) == (1.5, "hop_count", 0)
        assert t_arr == 1.5 + (d / 1500.0 + msg.bits / 1000.0 + 0.25)
    row = {r: t for (_, t, _, _, r) in log.rows}
    assert row[1] == pytest.approx(1.5 + 5 / 1500 + msg.bits / 1000 + 0.25, abs=1e-12)
    assert sorted(row) == [1, 2, 3]


def test_mackenzie_speed_drives_the_delay() -> None:
    env, ch, _, log, m = build(LINE, temperature_c=25.0, salinity_ppt=35.0, depth_m=1000.0)
    at(env, 0.0, lambda: m[0].send(hop(0)))
    env.run(until=1)
    assert ch.sound_speed_m_s == pytest.approx(1550.744, abs=5e-4)
    t = {r: t_arr for (_, t_arr, _, _, r) in log.rows}
    assert t[3] == 30.0 / ch.sound_speed_m_s


# --------------------------------------------------------------------------- sound speed


def test_mackenzie_reference_values() -> None:
    # Mackenzie (1981) check value.
    assert mackenzie_sound_speed(25.0, 35.0, 1000.0) == pytest.approx(1550.744, abs=5e-4)
    # Hand evaluation: 1448.96 + 45.91 - 5.304 + 0.2374 = 1489.8034.
    assert mackenzie_sound_speed(10.0, 35.0, 0.0) == pytest.approx(1489.8034, abs=1e-9)
    # T = 0, S = 35, D = 0 leaves the constant term only.
    assert mackenzie_sound_speed(0.0, 35.0, 0.0) == 1448.96
    # Salinity: +1.340 m/s per ppt at 0 C, less 1.025e-2*T per ppt at T.
    c36 = mackenzie_sound_speed(10.0, 36.0, 0.0)
    assert c36 - mackenzie_sound_speed(10.0, 35.0, 0.0) == pytest.approx(1.340 - 0.1025)


def test_sound_speed_selection() -> None:
    assert sound_speed(ChannelConfig()) == 1500.0
    assert sound_speed(ChannelConfig(sound_speed_m_s=1480.0)) == 1480.0
    cfg = ChannelConfig(sound_speed_m_s=None, temperature_c=10.0)
    assert sound_speed(cfg) == pytest.approx(1489.8034)
    # temperature wins over a fixed speed
    assert sound_speed(ChannelConfig(temperature_c=10.0)) == pytest.approx(1489.8034)
    with pytest.raises(ValueError, match="sound_speed_m_s"):
        sound_speed(ChannelConfig(sound_speed_m_s=None))
    assert PropagationDelay(1500.0).delay(150.0) == 0.1
    with pytest.raises(ValueError):
        PropagationDelay(0.0)
    # the channel's delays come from its PropagationDelay, nothing computed inline
    env, ch, _, log, m = build(LINE, sound_speed_m_s=1480.0)
    assert isinstance(ch.propagation, PropagationDelay) and ch.propagation.speed_m_s == 1480.0
    models = build_all(ChannelConfig(sound_speed_m_s=1480.0))
    models.propagation = PropagationDelay(740.0)  # the model object it is given
    env, log = simpy.Environment(), Log()
    ch = AcousticChannel(
        env, models.cfg, FakeMedium(LINE), np.random.default_rng(0), [log], models=models
    )
    assert ch.propagation is models.propagation
    at(env, 0.0, lambda: ch.modem(0).send(hop(0)))
    env.run(until=1)
    assert {r: t for (_, t, _, _, r) in log.rows}[3] == PropagationDelay(740.0).delay(30.0)


# --------------------------------------------------------------------------- audience, unicast


def test_only_the_audience_receives() -> None:
    hears = np.ones((4, 4), bool)
    hears[0, 2] = False  # u2 cannot hear u0 (blocked line of sight, out of range...)
    env, ch, medium, log, m = build(LINE, hears)
    medium.power[0] = 110.0
    at(env, 0.0, lambda: m[0].send(hop(0, p0=95.0)))  # the field is information only
    env.run(until=1)
    assert [type(x) for x in inbox(m[1])] == [HopCount]
    assert inbox(m[2]) == [] and inbox(m[0]) == []
    assert len(inbox(m[3])) == 1
    assert medium.calls == [(0, 110.0)]  # the sender's physical power, not msg.p0_db
    assert ch.stats()["delivered"]["hop_count"] == 2
    assert ch.stats()["sent"]["hop_count"] == 1


def test_unicast_only_to_addressee() -> None:
    env, ch, _, log, m = build(LINE)
    at(env, 0.0, lambda: m[0].send(ping(0, to=2)))
    env.run(until=1)
    assert [len(inbox(x)) for x in m] == [0, 0, 1, 0]
    assert [r for (*_x, r) in log.rows] == [2]
    s = ch.stats()
    assert s["sent"]["ping"] == 1 and s["delivered"]["ping"] == 1


def test_unicast_to_addressee_outside_audience_is_unreachable() -> None:
    hears = np.ones((4, 4), bool)
    hears[0, 3] = False
    env, ch, _, log, m = build(LINE, hears)
    at(env, 0.0, lambda: m[0].send(ping(0, to=3)))
    at(env, 0.0, lambda: m[0].send(ping(0, to=0)))  # to itself: never in its audience
    env.run(until=1)
    assert all(inbox(x) == [] for x in m) and log.rows == []
    s = ch.stats()
    assert s["unreachable"]["ping"] == 2 and s["delivered"]["ping"] == 0
    assert s["lost"]["ping"] == 0


def test_modem_rejects_a_foreign_sender() -> None:
    _, _, _, _, m = build(LINE)
    with pytest.raises(ValueError, match="cannot send"):
        m[1].send(hop(0))


# --------------------------------------------------------------------------- loss


def test_loss_probability_binomial() -> None:
    n_msgs, p = 2000, 0.3
    pos = [[0.0, 0.0, 0.0]] + [[float(i), 0.0, 0.0] for i in range(1, 6)]
    env, ch, _, log, m = build(pos, loss_probability=p, seed=7)
    for k in range(n_msgs):
        at(env, 0.1 * k, lambda: m[0].send(hop(0)))
    env.run(until=0.1 * n_msgs + 1)
    s = ch.stats()
    n = n_msgs * 5
    delivered, lost = s["delivered"]["hop_count"], s["lost"]["hop_count"]
    assert delivered + lost == n and ch.in_flight == 0
    sigma = math.sqrt(n * p * (1 - p))
    assert abs(delivered - n * (1 - p)) < 4 * sigma
    assert delivered == len(log.rows) == sum(len(inbox(x)) for x in m)
    # every receiver gets its own independent draw
    per = np.bincount([r for (*_x, r) in log.rows], minlength=6)[1:]
    assert np.all(np.abs(per - n_msgs * (1 - p)) < 4 * math.sqrt(n_msgs * p * (1 - p)))


def test_bernoulli_loss_edges() -> None:
    rng = np.random.default_rng(0)
    assert BernoulliLoss(0.0, rng).draw(3) == [False] * 3
    assert BernoulliLoss(1.0, rng).draw(3) == [True] * 3
    with pytest.raises(ValueError):
        BernoulliLoss(1.5, rng)


# --------------------------------------------------------------------------- collisions

# u0 and u1 are 150 m either side of u2 (0.1 s); u0 and u1 cannot hear each other.
PAIR = [[-150.0, 0.0, 0.0], [150.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
PAIR_HEARS = np.array([[0, 0, 1], [0, 0, 1], [1, 1, 0]], bool)
# u0 and u1 150 m apart: 0.1 s of flight.
DUO = [[0.0, 0.0, 0.0], [150.0, 0.0, 0.0]]
BITRATE = 1000.0  # a HopCount with hops=1 and no path is 64 + 8 + 16 = 88 bits: 0.088 s


def test_simultaneous_equidistant_senders_collide() -> None:
    env, ch, _, log, m = build(PAIR, PAIR_HEARS, bitrate_bps=BITRATE, collisions=True)
    at(env, 1.0, lambda: m[0].send(hop(0)))
    at(env, 1.0, lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert inbox(m[2]) == [] and log.rows == []
    s = ch.stats()
    assert s["collided"]["hop_count"] == 2 and s["delivered"]["hop_count"] == 0


def test_separated_receptions_both_delivered() -> None:
    dur = hop(0).bits / BITRATE
    env, ch, _, log, m = build(PAIR, PAIR_HEARS, bitrate_bps=BITRATE, collisions=True)
    at(env, 1.0, lambda: m[0].send(hop(0)))
    at(env, 1.0 + dur + 1e-3, lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert [x.sender for x in inbox(m[2])] == [0, 1]
    assert ch.stats()["collided"]["hop_count"] == 0


def test_touching_receptions_do_not_collide() -> None:
    # Binary-exact times: 187.5 m at 1500 m/s = 0.125 s; 88 bits at 704 bit/s = 0.125 s.
    # u0's reception at u2 is [1.125, 1.25]; u1 sends at 1.125, its reception is [1.25, 1.375].
    pos = [[-187.5, 0.0, 0.0], [187.5, 0.0, 0.0], [0.0, 0.0, 0.0]]
    assert hop(0).bits / 704.0 == 0.125
    env, ch, _, _, m = build(pos, PAIR_HEARS, bitrate_bps=704.0, collisions=True)
    at(env, 1.0, lambda: m[0].send(hop(0)))
    at(env, 1.125, lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert len(inbox(m[2])) == 2 and ch.stats()["collided"]["hop_count"] == 0
    # one ulp earlier and they overlap
    env, ch, _, _, m = build(pos, PAIR_HEARS, bitrate_bps=704.0, collisions=True)
    at(env, 1.0, lambda: m[0].send(hop(0)))
    at(env, math.nextafter(1.125, 0.0), lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert inbox(m[2]) == [] and ch.stats()["collided"]["hop_count"] == 2


def test_partial_overlap_collides_and_collisions_can_be_off() -> None:
    dur = hop(0).bits / BITRATE
    for collisions, expect in ((True, 0), (False, 2)):
        env, ch, _, _, m = build(PAIR, PAIR_HEARS, bitrate_bps=BITRATE, collisions=collisions)
        at(env, 1.0, lambda m=m: m[0].send(hop(0)))
        at(env, 1.0 + 0.9 * dur, lambda m=m: m[1].send(hop(1)))
        env.run(until=5)
        assert len(inbox(m[2])) == expect
        assert ch.stats()["collided"]["hop_count"] == 2 - expect


def test_infinite_bitrate_never_collides() -> None:
    env, ch, _, _, m = build(PAIR, PAIR_HEARS, collisions=True, half_duplex=True)
    at(env, 1.0, lambda: m[0].send(hop(0)))
    at(env, 1.0, lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert len(inbox(m[2])) == 2
    assert ch.stats()["collided"]["hop_count"] == 0


def test_unicast_occupies_the_medium_at_every_listener() -> None:
    # u3 sits next to u2; u0 unicasts to u3 while u1 broadcasts, both reach u2 and u3 at once.
    pos = [*PAIR, [0.0, 0.0, 0.0]]
    hears = np.array([[0, 0, 1, 1], [0, 0, 1, 1], [1, 1, 0, 1], [1, 1, 1, 0]], bool)
    env, ch, _, _, m = build(pos, hears, bitrate_bps=BITRATE, collisions=True)
    at(env, 1.0, lambda: m[0].send(ping(0, to=3)))
    at(env, 1.0, lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert inbox(m[2]) == [] and inbox(m[3]) == []
    s = ch.stats()
    # the broadcast fails at u2 (hit by the unicast addressed to u3) and at u3
    assert s["collided"] == {**dict.fromkeys(MESSAGE_KINDS, 0), "hop_count": 2, "ping": 1}


def test_back_to_back_sends_are_serialised_not_collided() -> None:
    """A modem sends one packet at a time: a second send waits for the first to be out."""
    env, ch, _, log, m = build(DUO, bitrate_bps=BITRATE, collisions=True, half_duplex=True)
    first, second = hop(0), ping(0, to=1)
    at(env, 1.0, lambda: (m[0].send(first), m[0].send(second)))
    env.run(until=5)
    assert inbox(m[1]) == [first, second]
    d1, d2 = first.bits / BITRATE, second.bits / BITRATE
    (ts1, ta1, *_a), (ts2, ta2, *_b) = log.rows
    assert ts1 == ts2 == 1.0  # t_sent is when send() was called
    assert ta1 == 1.0 + (150.0 / 1500.0 + d1)
    assert ta2 == pytest.approx(1.0 + d1 + 150.0 / 1500.0 + d2, abs=1e-12)
    assert ch.stats()["collided"] == dict.fromkeys(MESSAGE_KINDS, 0)


@pytest.mark.parametrize("fifo", [False, True])
def test_the_modems_queue_sends_the_protocol_before_probes(fifo, monkeypatch) -> None:
    """Three sends at once (a hop count, a probe, a start): the first goes on the air at
    once, and of the two that wait, the start (a protocol message) goes before the
    probe (Header.priority), though the probe was handed over first. Negative control: a
    queue that ignores priorities sends them in the order handed over."""
    if fifo:
        monkeypatch.setattr(mac_mod, "_next", lambda queue, now: 0)
    env, ch, _, _, m = build(DUO, bitrate_bps=BITRATE)
    first, probe, start = hop(0), ping(0, to=1), Start(sender=0, epoch=0, p0_db=100.0)
    assert (probe.priority, start.priority) == (1, 0)
    at(env, 1.0, lambda: (m[0].send(first), m[0].send(probe), m[0].send(start)))
    env.run(until=5)
    assert inbox(m[1]) == ([first, probe, start] if fifo else [first, start, probe])


# --------------------------------------------------------------------------- half-duplex


@pytest.mark.parametrize(
    ("t1", "half_duplex", "u1_gets"),
    [
        (1.15, True, 0),  # u1 transmits [1.15, 1.238] while receiving [1.1, 1.188]
        (1.05, True, 0),  # u1 starts transmitting before the reception starts
        (1.20, True, 1),  # u1 transmits after the reception has ended
        (1.15, False, 1),  # full duplex
    ],
)
def test_half_duplex(t1: float, half_duplex: bool, u1_gets: int) -> None:
    env, ch, _, _, m = build(DUO, bitrate_bps=BITRATE, half_duplex=half_duplex)
    at(env, 1.0, lambda: m[0].send(hop(0)))
    at(env, t1, lambda: m[1].send(hop(1)))
    env.run(until=5)
    assert len(inbox(m[1])) == u1_gets
    assert len(inbox(m[0])) == 1  # u1's message reaches u0 after u0's transmission ended
    s = ch.stats()
    assert s["half_duplex"]["hop_count"] == 1 - u1_gets
    assert s["collided"]["hop_count"] == 0


# --------------------------------------------------------------------------- stats, modems


def test_stats_by_kind_and_stable_json() -> None:
    env, ch, _, _, m = build(LINE)
    assert ch.stats() == {name: {} for name in COUNTERS}  # no kind before a send
    at(env, 0.0, lambda: m[0].send(hop(0)))
    at(env, 0.5, lambda: m[1].send(ping(1, to=2)))
    at(env, 0.7, lambda: m[3].send(Start(sender=3, epoch=0, p0_db=100.0)))
    env.run(until=1)
    s = ch.stats()
    assert s["sent"] == {**dict.fromkeys(MESSAGE_KINDS, 0), "hop_count": 1, "ping": 1, "start": 1}
    assert s["delivered"]["hop_count"] == 3
    assert s["delivered"]["ping"] == 1
    assert s["delivered"]["start"] == 3
    assert json.loads(json.dumps(s)) == s
    # the first message lists its protocol's every kind (at 0) under every counter
    for by_kind in s.values():
        assert list(by_kind) == list(MESSAGE_KINDS)
    s["sent"]["ping"] = 99  # a copy
    assert ch.stats()["sent"]["ping"] == 1


def test_disabled_modem_neither_sends_nor_receives() -> None:
    env, ch, _, log, m = build(LINE)
    ch.disable(2)
    assert not m[2].enabled and ch.is_disabled(2)
    at(env, 0.0, lambda: m[2].send(hop(2)))  # dead: nothing goes out
    at(env, 0.1, lambda: m[0].send(hop(0)))
    at(env, 0.2, lambda: m[0].send(ping(0, to=2)))
    env.run(until=1)
    assert inbox(m[2]) == []
    assert len(inbox(m[1])) == 1 and len(inbox(m[3])) == 1 and inbox(m[0]) == []
    s = ch.stats()
    assert s["sent"]["hop_count"] == 1  # only u0's
    assert s["disabled"]["hop_count"] == 1 and s["disabled"]["ping"] == 1
    assert all(r != 2 and sender != 2 for (*_x, sender, r) in log.rows)
    assert ch.modem(2) is m[2]


def test_disabled_while_in_flight() -> None:
    env, ch, _, _, m = build(LINE)
    at(env, 0.0, lambda: m[0].send(hop(0)))  # reaches u3 at 0.02 s
    at(env, 0.01, lambda: ch.disable(3))
    env.run(until=0.015)
    assert ch.in_flight == 1
    env.run(until=1)
    assert inbox(m[3]) == [] and ch.in_flight == 0
    assert ch.stats()["disabled"]["hop_count"] == 1
    assert ch.stats()["delivered"]["hop_count"] == 2


def test_in_flight_counts_scheduled_deliveries() -> None:
    env, ch, _, _, m = build(LINE)
    at(env, 0.0, lambda: m[0].send(hop(0)))
    env.run(until=1e-9)
    assert ch.in_flight == 3
    env.run(until=12.5 / 1500.0)  # u1 (5 m) and u2 (12 m) are done, u3 (30 m) is not
    assert ch.in_flight == 1
    env.run(until=1)
    assert ch.in_flight == 0


def sealed_build(positions: Sequence[Sequence[float]]):
    """The simulation's wiring: one environment; every modem has its own outbox, drained
    at the instant of the send, and no inbox: deliveries go to a sink on truth's side
    (the simulation's is that UUV's driver shell). Returns env, channel, medium, modems,
    what each sink got (time, message), and ``send(i, msg)``."""
    env = simpy.Environment()
    medium = FakeMedium(positions)
    ch = AcousticChannel(env, ChannelConfig(), medium, np.random.default_rng(0))
    modems: list[Modem] = []
    got: list[list[tuple[float, Message]]] = []
    for i in range(len(positions)):
        modems.append(Modem(i, None, Outbox()))
        got.append([])
        ch.attach(modems[-1], lambda msg, box=got[-1]: box.append((env.now, msg)))

    def send(i: int, msg: Message) -> None:
        modems[i].send(msg)
        ch.drain(modems[i]._outbox)

    return env, ch, medium, modems, got, send


def test_sealed_modems_deliver_at_distance_over_c() -> None:
    env, ch, _, m, got, send = sealed_build(LINE)
    env.timeout(0.25).callbacks.append(lambda _ev: send(0, hop(0)))
    env.run(until=1.0)
    for r in (1, 2, 3):
        ((_, msg),) = got[r]
        assert msg.sender == 0
    assert got[0] == [] and ch.stats()["delivered"]["hop_count"] == 3
    # the arrival times, at distance over c plus the modem's processing time
    ((t3, _),) = got[3]
    assert t3 == pytest.approx(0.25 + 30.0 / 1500.0 + ChannelConfig().processing_s)


def test_a_sealed_modem_reaches_no_channel_medium_or_other_modem(walk) -> None:
    env, ch, medium, m, _, send = sealed_build(LINE)
    seen: list[list[object]] = []
    env.timeout(0.0).callbacks.append(lambda _ev: send(1, hop(1)))

    def walk_mid_flight(_ev: simpy.Event) -> None:  # truth's side, not reachable from u1
        assert ch.in_flight > 0
        seen.append(walk(m[1]))

    env.timeout(1e-3).callbacks.append(walk_mid_flight)
    env.run(until=1.0)
    (objs,) = seen
    assert any(o is m[1]._outbox for o in objs)  # the walk did go through its handles
    for obj in objs:
        assert not isinstance(obj, AcousticChannel | FakeMedium | simpy.Environment)
        assert not (isinstance(obj, Modem) and obj is not m[1])
        assert not isinstance(obj, Mailbox)
        assert not (isinstance(obj, Outbox) and obj is not m[1]._outbox)
    assert isinstance(medium, Medium)


def test_the_walk_finds_the_channel_behind_a_shared_outbox(walk) -> None:
    """Negative control: a standalone channel's modems share one outgoing Mailbox, whose
    waiting reader is the channel's process; one level down it looks clean, the walk
    finds the channel (why a simulation gives every modem its own Outbox)."""
    env, ch, medium, _, m = build(LINE)
    env.run(until=0.1)
    shallow = [getattr(m[0], name) for name in Modem.__slots__]
    assert ch not in shallow and medium not in shallow
    objs = walk(m[0])
    assert any(o is ch for o in objs) and any(o is medium for o in objs)


def test_observers_without_wants_messages_are_not_called() -> None:
    class Quiet(Observer):
        def on_message(self, *args: object) -> None:
            raise AssertionError("not asked for")

    env = simpy.Environment()
    ch = AcousticChannel(
        env, ChannelConfig(), FakeMedium(LINE), np.random.default_rng(0), observers=[Quiet()]
    )
    at(env, 0.0, lambda: ch.modem(0).send(hop(0)))
    env.run(until=1)
    assert ch.stats()["delivered"]["hop_count"] == 3


# --------------------------------------------------------------------------- determinism


def test_equal_time_deliveries_in_receiver_id_order() -> None:
    # u1..u4 on a sphere of radius 15 around u0: all arrivals coincide.
    pos = [[0.0, 0, 0], [15.0, 0, 0], [0, 15.0, 0], [0, 0, 15.0], [-15.0, 0, 0]]
    env, _, medium, log, m = build(pos)
    medium.reverse = True  # the world may list the audience in any order
    at(env, 0.0, lambda: m[0].send(hop(0)))
    env.run(until=1)
    assert [r for (*_x, r) in log.rows] == [1, 2, 3, 4]
    assert len({t for (_, t, *_x) in log.rows}) == 1


def test_equal_time_deliveries_across_sends_ordered_by_receiver() -> None:
    # u0 and u1 are each 30 m from u2 and u3; they send at the same time, u1 first.
    pos = [[0.0, 0, 0], [60.0, 0, 0], [30.0, 0, 0], [30.0, 0, 0]]
    hears = np.array([[0, 0, 1, 1], [0, 0, 1, 1], [1, 1, 0, 0], [1, 1, 0, 0]], bool)
    env, _, _, log, m = build(pos, hears)
    at(env, 0.0, lambda: m[1].send(hop(1)))
    at(env, 0.0, lambda: m[0].send(hop(0)))
    env.run(until=1)
    assert [(s, r) for (_, _, _, s, r) in log.rows] == [(1, 2), (0, 2), (1, 3), (0, 3)]


def _random_run(seed: int) -> tuple[list[tuple[float, float, str, int, int]], dict]:
    rng = np.random.default_rng(123)  # the same geometry and traffic for every seed
    pos = rng.uniform(0, 300, size=(12, 3))
    hears = rng.random((12, 12)) < 0.6
    cfg = dict(loss_probability=0.2, bitrate_bps=2000.0, collisions=True, half_duplex=True)
    env, ch, _, log, m = build(pos, hears, seed=seed, **cfg)
    for _ in range(300):
        s = int(rng.integers(12))
        to = int(rng.integers(12)) if rng.random() < 0.5 else None
        t = float(rng.uniform(0, 20))
        at(env, t, lambda s=s, to=to: m[s].send(ping(s, to) if to is not None else hop(s)))
    env.run(until=30)
    return log.rows, ch.stats()


def test_same_seed_same_run() -> None:
    rows_a, stats_a = _random_run(5)
    rows_b, stats_b = _random_run(5)
    rows_c, stats_c = _random_run(6)
    assert rows_a == rows_b and stats_a == stats_b
    assert rows_a != rows_c  # the loss draws depend on the seed
    # every unicast (all pings here) ends in exactly one counter
    fates = [stats_a[c]["ping"] for c in COUNTERS if c != "sent"]
    assert sum(fates) == stats_a["sent"]["ping"] > 0
    assert all(stats_a[c]["hop_count"] + stats_a[c]["ping"] > 0 for c in COUNTERS[:5])


# --------------------------------------------------------------------------- unicast path


class ReachMedium(FakeMedium):
    """A FakeMedium that also answers one link (the channel's unicast fast path)."""

    def reach(self, sender: int, receiver: int, p0_db: float) -> float | None:
        if receiver == sender or not self.hears[sender, receiver]:
            return None
        return float(np.linalg.norm(self.positions[receiver] - self.positions[sender]))


def _unicast_run(medium: FakeMedium, cfg: dict, seed: int = 3) -> tuple[list, dict]:
    """Random unicasts and broadcasts among 6 UUVs (one of them dead); the deliveries
    and counters they produce."""
    env = simpy.Environment()
    log = Log()
    ch = AcousticChannel(
        env, ChannelConfig(**cfg), medium, np.random.default_rng(seed), observers=[log]
    )
    modems = [ch.modem(i) for i in range(6)]
    plan = np.random.default_rng(11)
    for k in range(120):
        s = int(plan.integers(6))
        to = int(plan.integers(6))
        msg = ping(s, None if to == s else to) if k % 5 else hop(s)
        at(env, 0.05 * k, lambda m=modems[s], msg=msg: m.send(msg))
    at(env, 2.0, lambda: ch.disable(4))
    env.run(until=20)
    return log.rows, ch.stats()


@pytest.mark.parametrize(
    "cfg",
    [
        {},
        {"loss_probability": 0.4},
        {"profile": "ideal"},
        {"processing_s": 0.01, "temperature_c": 12.0},
        {"propagation": "sound_speed_profile", "sound_speed_profile": [[0, 1500], [50, 1470]]},
    ],
)
def test_unicast_fast_path_equals_the_audience_rule(cfg: dict) -> None:
    """A medium answering ``reach`` (one link) gives exactly the deliveries, arrival
    times, loss draws and counters of one asked for the whole audience."""
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 40, (6, 3))
    hears = rng.random((6, 6)) < 0.7
    slow = _unicast_run(FakeMedium(pos, hears), cfg)
    fast = _unicast_run(ReachMedium(pos, hears), cfg)
    assert slow == fast
    rows, stats = fast
    assert stats["unreachable"]["ping"] > 0 and stats["disabled"]["ping"] > 0
    assert sum(stats["delivered"].values()) == len(rows) > 50


def test_unicast_fast_path_comparison_catches_a_wrong_delay(monkeypatch) -> None:
    """Negative control: a planted 1 % error in the one-link delay is seen."""
    rng = np.random.default_rng(5)
    pos = rng.uniform(0, 40, (6, 3))
    hears = rng.random((6, 6)) < 0.7
    slow = _unicast_run(FakeMedium(pos, hears), {})
    real = AcousticChannel.__init__

    def planted(self, *a, **k):
        real(self, *a, **k)
        self._delays.scalar = lambda d: d / 1485.0

    monkeypatch.setattr(AcousticChannel, "__init__", planted)
    fast = _unicast_run(ReachMedium(pos, hears), {})
    assert slow[1] == fast[1]  # the same counts ...
    assert slow[0] != fast[0]  # ... but not the same arrival times
