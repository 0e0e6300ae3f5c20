"""A modem's transducer owns its occupancy (uuvnet.acoustics.transducer): back-to-back
transmissions, collisions between overlapping receptions, half-duplex deafening and the
carrier a MAC senses, each worked by hand, with planted wrong rules as negative controls."""

from __future__ import annotations

import numpy as np
import pytest
import simpy

from uuvnet.acoustics.channel import AcousticChannel
from uuvnet.acoustics.duplex import HalfDuplex
from uuvnet.acoustics.transducer import Reception, Transducer, Transducers
from uuvnet.core.config import ChannelConfig
from uuvnet.robot.messages import Start

MSG = Start(sender=0, epoch=0, p0_db=100.0)
HALF = HalfDuplex().deafened


def rx(start: float, end: float, receiver: int = 1) -> Reception:
    return Reception(receiver, MSG, 0.0, start, end, True, False)


def marks(receptions: list[Reception]) -> list[tuple[bool, bool]]:
    return [(r.col, r.hd) for r in receptions]


def collision_case(cls: type[Transducer] = Transducer) -> list[tuple[bool, bool]]:
    """At one receiver, recorded at t = 0: a [1.0, 2.0], b [1.5, 2.5] (overlaps a by
    0.5 s), c [2.5, 3.0] (touches b at 2.5 only), d [4.0, 5.0] (alone)."""
    t = cls(collisions=True)
    rs = [rx(1.0, 2.0), rx(1.5, 2.5), rx(2.5, 3.0), rx(4.0, 5.0)]
    for r in rs:
        t.receive(r, 0.0)
    return marks(rs)


#: by hand: a and b overlap on [1.5, 2.0] and both fail; c only touches b; d is alone
COLLISIONS = [(True, False), (True, False), (False, False), (False, False)]


def test_overlapping_receptions_collide_touching_ones_do_not() -> None:
    assert collision_case() == COLLISIONS


def test_without_collisions_nothing_is_marked_and_receptions_still_occupy() -> None:
    t = Transducer(collisions=False)
    rs = [rx(1.0, 2.0), rx(1.5, 2.5)]
    for r in rs:
        t.receive(r, 0.0)
    assert marks(rs) == [(False, False), (False, False)]
    assert t.busy_until(1.7) == 2.5  # a carrier-sensing MAC still hears both


def test_negative_control_a_closed_interval_rule_is_caught() -> None:
    """Planted: intervals that touch count as overlapping; the hand table sees c fail."""

    class Closed(Transducer):
        __slots__ = ()

        def receive(self, rx: Reception, now: float) -> None:
            for other in self.receptions:
                if other.start <= rx.end and other.end >= rx.start:
                    other.col = rx.col = True
            self.receptions.append(rx)

    planted = collision_case(Closed)
    assert planted != COLLISIONS and planted[2] == (True, False)


def test_ended_receptions_are_forgotten_and_collide_with_nothing_later() -> None:
    t = Transducer(collisions=True)
    old, new = rx(1.0, 2.0), rx(1.5, 2.5)
    t.receive(old, 0.0)
    t.receive(new, 2.0)  # recorded at t = 2.0: old has ended (end 2.0 is not > 2.0)
    assert t.receptions == [new] and marks([old, new]) == [(False, False), (False, False)]


def test_half_duplex_deafens_receptions_overlapping_a_transmission_either_order() -> None:
    """Transmission [1.0, 1.5]; receptions [1.4, 2.0] (overlaps 0.1 s, recorded after),
    [0.5, 1.2] (recorded before it, overlaps 0.2 s), [1.5, 2.2] (touches its end)."""
    t = Transducer(HALF, collisions=False)
    before = rx(0.5, 1.2)
    t.receive(before, 0.0)
    t.transmit(1.0, 0.5, 0.0)
    after, touching = rx(1.4, 2.0), rx(1.5, 2.2)
    t.receive(after, 0.0)
    t.receive(touching, 0.0)
    assert [r.hd for r in (before, after, touching)] == [True, True, False]
    assert t.transmissions == [(1.0, 1.5)]


