"""The protocol's timeouts of one scenario: derived from its channel, or as the user set them.

``channel.ack_timeout_s`` and ``motion.encounter_timeout_s`` are ``None`` by default:
derived from the resolved channel (:func:`uuvnet.acoustics.profiles.resolve`: bit rate,
MAC and its wait), the propagation over the hearing range (where the noise-free reading
falls to ``P_thres - channel.comm_margin_db``, at the nominal P0, over the sound speed),
the packet sizes of this fleet and the tick (:mod:`uuvnet.robot.timing`, the formulas).
A value written in the scenario wins. The simulation hands the result to every agent
(:meth:`uuvnet.robot.params.AgentParams.from_scenario`); ``uuvnet show`` prints it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uuvnet.acoustics.profiles import resolve
from uuvnet.acoustics.propagation import sound_speed
from uuvnet.core.config import ChannelConfig, Scenario
from uuvnet.physics.signal import SignalModel, Thresholds, thresholds
from uuvnet.robot.membership import PIGGYBACK_MAX
from uuvnet.robot.timing import (
    Timing,
    answer_bits,
    derive,
    hop_count_bits,
)

__all__ = ["ProtocolTimeouts", "hearing_range_m", "protocol_timeouts", "slowest_sound_m_s"]


@dataclass(frozen=True, slots=True)
class ProtocolTimeouts:
    """The timeouts a run uses: ``timing`` as derived (its own ``ack_timeout_s`` and
    ``encounter_timeout_s`` are the derived ones), the values in force, and whether the
    scenario set each (``True``) or it was derived (``False``)."""

    timing: Timing
    ack_timeout_s: float
    encounter_timeout_s: float
    ack_set: bool
    encounter_set: bool
    hop_set: bool  # faults.rebuild_hop_s written in the scenario
    rebuild_hop_s: float  # the isolation delay's unit in force
    hearing_range_m: float
    sound_speed_m_s: float

    @property
    def slot_s(self) -> float:
        return self.timing.slot_s

    @property
    def packet_s(self) -> float:
        return self.timing.packet_s


def slowest_sound_m_s(cfg: ChannelConfig) -> float:
    """The slowest sound of a resolved channel: ``inf`` without propagation delay, the
    lowest speed of a sound-speed profile, else the constant (or Mackenzie) speed (a
    propagation model of a user's own: that speed too)."""
    if cfg.propagation == "none":
        return math.inf
    if cfg.propagation == "sound_speed_profile" and cfg.sound_speed_profile:
        return float(min(c for _z, c in cfg.sound_speed_profile))
    try:
        return sound_speed(cfg)
    except ValueError:
        return 1500.0


def hearing_range_m(scenario: Scenario, signal: SignalModel, th: Thresholds) -> float:
    """Where the noise-free reading at the nominal P0 falls to the audience floor
    ``P_thres - comm_margin_db`` (about 14 m in the paper), at most the workspace's
    diagonal (no two UUVs are farther apart)."""
    floor = th.p_thres_db - scenario.channel.comm_margin_db
    reach = signal.range_for_power(floor, scenario.signal.p0_db)
    diagonal = math.sqrt(sum(float(s) ** 2 for s in scenario.workspace.size_m))
    return min(reach, diagonal)


def protocol_timeouts(
    scenario: Scenario,
    signal: SignalModel | None = None,
    th: Thresholds | None = None,
) -> ProtocolTimeouts:
    """The timeouts of ``scenario`` (``signal`` and ``th``: the run's, when it has them)."""
    signal = SignalModel(scenario.signal) if signal is None else signal
    th = thresholds(signal, scenario.fleet) if th is None else th
    ch = resolve(scenario.channel)
    claims = PIGGYBACK_MAX if scenario.faults.detection else 0  # gossip rides on any packet
    reach = hearing_range_m(scenario, signal, th)
    speed = slowest_sound_m_s(ch)
    timing = derive(
        bitrate_bps=float(ch.bitrate_bps),  # type: ignore[arg-type]
        longest_bits=hop_count_bits(scenario.fleet.n_uuvs, claims=claims),
        answer_bits=answer_bits(claims),
        slot_bits=answer_bits(claims),
        hearing_range_m=reach,
        sound_speed_m_s=speed,
        mac=str(ch.mac),
        mac_backoff_s=float(ch.mac_backoff_s or 0.0),
        processing_s=ch.processing_s,
        dt_s=scenario.motion.dt_s,
    )
    ack = scenario.channel.ack_timeout_s
    enc = scenario.motion.encounter_timeout_s
    hop = scenario.faults.rebuild_hop_s
    return ProtocolTimeouts(
        timing=timing,
        ack_timeout_s=timing.ack_timeout_s if ack is None else float(ack),
        encounter_timeout_s=timing.encounter_timeout_s if enc is None else float(enc),
        ack_set=ack is not None,
        encounter_set=enc is not None,
        hop_set=hop is not None,
        rebuild_hop_s=timing.rebuild_hop_s if hop is None else float(hop),
        hearing_range_m=reach,
        sound_speed_m_s=speed,
    )
