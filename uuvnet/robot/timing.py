"""The protocol's timeouts from the channel's numbers (docs/channel.md, "Protocol timeouts").

Runtime-free, pure functions of numbers: the bit rate (``inf`` allowed), the packet
sizes of the protocol (:mod:`uuvnet.robot.messages`), the propagation over the hearing
range, the MAC's wait and the processing delay. The simulation reads these numbers from
the resolved channel and the signal model (:mod:`uuvnet.sim.timeouts`) and hands the
result to every agent; nothing here reads a config.

* ``packet_s``: the longest routine packet on the air, ``longest_bits / bitrate``
  (a hop count listing its path and the neighbours it heard, :func:`hop_count_bits`);
* ``one_way_s = packet_s + propagation_s + mac_wait_s + processing_s``: the latest a
  request sent now is in its addressee's hands, when nothing else is in the way;
* ``answer_way_s``: the same for the short answer (:func:`answer_bits`);
* ``round_trip_s = one_way_s + answer_way_s``;
* ``ack_timeout_s = max(1 s, ACK_MARGIN * round_trip_s)``;
* ``encounter_timeout_s = max(2 s, ENCOUNTER_QUARTERS * round_trip_s + dt_s)``;
* ``rebuild_hop_s = max(0.5 s, one_way_s + TYPICAL_NEIGHBOURS * packet_s)``: one hop of
  a flood (a forward waits a random time of up to one longest packet per neighbour,
  docs/protocol.md, "Reply slots", then takes one way), the isolation delay's unit;
* ``slot_s``: one reply slot (docs/protocol.md, "Reply slots"): the short answer on the
  air, a guard of the propagation over the hearing range and the MAC's random backoff
  (``mac_backoff_s`` for ``aloha_backoff`` and ``carrier_sense``: it shifts each packet
  by up to that much, so slots narrower than it would overlap); 0 with an infinite bit
  rate.

The floors are the paper channel's values (1 s, 2 s: a UUV's own reaction time, not a
channel's); on the paper channel (infinite bit rate, about 0.01 s of propagation, no
MAC wait) the products stay far below them, so the derived values are exactly 1.0 and
2.0 and the paper's outcomes are those of the fixed timeouts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from uuvnet.robot.messages import EncounterReply, HopCount, ParentAck, PingAck

__all__ = [
    "ACK_FLOOR_S",
    "ACK_MARGIN",
    "ENCOUNTER_FLOOR_S",
    "ENCOUNTER_QUARTERS",
    "TYPICAL_NEIGHBOURS",
    "Timing",
    "air_time_s",
    "answer_bits",
    "derive",
    "hop_count_bits",
    "mac_wait_s",
    "parent_ack_bits",
]

#: the paper channel's ack timeout: a UUV's own reaction time, the least ever used
ACK_FLOOR_S = 1.0
#: the paper channel's encounter timeout, the least ever used
ENCOUNTER_FLOOR_S = 2.0
#: The ack timeout is this many worst-case round trips. The round trip already takes the
#: longest request, the whole MAC window on both sides and the full hearing range; the
#: second one leaves room for one more longest packet and its MAC wait queued ahead of
#: the answer (the answerer forwarding its own flood back to back, the sender's next
#: packet). A retry that comes too early is not free on a shared medium: it is one more
#: packet to collide with the late answer it did not wait for.
ACK_MARGIN = 2.0
#: The target of an encounter request answers "not yet" after 3/4 of the encounter
#: timeout (robot/journey.py), so the last quarter must hold a whole round trip, or the
#: mover counts a missed answer that was only late: the timeout is four round trips (and
#: the answer it waits for when the encounter is confirmed, one round trip and the
#: target's next reading, has a margin of four).
ENCOUNTER_QUARTERS = 4.0
#: Neighbours a UUV hears above P_thres, for the size of its hop count. The paper's
#: deployment (walk steps 0.6-0.9 r_s, spacing >= 0.5 r_s) gives at most 9 in paper seeds
#: 0-2 and 7 in quick seeds 0-3; 12 leaves room for a denser corner.
TYPICAL_NEIGHBOURS = 12
#: The per-hop bound of a rebuild on the paper channel (model §8, the isolation delay).
HOP_FLOOR_S = 0.5


def hop_count_bits(n_uuvs: int, neighbours: int = TYPICAL_NEIGHBOURS, claims: int = 0) -> int:
    """Bits of the longest hop count a fleet of ``n_uuvs`` sends, as a bound.

    Its path lists ancestors (at most the ``n_uuvs - 1`` others: a chain); its heard set
    the UUVs heard above P_thres (at most ``min(n_uuvs - 1, neighbours)``); ``claims``
    piggybacked membership claims. In the paper's scenario (50 UUVs) this is
    ``64 + 8 + 16 * (1 + 49 + 12) = 1064`` bits without claims, against 440 at the most
    in seeds 0-2 (a path of 20, 7 heard): a bound on the path, a typical heard set.
    """
    others = max(0, int(n_uuvs) - 1)
    msg = HopCount(
        sender=0,
        epoch=0,
        p0_db=0.0,
        path=tuple(range(others)),
        heard=frozenset(range(min(others, int(neighbours)))),
        gossip=((0, 0, 0),) * int(claims),
    )
    return msg.bits


def answer_bits(claims: int = 0) -> int:
    """Bits of the longest short answer: a ParentAck, a PingAck or a bare EncounterReply
    (the PingAck, 129 bits), with ``claims`` piggybacked membership claims."""
    gossip = ((0, 0, 0),) * int(claims)
    kinds = (ParentAck, PingAck, EncounterReply)
    return max(cls(sender=0, epoch=0, p0_db=0.0, gossip=gossip).bits for cls in kinds)


def parent_ack_bits() -> int:
    """Bits of a bare ParentAck (66)."""
    return ParentAck(sender=0, epoch=0, p0_db=0.0).bits


def air_time_s(bits: float, bitrate_bps: float) -> float:
    """Time ``bits`` occupy the medium (0.0 with an infinite bit rate)."""
    return 0.0 if math.isinf(bitrate_bps) else float(bits) / float(bitrate_bps)


def mac_wait_s(mac: str, backoff_s: float, packet_s: float, bitrate_bps: float) -> float:
    """The longest a packet waits for the MAC before it goes on the air.

    ``none`` and ``aloha`` send at once: 0. ``aloha_backoff`` waits at most ``backoff_s``.
    ``carrier_sense`` defers behind a packet it hears (at most the longest, ``packet_s``)
    and then waits at most ``backoff_s``. A MAC of a user's own is bounded as carrier
    sense (set the timeouts by hand if it waits longer). With an infinite bit rate no
    MAC acts (docs/channel.md): 0.
    """
    if math.isinf(bitrate_bps) or mac in ("none", "aloha"):
        return 0.0
    if mac == "aloha_backoff":
        return float(backoff_s)
    return float(backoff_s) + float(packet_s)


@dataclass(frozen=True, slots=True)
class Timing:
    """The protocol's times derived from one channel (s unless named otherwise)."""

    bitrate_bps: float
    longest_bits: int
    answer_bits: int
    packet_s: float  # the longest packet on the air
    answer_s: float  # the short answer on the air
    propagation_s: float  # over the hearing range
    mac_wait_s: float
    processing_s: float
    one_way_s: float  # a longest packet, sent now, in the addressee's hands
    answer_way_s: float  # the short answer, likewise
    round_trip_s: float
    ack_timeout_s: float
    encounter_timeout_s: float
    slot_s: float  # the short answer on the air, the propagation guard, the MAC backoff
    rebuild_hop_s: float  # one hop of a flood: a jittered forward, then one way


