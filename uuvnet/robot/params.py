"""What a UUV knows a priori: its id, the fleet's ids, the root, thresholds, gains, timeouts
and the protocol switches (never the fault schedule nor the channel's loss model)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from uuvnet.core.config import Scenario
from uuvnet.robot.timing import Timing


@dataclass(frozen=True, slots=True)
class AgentParams:
    """What a UUV knows a priori: its id, the fleet's ids, thresholds and gains."""

    uuv_id: int
    fleet: range  # every UUV's id is known to all (section 4.1); a range, not N ints each
    root: int
    p0_db: float
    p_thres_db: float
    p_e_db: float
    sensor_offsets: np.ndarray
    s_max_m_s: float
    beta: float
    neighbour_samples: int
    encounter_timeout_s: float
    ack_timeout_s: float
    max_retries: int
    backtrack_memory: int
    unreliable_channel: bool = False  # protocol.repeat_reports: repeat reports and floods
    encounter_test: str = "one_reading"  # protocol.encounter_test: or "window" (baseline)
    detect_faults: bool = True  # the membership protocol (4.3): probes, suspicion, rebuilds
    approach: str = "discard"  # or "waypoint" (4.3.2)
    ping_interval_s: float = 2.0
    probes_per_period: int = 3
    missed_acks: int = 2
    indirect_probes: int = 3
    suspicion_timeout_s: float = 4.0
    lost_signal_s: float = 3.0
    rebuild_hop_s: float = 0.5
    power_step_db: float = 10.0
    power_max_db: float = 120.0
    dt_s: float = 0.3
    seed: int = 0  # the run's seed: this UUV's own random draws (jitter)
    #: one short answer on the air, the propagation guard and the MAC's wait (0 with an
    #: infinite bit rate): a reply slot (robot/timing.py)
    slot_s: float = 0.0
    #: the longest routine packet on the air (0 with an infinite bit rate)
    packet_s: float = 0.0
    acknowledge: bool = True  # protocol.acknowledge: reports, start, stop until acknowledged
    reply_slots: bool = True  # protocol.reply_slots: reply slots, jittered timers
    ask_again: bool = True  # protocol.ask_again: silence is not "not a neighbour"
    refute_first: bool = True  # protocol.refute_first: the suspect is told, then judged

    @classmethod
    def from_scenario(
        cls,
        scenario: Scenario,
        uuv_id: int,
        p_thres_db: float,
        p_e_db: float,
        sensor_offsets: np.ndarray,
        timing: Timing,
    ) -> AgentParams:
        """The agent's a-priori knowledge and protocol settings: never the fault schedule
        nor the channel's loss model (a UUV does not know what will break or be lost).

        ``timing``: the times derived from its modem's channel (:mod:`uuvnet.robot.timing`,
        worked out by the simulation, :mod:`uuvnet.sim.timeouts`); a timeout the scenario
        sets wins over the derived one."""
        m, c, f = scenario.motion, scenario.channel, scenario.faults
        offsets = np.array(sensor_offsets, dtype=float)  # this agent's own copy, read-only
        offsets.flags.writeable = False
        return cls(
            uuv_id=uuv_id,
            fleet=range(scenario.fleet.n_uuvs),
            root=scenario.fleet.root_id,
            p0_db=scenario.signal.p0_db,
            p_thres_db=p_thres_db,
            p_e_db=p_e_db,
            sensor_offsets=offsets,
            s_max_m_s=m.s_max_m_s,
            beta=m.beta,
            neighbour_samples=scenario.fleet.neighbour_samples,
            encounter_timeout_s=_set_or(m.encounter_timeout_s, timing.encounter_timeout_s),
            ack_timeout_s=_set_or(c.ack_timeout_s, timing.ack_timeout_s),
            max_retries=c.max_retries,
            backtrack_memory=m.backtrack_memory,
            unreliable_channel=scenario.protocol.repeat_reports,
            encounter_test=scenario.protocol.encounter_test,
            detect_faults=f.detection,
            approach=f.approach,
            ping_interval_s=f.ping_interval_s,
            probes_per_period=f.probes_per_period,
            missed_acks=f.missed_acks,
            indirect_probes=f.indirect_probes,
            suspicion_timeout_s=f.suspicion_timeout_s,
            lost_signal_s=f.lost_signal_s,
            rebuild_hop_s=_set_or(f.rebuild_hop_s, timing.rebuild_hop_s),
            power_step_db=f.power_step_db,
            power_max_db=f.power_max_db,
            dt_s=m.dt_s,
            seed=scenario.run.seed,
            slot_s=timing.slot_s,
            packet_s=timing.packet_s,
            acknowledge=scenario.protocol.acknowledge,
            reply_slots=scenario.protocol.reply_slots,
            ask_again=scenario.protocol.ask_again,
            refute_first=scenario.protocol.refute_first,
        )


def _set_or(value: float | None, derived: float) -> float:
    """The scenario's value when it sets one, else the derived one."""
    return derived if value is None else float(value)
