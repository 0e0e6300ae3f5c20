"""The acoustic modem an agent holds: the one Modem type of uuvnet."""

from __future__ import annotations

from uuvnet.acoustics.mailbox import Mailbox
from uuvnet.acoustics.messages import Message


class Modem:
    """A UUV's acoustic modem: ``send`` returns at once, deliveries land in ``inbox``.

    It holds only its id, its inbox, the shared outgoing store and an ``enabled`` flag;
    no reference to the channel or to the world.
    """

    __slots__ = ("uuv_id", "inbox", "_outbox", "enabled")

    def __init__(self, uuv_id: int, inbox: Mailbox, outbox: Mailbox) -> None:
        self.uuv_id = uuv_id
        self.inbox = inbox
        self._outbox = outbox
        self.enabled = True

    def send(self, msg: Message) -> None:
        """Queue ``msg`` for transmission now; a disabled modem silently sends nothing."""
        if msg.sender != self.uuv_id:
            raise ValueError(f"modem {self.uuv_id} cannot send a message from {msg.sender}")
        if self.enabled:
            self._outbox.put((self.uuv_id, msg))
