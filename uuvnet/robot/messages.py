"""The protocol's messages, exchanged by UUVs over the acoustic channel (model §5).

Each is a :class:`~uuvnet.acoustics.header.Header` (``sender``, ``to``, ``kind``, ``bits``:
all the channel reads); the rest is the protocol's own. ``to`` names the addressee of a
unicast (the channel delivers it to that UUV only, but it occupies the medium for every
listener). Every message carries the sender's tree ``epoch`` (so messages of an abandoned
tree are ignored), its current emission power ``p0_db`` (so a receiver scales the
encounter threshold P_e for that emitter, section 4.3) and piggybacked membership
``gossip``; the 64-bit header on the wire holds kind, sender, addressee, epoch and power.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from uuvnet.acoustics.header import Header

HEADER_BITS = 64  # kind, sender, addressee, epoch, power
ID_BITS = 16

#: membership claims carried by messages: (member, incarnation, status) with status
#: 0 alive, 1 suspect, 2 faulty (see uuvnet.robot.membership)
Claims = tuple[tuple[int, int, int], ...]
#: waypoint claims (4.3.2): (member, its incarnation when named); an alive claim at a
#: higher incarnation refutes one (a healthy UUV wrongly named is taken back)
Waypoints = frozenset[tuple[int, int]]


@dataclass(frozen=True, slots=True)
class Message(Header):
    """Common fields of every protocol message."""

    kind: ClassVar[str] = "message"
    sender: int
    epoch: int
    p0_db: float
    to: int | None = None
    #: membership claims piggybacked on any message (Lifeguard): suspicions, refutations
    #: and confirmations, each sent a bounded number of times
    gossip: Claims = ()

    def payload_bits(self) -> int:
        return 0

    @property
    def bits(self) -> int:
        """Size on the wire, for the modem's bitrate delay."""
        return HEADER_BITS + self.payload_bits() + 2 * ID_BITS * len(self.gossip)


@dataclass(frozen=True, slots=True)
class HopCount(Message):
    """Algorithm 1 flood: the sender's hop count to the root and its path to the root.

    ``path`` lists the sender's ancestors from its parent up to the root (empty for the
    root). ``heard`` is the set of UUVs the sender measured above P_thres, so a receiver
    can check the mutual-neighbour condition of section 3.3 without another round.
    """

    kind: ClassVar[str] = "hop_count"
    hops: int = 0
    path: tuple[int, ...] = ()
    heard: frozenset[int] = field(default_factory=frozenset)
    root: int = 0
    #: a repeat names the neighbours it asks again (only they answer); empty: everyone
    ask: frozenset[int] = field(default_factory=frozenset)

    def payload_bits(self) -> int:
        return 8 + ID_BITS * (1 + len(self.path) + len(self.heard) + len(self.ask))


@dataclass(frozen=True, slots=True)
class ParentAck(Message):
    """Reply to a hop count: the child registers with its parent, or declines/leaves;
    ``mutual``: the answering UUV heard the sender too (false: a stranger's decline)."""

    kind: ClassVar[str] = "parent_ack"
    accept: bool = True
    mutual: bool = True

    def payload_bits(self) -> int:
        return 2


@dataclass(frozen=True, slots=True)
class SubtreeReport(Message):
    """Convergecast towards the root: the sender's descendants (leaf to root)."""

    kind: ClassVar[str] = "subtree_report"
    descendants: frozenset[int] = field(default_factory=frozenset)
    waypoints: Waypoints = field(default_factory=frozenset)  # static faulty, 4.3.2
    edges: tuple[tuple[int, int], ...] = ()  # (descendant, its parent): the subtree's shape
    #: the subtree's mutual neighbours (the root starts only when each is in the tree)
    reach: frozenset[int] = field(default_factory=frozenset)
    version: int = 0  # the sender's report count this epoch (its acknowledgement names it)

    def payload_bits(self) -> int:
        n = 1 + len(self.descendants) + 2 * len(self.waypoints) + 2 * len(self.edges)
        return ID_BITS * (n + len(self.reach)) + 8


@dataclass(frozen=True, slots=True)
class ReportAck(Message):
    """Parent to child: your subtree report ``version`` arrived (protocol.acknowledge)."""

    kind: ClassVar[str] = "report_ack"
    version: int = 0

    def payload_bits(self) -> int:
        return 8


@dataclass(frozen=True, slots=True)
class Start(Message):
    """Flooded down the tree by the root once the tree is complete: Algorithm 2 begins."""

    kind: ClassVar[str] = "start"