def test_full_duplex_keeps_no_transmissions_and_deafens_nothing() -> None:
    t = Transducer(None, collisions=False)  # full duplex: no rule to apply
    r = rx(1.0, 2.0)
    t.receive(r, 0.0)
    t.transmit(1.2, 0.5, 0.0)
    assert not r.hd and t.transmissions == [] and t.tx_free == 1.7


def test_negative_control_a_duplex_rule_that_never_deafens_is_caught() -> None:
    t = Transducer(lambda *_iv: False, collisions=False)
    r = rx(1.4, 2.0)
    t.transmit(1.0, 0.5, 0.0)
    t.receive(r, 0.0)
    assert not r.hd  # the hand case above would fail with this rule


def test_transmissions_go_back_to_back() -> None:
    """A packet of 0.5 s from 1.0: one ready at 1.2 starts at 1.5 (when the first is out),
    one ready at 2.0 (after it) at once."""
    t = Transducer()
    assert t.free_at(1.0) == 1.0  # idle
    t.transmit(t.free_at(1.0), 0.5, 1.0)
    assert t.free_at(1.2) == 1.5 and t.free_at(1.5) == 1.5 and t.free_at(2.0) == 2.0
    t.transmit(t.free_at(1.2), 0.25, 1.2)
    assert t.tx_free == 1.75


def test_busy_until_is_the_end_of_what_is_heard_now() -> None:
    """Receptions [1, 2] and [1.5, 3]: at 1.6 both are heard (busy until 3), at 0.5 and
    at 3.0 (the end is not heard) none."""
    t = Transducer()
    for r in (rx(1.0, 2.0), rx(1.5, 3.0)):
        t.receive(r, 0.0)
    assert t.busy_until(1.6) == 3.0
    assert t.busy_until(1.0) == 2.0  # [1.5, 3] has not started
    assert t.busy_until(0.5) == 0.5 and t.busy_until(3.0) == 3.0


def test_the_table_makes_one_transducer_per_modem_with_the_channels_rules() -> None:
    table = Transducers(HALF, collisions=True)
    a, b = table[3], table[7]
    assert a is table[3] and a is not b and sorted(table) == [3, 7]
    r1, r2 = rx(1.0, 2.0, 3), rx(1.5, 2.5, 3)
    a.receive(r1, 0.0)
    a.receive(r2, 0.0)
    b.receive(rx(1.0, 2.0, 7), 0.0)  # another modem: its own occupancy
    assert r1.col and r2.col and not b.receptions[0].col


@pytest.mark.parametrize("collisions", [False, True])
def test_the_channel_keeps_occupancy_in_its_transducers(collisions: bool) -> None:
    """Through the channel: two broadcasts reaching u2 at once (u0 and u1 at 150 m, 1000
    bit/s) occupy u2's transducer and collide there, with collisions; without them the
    channel keeps no occupancy at all."""

    class Two:
        positions = np.array([[0.0, 0, 0], [300.0, 0, 0], [150.0, 0, 0]])

        def power_db(self, sender: int) -> float:
            return 100.0

        def audience(self, sender: int, p0_db: float):
            return (np.array([2]), np.array([150.0])) if sender < 2 else (np.array([]), [])

    env = simpy.Environment()
    cfg = ChannelConfig(bitrate_bps=1000.0, collisions=collisions)
    ch = AcousticChannel(env, cfg, Two(), np.random.default_rng(0))
    m = [ch.modem(i) for i in range(3)]
    m[0].send(MSG)
    m[1].send(Start(sender=1, epoch=0, p0_db=100.0))
    env.run(until=0.01)
    occupancy = [(r.start, r.end) for r in ch._transducers[2].receptions]
    if collisions:  # 150 m at 1500 m/s, then 64 bits at 1000 bit/s
        assert occupancy == [(0.1, pytest.approx(0.164))] * 2
    else:  # nothing can collide, deafen or be sensed: no occupancy is kept
        assert occupancy == []
    env.run(until=1.0)
    assert ch.stats()["collided"]["start"] == (2 if collisions else 0)
    assert ch.stats()["delivered"]["start"] == (0 if collisions else 2)
