"""Tests of the channel's composed models (docs/channel.md): propagation, link budget,
noise, MAC, duplex, profiles, the registry of names and import paths, message sizes."""

from __future__ import annotations

import math
import re
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import simpy
from scipy.integrate import quad

import uuvnet
from uuvnet.acoustics.channel import AcousticChannel, PropagationDelay
from uuvnet.acoustics.noise import WenzNoise
from uuvnet.acoustics.profiles import PROFILE_KEYS, PROFILES, resolve
from uuvnet.acoustics.propagation import NoDelay, SoundSpeedProfile
from uuvnet.acoustics.reception import LinkBudget, bit_error_rate, packet_error_rate
from uuvnet.acoustics.registry import ModelError, build_all, import_permission
from uuvnet.app.scenarios import ScenarioError, load_scenario
from uuvnet.core.config import ChannelConfig
from uuvnet.robot.messages import (
    HEADER_BITS,
    ID_BITS,
    MESSAGE_KINDS,
    Announce,
    EncounterReply,
    EncounterRequest,
    HopCount,
    Message,
    ParentAck,
    Ping,
    PingAck,
    PingReq,
    ReportAck,
    Start,
    Stop,
    SubtreeReport,
)

sys.path.insert(0, str(Path(__file__).parent))
from test_channel import LINE, FakeMedium, Log, at, hop, inbox, ping  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]

# A user's models, written to a module of their own and named by import path.
USER_MODELS = '''
import numpy as np

class CountingDelay:
    """d / 750 m/s, and a record of how many receivers each call was given."""
    uses_depth = False
    calls = []
    def __init__(self, cfg):
        self.speed = float(cfg.model_options.get("speed", 750.0))
    def delay(self, distance_m, sender_depth_m, receiver_depth_m):
        type(self).calls.append(len(distance_m))
        return np.asarray(distance_m) / self.speed

class DeafBeyond:
    """Every packet beyond model_options.range_m is lost."""
    uses_source_level = False
    def __init__(self, cfg):
        self.range_m = float(cfg.model_options["range_m"])
    def packet_error_rate(self, source_level_db, distance_m, bits):
        return (np.asarray(distance_m) > self.range_m).astype(float)

class AlwaysTransmit:
    """A planted MAC: claims to sense the carrier, transmits whatever it hears."""
    senses_carrier = True
    def __init__(self, cfg):
        pass
    def first_attempt(self, now, rng):
        return now
    def retry(self, now, busy_until, rng):
        return None

class NotAModel:
    def __init__(self, cfg):
        pass

def broken(cfg):
    raise RuntimeError("this model is broken")
'''