@dataclass(frozen=True, slots=True)
class Stop(Message):
    """Flooded by the UUV that detected a fault or a broken link: stop and rebuild.

    ``epoch`` is the new tree's epoch; ``members`` the membership claims (UUVs confirmed
    faulty are discarded; alive claims at a higher incarnation take a UUV back);
    ``root`` the root of the new tree (a faulty root is replaced by the detecting UUV);
    ``power_db`` the emission power every UUV uses for the rebuild; ``hops`` how many
    forwards the flood has made (the rebuild's progress, for the isolation delay).
    """

    kind: ClassVar[str] = "stop"
    root: int = 0
    members: Claims = ()
    waypoints: Waypoints = field(default_factory=frozenset)
    power_db: float = 100.0
    reason: str = ""
    hops: int = 0

    @property
    def faulty(self) -> frozenset[int]:
        """UUVs the new tree leaves out (confirmed faulty)."""
        return frozenset(m for m, _inc, status in self.members if status == 2)

    def payload_bits(self) -> int:
        return ID_BITS * (1 + 2 * len(self.members) + 2 * len(self.waypoints)) + 24


@dataclass(frozen=True, slots=True)
class EncounterRequest(Message):
    """Mover to target: "I measure you above P_e"; the target checks the reverse.

    ``waypoints`` are the static faulty UUVs the mover has met on its way (4.3.2), so the
    ancestors it meets stop waiting for them.
    """

    kind: ClassVar[str] = "encounter"
    waypoints: Waypoints = field(default_factory=frozenset)
    claims: Claims = ()  # what the mover believes of the target (a suspicion to refute)

    def payload_bits(self) -> int:
        return ID_BITS * (2 * len(self.waypoints) + 2 * len(self.claims))


@dataclass(frozen=True, slots=True)
class EncounterReply(Message):
    """Target to mover: the encounter is confirmed (both sides above P_e) or not yet."""

    kind: ClassVar[str] = "encounter_reply"
    confirmed: bool = False
    waypoints: Waypoints = field(default_factory=frozenset)  # known static faulty
    incarnation: int = 0  # the target's

    def payload_bits(self) -> int:
        return 1 + ID_BITS * (1 + 2 * len(self.waypoints))


@dataclass(frozen=True, slots=True)
class Ping(Message):
    """A membership probe (section 4.3.1; SWIM's ping). ``origin`` is the UUV that asked
    for it when the sender relays an indirect probe (-1: the sender's own); ``claims``
    what the prober believes of the addressee, so a suspected UUV learns it and refutes.
    """

    kind: ClassVar[str] = "ping"
    priority: ClassVar[int] = 1  # probes wait behind the protocol's messages
    seq: int = 0
    origin: int = -1
    claims: Claims = ()

    def payload_bits(self) -> int:
        return 32 + 2 * ID_BITS * len(self.claims)


@dataclass(frozen=True, slots=True)
class PingAck(Message):
    """A healthy UUV acknowledges every ping addressed to it with its incarnation; a
    helper forwards an indirect probe's acknowledgement to its ``origin``."""

    kind: ClassVar[str] = "ping_ack"
    priority: ClassVar[int] = 1  # probes wait behind the protocol's messages
    seq: int = 0
    origin: int = -1
    subject: int = -1  # the UUV that acknowledged (the sender, or relayed by it)
    incarnation: int = 0
    standing: bool = False  # the subject stands still (waiting for its descendants)

    def payload_bits(self) -> int:
        return 32 + 2 * ID_BITS + 1


@dataclass(frozen=True, slots=True)
class PingReq(Message):
    """SWIM's ping-req: "probe ``target`` for me" (an indirect probe)."""

    kind: ClassVar[str] = "ping_req"
    priority: ClassVar[int] = 1  # probes wait behind the protocol's messages
    seq: int = 0
    target: int = 0
    claims: Claims = ()

    def payload_bits(self) -> int:
        return 16 + ID_BITS + 2 * ID_BITS * len(self.claims)


@dataclass(frozen=True, slots=True)
class Announce(Message):
    """A broadcast membership update: a confirmed fault or waypoint, or an alive claim,
    for the UUVs around (those that will pass there later need not rediscover it); an
    accusation or a refutation is passed on ``hops`` more times (each receiver forwards a
    claim it had not passed on yet, with one hop less)."""

    kind: ClassVar[str] = "announce"
    claims: Claims = ()
    waypoints: Waypoints = field(default_factory=frozenset)
    hops: int = 0

    def payload_bits(self) -> int:
        return ID_BITS * (2 * len(self.claims) + 2 * len(self.waypoints)) + 4


MESSAGE_KINDS: tuple[str, ...] = tuple(
    cls.kind
    for cls in (
        HopCount,
        ParentAck,
        SubtreeReport,
        ReportAck,
        Start,
        Stop,
        EncounterRequest,
        EncounterReply,
        Ping,
        PingAck,
        PingReq,
        Announce,
    )
)
Message.vocabulary = MESSAGE_KINDS  # the channel lists each kind from the first message on
