"""A one-reader FIFO of messages: a modem's inbox and the channel's outbox."""

from __future__ import annotations

from collections import deque

import simpy


class Mailbox:
    """FIFO of messages with one reader: a lighter ``simpy.Store`` for modems.

    ``put`` hands an item straight to a waiting reader (one event) or queues it; ``get``
    returns an event that fires with the next item.
    """

    __slots__ = ("_env", "items", "_getter")

    def __init__(self, env: simpy.Environment) -> None:
        self._env = env
        self.items: deque = deque()
        self._getter: simpy.Event | None = None

    def put(self, item) -> None:
        getter = self._getter
        if getter is not None:
            self._getter = None
            getter.succeed(item)
        else:
            self.items.append(item)

    def get(self) -> simpy.Event:
        event = self._env.event()
        if self.items:
            event.succeed(self.items.popleft())
        elif self._getter is not None:
            raise RuntimeError("a Mailbox has one reader")
        else:
            self._getter = event
        return event