def derive(
    *,
    bitrate_bps: float,
    longest_bits: int,
    answer_bits: int,
    slot_bits: int,
    hearing_range_m: float,
    sound_speed_m_s: float,
    mac: str,
    mac_backoff_s: float,
    processing_s: float,
    dt_s: float,
) -> Timing:
    """The timeouts of the module docstring. ``sound_speed_m_s`` may be ``inf`` (no
    propagation delay); ``hearing_range_m`` is the distance at which a packet is still
    heard (the reading at P_thres - comm_margin_db)."""
    packet = air_time_s(longest_bits, bitrate_bps)
    answer = air_time_s(answer_bits, bitrate_bps)
    prop = 0.0 if math.isinf(sound_speed_m_s) else float(hearing_range_m) / sound_speed_m_s
    wait = mac_wait_s(mac, mac_backoff_s, packet, bitrate_bps)
    proc = float(processing_s)
    one_way = packet + prop + wait + proc
    answer_way = answer + prop + wait + proc
    round_trip = one_way + answer_way
    backoff = 0.0 if mac in ("none", "aloha") else float(mac_backoff_s)
    slot = 0.0 if math.isinf(bitrate_bps) else air_time_s(slot_bits, bitrate_bps) + prop + backoff
    return Timing(
        bitrate_bps=float(bitrate_bps),
        longest_bits=int(longest_bits),
        answer_bits=int(answer_bits),
        packet_s=packet,
        answer_s=answer,
        propagation_s=prop,
        mac_wait_s=wait,
        processing_s=proc,
        one_way_s=one_way,
        answer_way_s=answer_way,
        round_trip_s=round_trip,
        ack_timeout_s=max(ACK_FLOOR_S, ACK_MARGIN * round_trip),
        encounter_timeout_s=max(ENCOUNTER_FLOOR_S, ENCOUNTER_QUARTERS * round_trip + float(dt_s)),
        slot_s=slot,
        rebuild_hop_s=max(HOP_FLOOR_S, one_way + TYPICAL_NEIGHBOURS * packet),
    )
