"""The protocol's timeouts from the channel (robot/timing.py, sim/timeouts.py): each
derived value worked by hand, the paper channel's exact 1 s / 2 s, an explicit value
winning, and planted faults that these tests catch."""

from __future__ import annotations

import math

import numpy as np
import pytest

from uuvnet.app.scenarios import load_scenario
from uuvnet.robot import params as params_module
from uuvnet.robot import timing
from uuvnet.robot.params import AgentParams
from uuvnet.robot.timing import answer_bits, derive, hop_count_bits, parent_ack_bits
from uuvnet.sim.simulation import Simulation
from uuvnet.sim.timeouts import protocol_timeouts

RANGE_M = 14.5  # hearing range of the hand calculations
C = 1500.0


def _derive(**kw):
    args = dict(
        hearing_range_m=RANGE_M, sound_speed_m_s=C, processing_s=0.0, dt_s=0.3,
        answer_bits=answer_bits(4), slot_bits=answer_bits(4),
    )  # fmt: skip
    return derive(**{**args, **kw})


def test_packet_sizes_by_hand():
    # hop count: 64 header + 8 (hops) + 16 * (root + path + heard) + 32 per claim
    assert hop_count_bits(12) == 64 + 8 + 16 * (1 + 11 + 11)  # 440: heard <= 11 others
    assert hop_count_bits(12, claims=4) == 440 + 128  # 568
    assert hop_count_bits(50, claims=4) == 64 + 8 + 16 * (1 + 49 + 12) + 128  # 1192
    # the PingAck is the longest answer: 64 + 32 (seq) + 2 * 16 + 1
    assert answer_bits() == 129 and answer_bits(4) == 257
    assert parent_ack_bits() == 66  # 64 header + accept + mutual


def test_modem_by_hand():
    """quick (12 UUVs, detection on: 4 claims) on the modem profile: 80 bit/s, ALOHA
    with a backoff of up to 5 s."""
    t = _derive(bitrate_bps=80.0, longest_bits=568, mac="aloha_backoff", mac_backoff_s=5.0)
    prop = 14.5 / 1500  # 0.0096667 s
    assert t.packet_s == pytest.approx(568 / 80)  # 7.1 s
    assert t.answer_s == pytest.approx(257 / 80)  # 3.2125 s
    assert t.mac_wait_s == pytest.approx(5.0)
    assert t.one_way_s == pytest.approx(7.1 + prop + 5.0)  # 12.10967
    rt = (7.1 + prop + 5.0) + (3.2125 + prop + 5.0)  # 20.33183
    assert t.round_trip_s == pytest.approx(rt)
    assert t.ack_timeout_s == pytest.approx(2 * rt)  # 40.66367
    assert t.encounter_timeout_s == pytest.approx(4 * rt + 0.3)  # 81.62733
    assert t.slot_s == pytest.approx(257 / 80 + prop + 5.0)  # answer, guard, backoff
    assert t.rebuild_hop_s == pytest.approx(7.1 + prop + 5.0 + 12 * 7.1)  # 97.30967
    assert t.ack_timeout_s == pytest.approx(40.66367, abs=1e-5)
    assert t.encounter_timeout_s == pytest.approx(81.62733, abs=1e-5)


def test_carrier_sense_1200_by_hand():
    """paper (50 UUVs, 4 claims) at 1200 bit/s with carrier sense and a 0.5 s backoff:
    the MAC may defer behind one longest packet, then wait 0.5 s."""
    t = _derive(bitrate_bps=1200.0, longest_bits=1192, mac="carrier_sense", mac_backoff_s=0.5)
    prop = 14.5 / 1500
    packet = 1192 / 1200  # 0.99333 s
    assert t.mac_wait_s == pytest.approx(0.5 + packet)
    one_way = packet + prop + 0.5 + packet  # 2.49633
    answer_way = 257 / 1200 + prop + 0.5 + packet  # 1.71717
    assert t.one_way_s == pytest.approx(one_way)
    assert t.round_trip_s == pytest.approx(one_way + answer_way)  # 4.2135
    assert t.ack_timeout_s == pytest.approx(8.427, abs=1e-3)
    assert t.encounter_timeout_s == pytest.approx(17.154, abs=1e-3)
    assert t.slot_s == pytest.approx(257 / 1200 + prop + 0.5)  # 0.72383
    assert t.packet_s == pytest.approx(packet)


def test_aloha_without_backoff_has_no_mac_wait_and_inf_has_no_air_time():
    t = _derive(bitrate_bps=1200.0, longest_bits=1192, mac="aloha", mac_backoff_s=0.5)
    assert t.mac_wait_s == 0.0
    assert t.one_way_s == pytest.approx(1192 / 1200 + 14.5 / 1500)
    inf = _derive(bitrate_bps=math.inf, longest_bits=1192, mac="carrier_sense", mac_backoff_s=5)
    assert (inf.packet_s, inf.answer_s, inf.mac_wait_s, inf.slot_s) == (0.0, 0.0, 0.0, 0.0)


