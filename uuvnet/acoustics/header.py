"""What the channel reads of a message: its header (model §5).

The channel carries objects of a :class:`Header` subclass and reads four things of each:
``sender`` (whose transmitter, whose audience), ``to`` (the addressee of a unicast, or
``None`` for a broadcast), ``kind`` (the key of its counters) and ``bits`` (its size on the
wire, hence its time on the air). Physically every message is a broadcast: ``to`` makes the
channel deliver it to that UUV only, while it occupies the medium at every listener.
Everything else a message holds, and the list of the kinds a protocol has, belong to the
protocol (:mod:`uuvnet.robot.messages`); the channel reads none of it.
"""

from __future__ import annotations

from typing import ClassVar

__all__ = ["Header"]


class Header:
    """The header every message carried by the channel has (a base class, no fields).

    A subclass provides ``sender`` and ``to`` (as dataclass fields, say, in the order its
    protocol wants) and ``bits``; ``kind`` names the class. ``vocabulary`` may list every
    kind of the subclass's protocol: from the first message of that protocol on, the
    channel's counters list each of them (at 0 until one is counted), so a summary shows
    the same kinds whatever was sent; a kind outside it is listed from its first send on.
    """

    __slots__ = ()

    kind: ClassVar[str] = "message"
    vocabulary: ClassVar[tuple[str, ...]] = ()
    #: the modem's queue sends the lowest first (then the oldest): 0 for a protocol's own
    #: messages, higher for background traffic such as membership probes
    priority: ClassVar[int] = 0
    sender: int
    to: int | None

    @property
    def bits(self) -> int:
        """Size on the wire (bits), for the modem's bitrate delay."""
        raise NotImplementedError
