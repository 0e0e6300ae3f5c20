"""The acoustic modem an agent holds: the one Modem type of uuvnet, and its outbox."""

from __future__ import annotations

from collections import deque
from typing import Protocol

from uuvnet.acoustics.header import Header
from uuvnet.acoustics.mailbox import Mailbox


class Sink(Protocol):
    """Where a modem puts ``(sender, message)`` pairs: an :class:`Outbox` or a Mailbox."""

    def put(self, item: tuple[int, Header]) -> None: ...


class Outbox:
    """One modem's own outgoing queue: the modem appends, whoever runs the channel drains.

    A plain FIFO with no callback: holding it reaches nothing but this modem's own
    unsent messages (the simulation drains it right after the agent's step, at the
    instant of the send).
    """

    __slots__ = ("items",)

    def __init__(self) -> None:
        self.items: deque[tuple[int, Header]] = deque()

    def put(self, item: tuple[int, Header]) -> None:
        self.items.append(item)

    def __len__(self) -> int:
        return len(self.items)


class Modem:
    """A UUV's acoustic modem: ``send`` returns at once, deliveries land in ``inbox``.

    It holds only its id, its inbox (None when a driver delivers to the agent's
    program instead), its outgoing sink and an ``enabled`` flag; no reference to the
    channel or to the world.
    """

    __slots__ = ("uuv_id", "inbox", "_outbox", "enabled")

    def __init__(self, uuv_id: int, inbox: Mailbox | None, outbox: Sink) -> None:
        self.uuv_id = uuv_id
        self.inbox = inbox
        self._outbox = outbox
        self.enabled = True

    def send(self, msg: Header) -> None:
        """Queue ``msg`` for transmission now; a disabled modem silently sends nothing."""
        if msg.sender != self.uuv_id:
            raise ValueError(f"modem {self.uuv_id} cannot send a message from {msg.sender}")
        if self.enabled:
            self._outbox.put((self.uuv_id, msg))