def test_paper_channel_gives_exactly_the_fixed_timeouts():
    t = _derive(bitrate_bps=math.inf, longest_bits=1192, mac="none", mac_backoff_s=0.0,
                hearing_range_m=15.0)  # fmt: skip
    assert t.propagation_s == pytest.approx(0.01)
    assert t.ack_timeout_s == 1.0 and t.encounter_timeout_s == 2.0
    assert t.rebuild_hop_s == 0.5  # 0.01 s one way: the floor
    for name in ("paper", "quick"):
        got = protocol_timeouts(load_scenario(name))
        assert (got.ack_timeout_s, got.encounter_timeout_s) == (1.0, 2.0)
        assert not got.ack_set and not got.encounter_set
        assert (got.slot_s, got.packet_s) == (0.0, 0.0)


def _with(sc, **sections):
    return sc.model_copy(
        update={k: getattr(sc, k).model_copy(update=v) for k, v in sections.items()}
    )


def test_scenario_reads_the_resolved_channel():
    """The modem profile's bit rate, MAC and backoff come from the profile (resolved),
    the fleet size from the scenario, the hearing range from the signal model."""
    sc = _with(load_scenario("quick"), channel={"profile": "modem"})
    got = protocol_timeouts(sc)
    assert got.hearing_range_m == pytest.approx(14.4957, abs=1e-3)
    assert got.timing.longest_bits == 568 and got.timing.mac_wait_s == 5.0
    prop = got.hearing_range_m / 1500
    rt = (7.1 + prop + 5.0) + (3.2125 + prop + 5.0)
    assert got.ack_timeout_s == pytest.approx(2 * rt)
    assert got.encounter_timeout_s == pytest.approx(4 * rt + 0.3)
    # an explicit key of the scenario changes what the profile gives
    cs = _with(sc, channel={"profile": "modem", "mac": "carrier_sense"})
    assert protocol_timeouts(cs).timing.mac_wait_s == pytest.approx(5.0 + 7.1)


def _params(sc):
    t = protocol_timeouts(sc)
    return t, AgentParams.from_scenario(sc, 0, 80.0, 100.0, np.zeros((6, 3)), t.timing)


def test_an_explicit_value_wins():
    sc = _with(load_scenario("quick"), channel={"profile": "modem", "ack_timeout_s": 2.5},
               motion={"encounter_timeout_s": 7.0})  # fmt: skip
    t, p = _params(sc)
    assert (t.ack_timeout_s, t.encounter_timeout_s) == (2.5, 7.0)
    assert t.ack_set and t.encounter_set
    assert t.timing.ack_timeout_s > 40  # the derived ones, shown beside
    assert (p.ack_timeout_s, p.encounter_timeout_s) == (2.5, 7.0)
    assert p.slot_s == pytest.approx(t.slot_s) and p.packet_s == pytest.approx(7.1)
    _, derived = _params(_with(load_scenario("quick"), channel={"profile": "modem"}))
    assert derived.ack_timeout_s == pytest.approx(t.timing.ack_timeout_s)
    assert derived.encounter_timeout_s == pytest.approx(t.timing.encounter_timeout_s)


def test_every_agent_of_a_run_gets_the_derived_values():
    """The simulation derives once and hands the result to each agent (and waits the
    resolved encounter timeout after the rendezvous)."""
    sc = _with(load_scenario("quick"), channel={"profile": "modem"})
    sim = Simulation(sc, 0, record_trajectory=False)
    t = sim.timeouts
    assert t.ack_timeout_s == pytest.approx(40.6636, abs=1e-3)
    for a in sim.agents:
        p = a.params
        assert (p.ack_timeout_s, p.encounter_timeout_s) == (t.ack_timeout_s, t.encounter_timeout_s)
        assert (p.slot_s, p.packet_s) == (t.slot_s, t.packet_s)
        assert a.members.ack_timeout_s == t.ack_timeout_s  # the probes' waits
    plain = Simulation(load_scenario("quick"), 0, record_trajectory=False)
    assert {(a.params.ack_timeout_s, a.params.encounter_timeout_s) for a in plain.agents} == {
        (1.0, 2.0)
    }


# ---------------------------------------------------------------- planted faults


def test_negative_control_ignoring_the_mac_wait_is_caught(monkeypatch):
    monkeypatch.setattr(timing, "mac_wait_s", lambda *a: 0.0)
    with pytest.raises(AssertionError):
        test_modem_by_hand()
    with pytest.raises(AssertionError):
        test_carrier_sense_1200_by_hand()


def test_negative_control_carrier_sense_without_the_deferral_is_caught(monkeypatch):
    real = timing.mac_wait_s
    monkeypatch.setattr(timing, "mac_wait_s", lambda mac, b, p, r: real("aloha_backoff", b, p, r))
    test_modem_by_hand()  # ALOHA's wait is the backoff alone: unchanged
    with pytest.raises(AssertionError):
        test_carrier_sense_1200_by_hand()


def test_negative_control_a_missing_floor_is_caught(monkeypatch):
    monkeypatch.setattr(timing, "ACK_FLOOR_S", 0.0)
    with pytest.raises(AssertionError):
        test_paper_channel_gives_exactly_the_fixed_timeouts()


def test_negative_control_an_ignored_explicit_value_is_caught(monkeypatch):
    monkeypatch.setattr(params_module, "_set_or", lambda value, derived: derived)
    with pytest.raises(AssertionError):
        test_an_explicit_value_wins()