@pytest.fixture
def user_models(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """The name of an importable module holding USER_MODELS (fresh for each test)."""
    name = f"user_models_{abs(hash(str(tmp_path))) % 10**8}"
    (tmp_path / f"{name}.py").write_text(textwrap.dedent(USER_MODELS))
    monkeypatch.syspath_prepend(str(tmp_path))
    yield name
    sys.modules.pop(name, None)


def channel(positions, hears=None, seed=0, medium=None, **cfg):
    env = simpy.Environment()
    medium = medium if medium is not None else FakeMedium(positions, hears)
    log = Log()
    with import_permission():  # the tests' own models, by import path
        ch = AcousticChannel(env, ChannelConfig(**cfg), medium, np.random.default_rng(seed), [log])
    return env, ch, medium, log, [ch.modem(i) for i in range(len(medium.positions))]


# --------------------------------------------------------------------------- propagation


def test_delay_model_is_called_once_per_receiver_per_transmission(user_models: str) -> None:
    env, ch, _, log, m = channel(LINE, propagation=f"{user_models}:CountingDelay")
    calls = sys.modules[user_models].CountingDelay.calls
    at(env, 1.0, lambda: m[0].send(hop(0)))  # 3 receivers
    at(env, 2.0, lambda: m[1].send(ping(1, to=2)))  # a unicast: its audience of 3
    at(env, 3.0, lambda: m[3].send(hop(3)))
    env.run(until=5)
    assert calls == [3, 3, 3]
    # the arrival times are the model's: d / 750, twice the paper's d / 1500
    got = {(s, r): t_arr - t_s for (t_s, t_arr, _, s, r) in log.rows}
    assert got[(0, 3)] == pytest.approx(30.0 / 750.0, abs=1e-12)
    assert got[(1, 2)] == pytest.approx(13.0 / 750.0, abs=1e-12)


def test_world_run_asks_the_model_once_per_reception(user_models: str) -> None:
    """In a whole run every reception's delay comes from exactly one model evaluation."""
    res = uuvnet.run(
        "quick", seed=1, record_trajectory=False, allow_import=True,
        overrides={"channel.propagation": f"{user_models}:CountingDelay"},
    )  # fmt: skip
    calls = sys.modules[user_models].CountingDelay.calls
    s = res.summary
    fates = sum(sum(s[f"messages_{k}"].values()) for k in ("received", "lost", "collided"))
    assert fates > 0 and sum(calls) == fates  # no tracking: one receiver per unicast
    assert 0 < len(calls) <= sum(s["messages_sent"].values())


def test_sound_speed_profile_matches_numerical_integration() -> None:
    table = [(0.0, 1540.0), (50.0, 1500.0), (120.0, 1490.0), (300.0, 1495.0)]
    model = SoundSpeedProfile(table)
    zs, cs = zip(*table, strict=True)

    def reference(length: float, z1: float, z2: float) -> float:
        # travel time along the straight path: L * int_0^1 dt / c(z1 + t (z2 - z1))
        val, _ = quad(lambda t: 1.0 / np.interp(z1 + t * (z2 - z1), zs, cs), 0.0, 1.0,
                      points=[0.25, 0.5, 0.75], epsabs=1e-14, epsrel=1e-12)  # fmt: skip
        return length * val

    cases = [(100.0, 10.0, 90.0), (250.0, 0.0, 250.0), (80.0, 200.0, 140.0), (60.0, 320.0, 380.0),
             (40.0, 45.0, 45.0), (500.0, 20.0, 20.0 + 1e-12)]  # fmt: skip
    for length, z1, z2 in cases:
        t = model.delay(np.array([length]), z1, np.array([z2]))[0]
        assert t == pytest.approx(reference(length, z1, z2), rel=1e-9)
    # a level path at the 50 m knot: L / c exactly; the harmonic mean, not the mean of c
    level = model.delay(np.array([150.0]), 50.0, np.array([50.0]))[0]
    assert level == pytest.approx(150.0 / 1500.0, rel=1e-15)
    t = model.delay(np.array([50.0]), 0.0, np.array([50.0]))[0]
    harmonic = 50.0 / (math.log(1540.0 / 1500.0) / (40.0 / 50.0))
    assert t == pytest.approx(50.0 / harmonic, rel=1e-12)
    assert t != pytest.approx(50.0 / 1520.0, rel=1e-6)
    with pytest.raises(ValueError, match="increase"):
        SoundSpeedProfile([(10.0, 1500.0), (5.0, 1490.0)])


def test_sound_speed_profile_uses_the_depths_of_sender_and_receivers() -> None:
    # u0 at z = 0 and u1 at z = 100 m, 100 m apart, below a plane at depth_m = 50 m
    pos = [[0.0, 0.0, 0.0], [0.0, 0.0, 100.0]]
    table = [(0.0, 1540.0), (50.0, 1500.0), (150.0, 1480.0)]
    env, ch, _, log, m = channel(
        pos, propagation="sound_speed_profile", sound_speed_profile=table, depth_m=50.0
    )
    at(env, 0.0, lambda: m[0].send(hop(0)))
    env.run(until=1)
    (_, t_arr, *_x), = log.rows  # fmt: skip
    expect = 100.0 / (100.0 / (math.log(1480.0 / 1500.0) / (-20.0 / 100.0)))
    assert t_arr == pytest.approx(expect, rel=1e-12)
    assert t_arr != pytest.approx(100.0 / 1500.0, rel=1e-4)  # depths are not ignored


def test_a_run_with_a_sound_speed_profile_reads_the_world_depths() -> None:
    """The world is the medium: its NED z (below depth_m) feeds the profile model."""
    over = {"channel.propagation": "sound_speed_profile", "channel.depth_m": 100.0,
            "channel.sound_speed_profile": [[100.0, 1450.0], [160.0, 1550.0]]}  # fmt: skip
    res = uuvnet.run("quick", seed=0, record_trajectory=False, overrides=over)
    assert res.summary["success"]
    bad = {**over, "channel.sound_speed_profile": []}
    with pytest.raises(ScenarioError, match="channel.propagation"):
        uuvnet.run("quick", seed=0, record_trajectory=False, overrides=bad)


def test_ideal_profile_has_zero_delay_and_paper_does_not() -> None:
    env, ch, _, log, m = channel(LINE, profile="ideal")
    assert isinstance(ch.propagation, NoDelay)
    at(env, 2.0, lambda: m[0].send(hop(0)))
    env.run(until=3)
    assert [(t_s, t_arr) for (t_s, t_arr, *_x) in log.rows] == [(2.0, 2.0)] * 3
    env, ch, _, log, m = channel(LINE, profile="paper")
    at(env, 2.0, lambda: m[0].send(hop(0)))
    env.run(until=3)
    assert all(t_arr > 2.0 for (_, t_arr, *_x) in log.rows)


def test_paper_profile_is_todays_constant_delay() -> None:
    cfg = resolve(ChannelConfig())
    assert (cfg.propagation, cfg.reception, cfg.mac, cfg.duplex) == (
        "constant", "bernoulli", "none", "full")  # fmt: skip
    assert math.isinf(cfg.bitrate_bps) and cfg.collisions is False
    models = build_all(ChannelConfig())
    assert isinstance(models.propagation, PropagationDelay)
    assert models.propagation.speed_m_s == 1500.0


# --------------------------------------------------------------------------- reception


class FlatNoise:
    """60 dB re uPa^2/Hz at every frequency (a hand-calculable noise level)."""

    def psd_db(self, f_khz):
        return np.full(np.shape(f_khz), 60.0)

    def band_level_db(self, f_lo_khz: float, f_hi_khz: float) -> float:
        return 60.0 + 10.0 * math.log10((f_hi_khz - f_lo_khz) * 1000.0)


def test_link_budget_packet_error_rate_matches_a_hand_calculation() -> None:
    """SL 150 dB re uPa @ 1 m, 25 kHz carrier, 5 kHz band, 5000 bit/s BPSK, k = 1.5,
    flat noise 60 dB re uPa^2/Hz, an 88-bit packet.

    Thorp at 25 kHz (f^2 = 625): 0.11*625/626 + 44*625/4725 + 2.75e-4*625 + 0.003
        = 0.10982 + 5.82011 + 0.17188 + 0.003 = 6.10481 dB/km.
    Noise in the band: 60 + 10 log10(5000) = 60 + 36.98970 = 96.98970 dB re uPa^2.
    Eb/N0 = SNR * B / R = SNR (B = R = 5000).

    TL = 15 log10 d + 6.10481 d / 1000; SNR = 150 - TL - 96.98970; x = Eb/N0 = 10^(SNR/10);
    BER = erfc(sqrt x) / 2; PER = 1 - (1 - BER)^88.

    d (m) | spreading | absorption | TL       | SNR dB  | x       | BER        | PER
    500   | 40.48455  | 3.05240    | 43.53695 | 9.47335 | 8.85798 | 1.28233e-5 | 1.12782e-3
    700   | 42.67647  | 4.27336    | 46.94983 | 6.06047 | 4.03689 | 2.24552e-3 | 0.179489
    900   | 44.31364  | 5.49432    | 49.80796 | 3.20234 | 2.09042 | 2.04417e-2 | 0.837570
    """
    lb = LinkBudget(FlatNoise(), carrier_khz=25.0, bandwidth_khz=5.0, bitrate_bps=5000.0,
                    modulation="bpsk", spreading_k=1.5)  # fmt: skip
    assert lb.absorption_db_km == pytest.approx(6.10481, abs=1e-5)
    assert lb.noise_db == pytest.approx(96.98970, abs=1e-5)
    d = np.array([500.0, 700.0, 900.0])
    assert lb.transmission_loss_db(d) == pytest.approx([43.53695, 46.94983, 49.80796], abs=1e-5)
    assert lb.snr_db(150.0, d) == pytest.approx([9.47335, 6.06047, 3.20234], abs=1e-5)
    assert lb.bit_error_rate(150.0, d) == pytest.approx([1.28233e-5, 2.24552e-3, 2.04417e-2],
                                                       rel=1e-4)  # fmt: skip
    assert lb.packet_error_rate(150.0, d, 88) == pytest.approx([1.12782e-3, 0.179489, 0.837570],
                                                               rel=1e-4)  # fmt: skip
    # negative control: a 3 dB weaker source is a different, larger PER at every range
    assert np.all(lb.packet_error_rate(147.0, d, 88) > lb.packet_error_rate(150.0, d, 88) + 1e-4)


def test_bit_error_rates_against_textbook_points() -> None:
    # BPSK needs Eb/N0 = 9.59 dB for BER 1e-5 (every digital-communications text);
    # non-coherent BFSK needs 2 ln(5e4) = 21.64 (13.35 dB) for the same BER.
    assert bit_error_rate("bpsk", 10**0.959) == pytest.approx(1.0e-5, rel=0.02)
    assert bit_error_rate("qpsk", 10**0.959) == bit_error_rate("bpsk", 10**0.959)
    assert bit_error_rate("bfsk", 2 * math.log(5e4)) == pytest.approx(1e-5, rel=1e-9)
    assert bit_error_rate("bpsk", 0.0) == 0.5 and bit_error_rate("bfsk", 0.0) == 0.5
    assert packet_error_rate(1e-3, 100) == pytest.approx(1 - 0.999**100, rel=1e-12)
    assert packet_error_rate(1e-18, 100) == pytest.approx(1e-16, rel=1e-6)  # no cancellation
    with pytest.raises(ValueError, match="modulation"):
        bit_error_rate("ook", 1.0)


def test_wenz_noise_terms_by_hand_and_band_integral() -> None:
    """At 25 kHz (log10 f = 1.39794), shipping 0.5, wind 5 m/s:
    turbulence 17 - 41.93820 = -24.93820; shipping 40 + 36.34644 - 60 log10(25.03) = -7.56121;
    wind 50 + 16.77051 + 27.95880 - 40 log10(25.4) = 38.53596; thermal -15 + 27.95880 =
    12.95880; power sum 38.54808 dB re uPa^2/Hz."""
    w = WenzNoise(shipping_activity=0.5, wind_speed_m_s=5.0)
    terms = w.components_db(25.0)
    assert [float(terms[k]) for k in ("turbulence", "shipping", "wind", "thermal")] == (
        pytest.approx([-24.93820, -7.56121, 38.53596, 12.95880], abs=1e-5)
    )
    assert float(w.psd_db(25.0)) == pytest.approx(38.54808, abs=1e-5)
    ref, _ = quad(lambda f: 10 ** (float(w.psd_db(f / 1000.0)) / 10), 22500.0, 27500.0)
    assert w.band_level_db(22.5, 27.5) == pytest.approx(10 * math.log10(ref), abs=1e-4)
    # more shipping, more wind: more noise; a calm sea at low frequency is turbulence-led
    assert WenzNoise(1.0, 5.0).psd_db(0.1) > WenzNoise(0.0, 5.0).psd_db(0.1)
    assert WenzNoise(0.5, 15.0).psd_db(25.0) > w.psd_db(25.0)


def test_modem_profile_link_budget_loses_packets_with_range() -> None:
    # the Micro-Modem-like profile: 185 dB, BFSK at 80 bit/s in 5 kHz; Wenz noise
    pos = [[0.0, 0.0, 0.0], [100.0, 0.0, 0.0], [8300.0, 0.0, 0.0], [12000.0, 0.0, 0.0]]
    env, ch, _, _, m = channel(pos, profile="modem", source_level_db=160.0, mac_backoff_s=0.0)
    assert isinstance(ch.reception, LinkBudget) and ch.reception.modulation == "bfsk"
    per = ch.reception.packet_error_rate(160.0, np.array([100.0, 8300.0, 12000.0]), 88)
    assert per[0] < 1e-6 and 0.3 < per[1] < 0.7 and per[2] > 0.999
    for k in range(200):
        at(env, 10.0 * k, lambda: m[0].send(hop(0)))
    env.run(until=2100)
    got = [len(inbox(x)) for x in m[1:]]
    assert got[0] == 200 and got[2] == 0
    assert abs(got[1] - 200 * (1 - per[1])) < 4 * math.sqrt(200 * per[1] * (1 - per[1]))


def test_source_level_follows_the_emitters_power() -> None:
    """``medium.power_db``: a sender 10 dB louder than nominal has a 10 dB higher SL."""
    pos = [[0.0, 0.0, 0.0], [8300.0, 0.0, 0.0]]  # PER ~0.5 at 160 dB, 0 at 170 dB
    medium = FakeMedium(pos)
    env, ch, _, _, m = channel(pos, medium=medium, profile="modem", source_level_db=160.0,
                               mac_backoff_s=0.0)  # fmt: skip
    medium.power = {0: 100.0, 1: 100.0}
    for k in range(100):
        at(env, 10.0 * k, lambda: m[0].send(hop(0)))
    env.run(until=1100)
    quiet = len(inbox(m[1]))
    medium.power = {0: 110.0, 1: 100.0}
    for k in range(100):
        at(env, 1100 + 10.0 * k, lambda: m[0].send(hop(0)))
    env.run(until=2200)
    loud = len(inbox(m[1])) - quiet
    assert quiet < 60 and loud == 100


# --------------------------------------------------------------------------- MAC, duplex

# u0 and u1 15 m apart hear each other; u2 is 12.5 m from both.
TRIO = [[0.0, 0.0, 0.0], [15.0, 0.0, 0.0], [7.5, 10.0, 0.0]]


def _mac_run(mac: str):
    env, ch, _, log, m = channel(TRIO, bitrate_bps=1000.0, collisions=True, mac=mac)
    at(env, 1.0, lambda: m[0].send(hop(0)))  # on the air [1.0, 1.088]; at u1 [1.01, 1.098]
    at(env, 1.05, lambda: m[1].send(hop(1)))  # u1 hears u0's packet when it wants to send
    env.run(until=5)
    return ch, log, m


def test_carrier_sense_defers_where_an_always_transmit_mac_collides(user_models: str) -> None:
    ch, log, m = _mac_run("carrier_sense")
    assert [x.sender for x in inbox(m[2])] == [0, 1]
    assert ch.stats()["collided"]["hop_count"] == 0
    # u1 waited for the end of u0's reception at u1 (1.01 + 0.088 = 1.098 s)
    t_u1_at_u2 = [t for (_, t, _, s, r) in log.rows if (s, r) == (1, 2)][0]
    assert t_u1_at_u2 == pytest.approx(15.0 / 1500 + 0.088 + 12.5 / 1500 + 0.088 + 1.0, abs=1e-12)
    t_sent = [ts for (ts, _, _, s, r) in log.rows if (s, r) == (1, 2)][0]
    assert t_sent == 1.05  # the observer sees when send() was called
    # the planted MAC goes through the same code path but ignores the carrier
    ch, _, m = _mac_run(f"{user_models}:AlwaysTransmit")
    assert inbox(m[2]) == []
    assert ch.stats()["collided"]["hop_count"] >= 2


def test_carrier_sense_on_an_idle_carrier_sends_at_once_and_keeps_order() -> None:
    env, ch, _, log, m = channel(TRIO, bitrate_bps=1000.0, collisions=True, mac="carrier_sense")
    first, second = hop(0), ping(0, to=1)
    at(env, 1.0, lambda: (m[0].send(first), m[0].send(second)))
    env.run(until=5)
    assert inbox(m[1]) == [first, second]
    rows = [(t, r) for (_, t, _, s, r) in log.rows if r == 1]
    assert rows[0][0] == 1.0 + (15.0 / 1500.0 + first.bits / 1000.0)
    assert rows[1][0] == pytest.approx(1.0 + first.bits / 1000 + 0.01 + second.bits / 1000)


def test_aloha_backoff_spreads_answers_and_none_does_not() -> None:
    for mac, expect_collisions in (("none", True), ("aloha_backoff", False)):
        env, ch, _, _, m = channel(TRIO, bitrate_bps=10000.0, collisions=True, mac=mac,
                                   mac_backoff_s=2.0, seed=3)  # fmt: skip
        at(env, 1.0, lambda m=m: (m[0].send(hop(0)), m[1].send(hop(1))))
        env.run(until=10)
        assert (ch.stats()["collided"]["hop_count"] > 0) == expect_collisions, mac


def test_duplex_rule_objects() -> None:
    cfg = dict(bitrate_bps=1000.0)
    half = build_all(ChannelConfig(duplex="half", **cfg)).duplex
    full = build_all(ChannelConfig(duplex="full", **cfg)).duplex
    assert half.deafened(1.0, 2.0, 1.5, 2.5) and not half.deafened(1.0, 2.0, 2.0, 3.0)
    assert not full.deafened(1.0, 2.0, 1.5, 2.5)
    # the older key still selects the rule
    assert type(build_all(ChannelConfig(half_duplex=True)).duplex) is type(half)


# --------------------------------------------------------------------------- profiles, registry


def test_profiles_fill_unset_keys_and_explicit_keys_win() -> None:
    modem = resolve(ChannelConfig(profile="modem"))
    assert modem.bitrate_bps == 80.0 and modem.reception == "link_budget"
    assert (modem.mac, modem.duplex, modem.collisions) == ("aloha_backoff", "half", True)
    assert modem.source_level_db == 185.0 and modem.carrier_khz == 25.0
    mine = resolve(ChannelConfig(profile="modem", bitrate_bps=9600.0, mac="carrier_sense"))
    assert mine.bitrate_bps == 9600.0 and mine.mac == "carrier_sense"
    assert mine.reception == "link_budget"  # the rest from the profile
    assert resolve(ChannelConfig(temperature_c=10.0)).propagation == "mackenzie"
    assert resolve(ChannelConfig(mac_backoff_s=0.5)).mac == "aloha_backoff"
    assert resolve(ChannelConfig(profile="ideal", loss_probability=0.2)).reception == "bernoulli"
    assert set(PROFILES) == {"ideal", "paper", "modem", "custom"}
    for values in PROFILES.values():
        assert set(values) == set(PROFILE_KEYS)
    for key in PROFILE_KEYS:  # a profile key left unset in the schema, or it cannot apply
        assert ChannelConfig.model_fields[key].default is None, key


def test_extending_paper_with_the_modem_profile_gets_the_modem() -> None:
    """paper.toml writes no profile key, so a child that switches profile gets it whole."""
    sc = load_scenario("paper", {"channel.profile": "modem"})
    assert resolve(sc.channel).bitrate_bps == 80.0


def test_a_user_reception_model_by_import_path_changes_the_run(user_models: str) -> None:
    base = uuvnet.run("quick", seed=0, record_trajectory=False)
    deaf = uuvnet.run(
        "quick", seed=0, record_trajectory=False, allow_import=True,
        overrides={"channel.reception": f"{user_models}:DeafBeyond",
                   "channel.model_options": {"range_m": 8.0}},
    )  # fmt: skip
    assert sum(base.summary["messages_lost"].values()) == 0
    assert sum(deaf.summary["messages_lost"].values()) > 0
    assert deaf.summary["rendezvous_time_s"] != base.summary["rendezvous_time_s"]


@pytest.mark.parametrize(
    ("key", "value", "why"),
    [
        ("channel.mac", "slotted", "unknown mac model; built in: none, aloha"),
        ("channel.propagation", "no_such_module_xyz:Model", "cannot import module"),
        ("channel.reception", "{mod}:Missing", "has no 'Missing'"),
        ("channel.duplex", "{mod}:NotAModel", "does not implement DuplexRule"),
        ("channel.noise", "{mod}:broken", "this model is broken"),
        ("channel.reception", "link_budget", "needs a finite bitrate_bps"),
        ("channel.propagation", "sound_speed_profile", "needs channel.sound_speed_profile"),
    ],
)
def test_bad_model_names_are_one_line_scenario_errors(
    user_models: str, key: str, value: str, why: str
) -> None:
    value = value.format(mod=user_models)
    with pytest.raises(ScenarioError) as e:
        load_scenario("quick", {key: value}, allow_import=True)
    msg = str(e.value)
    assert "\n" not in msg and why in msg
    assert msg.startswith(f'scenarios/quick.toml (--set {key}): {key} = "{value}": ')


def test_direct_api_reports_the_key_too() -> None:
    with pytest.raises(ModelError, match=r"channel\.mac = 'slotted'"):
        build_all(ChannelConfig(mac="slotted"))


# --------------------------------------------------------------------------- message sizes


DOC = ROOT / "docs" / "channel.md"


def _table_rows(text: str) -> dict[str, list[str]]:
    part = text.split("<!-- message sizes -->", 2)[1]
    rows = {}
    for line in part.splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if line.startswith("| `") and len(cells) == 5:
            rows[cells[0]] = cells
    return rows


#: one message of each kind with no ids in its sets, and its id-list fields
EMPTY: dict[str, tuple[Message, tuple[str, ...]]] = {
    "hop_count": (HopCount(0, 0, 100.0), ("path", "heard", "ask")),
    "parent_ack": (ParentAck(0, 0, 100.0), ()),
    "subtree_report": (SubtreeReport(0, 0, 100.0), ("descendants", "reach")),
    "report_ack": (ReportAck(0, 0, 100.0), ()),
    "start": (Start(0, 0, 100.0), ()),
    "stop": (Stop(0, 0, 100.0), ()),
    "encounter": (EncounterRequest(0, 0, 100.0), ()),
    "encounter_reply": (EncounterReply(0, 0, 100.0), ()),
    "ping": (Ping(0, 0, 100.0), ()),
    "ping_ack": (PingAck(0, 0, 100.0), ()),
    "ping_req": (PingReq(0, 0, 100.0), ()),
    "announce": (Announce(0, 0, 100.0), ()),
}


def _check_size_table(text: str) -> None:
    rows = _table_rows(text)
    assert set(rows) == set(MESSAGE_KINDS)  # a new kind needs its row
    assert set(EMPTY) == set(MESSAGE_KINDS)
    for kind, (msg, id_fields) in EMPTY.items():
        _, fields, base, per_id, at80 = rows[kind]
        assert int(base) == msg.bits, kind
        assert per_id == (", ".join(id_fields) if id_fields else "-"), kind
        assert float(at80.removesuffix(" s")) == pytest.approx(msg.bits / 80.0, abs=5e-3), kind
        for f in id_fields:  # each listed id costs ID_BITS
            bigger = type(msg)(0, 0, 100.0, **{f: (frozenset if f != "path" else tuple)((1, 2))})
            assert bigger.bits == msg.bits + 2 * ID_BITS, (kind, f)
        if "waypoints" in type(msg).__dataclass_fields__:  # (member, incarnation) each
            one = type(msg)(0, 0, 100.0, waypoints=frozenset({(1, 0)}))
            assert one.bits == msg.bits + 2 * ID_BITS, kind
            assert "waypoints (32 per waypoint)" in fields, kind
        assert fields.startswith(f"header {HEADER_BITS}"), kind
        # the field sizes outside parentheses add up to the message's bits
        assert sum(int(n) for n in re.findall(r"(\d+)(?![^(]*\))", fields)) == msg.bits, kind


def test_message_size_table_in_docs_matches_the_messages() -> None:
    text = DOC.read_text()
    _check_size_table(text)
    # planted faults: a wrong size, a wrong field sum, a missing kind
    for old, new in [
        (
            "| `ping` | header 64 + seq 16 + origin 16 + claims (32 per claim) | 96 |",
            "| `ping` | header 64 + seq 16 + origin 16 + claims (32 per claim) | 80 |",
        ),
        ("| `start` | header 64 | 64 |", "| `start` | header 64 + flag 1 | 64 |"),
        ("| `stop` |", "| `halt` |"),
    ]:
        assert old in text
        with pytest.raises(AssertionError):
            _check_size_table(text.replace(old, new))
