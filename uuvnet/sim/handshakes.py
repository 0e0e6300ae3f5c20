"""Protocol timing seen from outside the agents: when the tree was ready and how long
the encounter handshakes took (docs/model.md §6, §7; docs/results.md).

The simulation feeds it every send (as it drains a modem's outbox, at the instant of the
send) and every event; it never looks inside an agent. An encounter handshake starts at
a mover's first encounter request to a target and ends when the mover reports the
confirmed encounter (paper 4.4); requests to another target in between restart it (the
mover gave the first target up).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from uuvnet.robot.messages import EncounterRequest, Message


class HandshakeClock:
    """Collects the tree-ready time and the encounter handshake latencies of one run."""

    def __init__(self) -> None:
        self.tree_ready_s: float | None = None
        self.requests = 0
        self.latencies: list[float] = []
        self._pending: dict[int, tuple[int | None, float]] = {}  # mover -> (target, t0)

    def on_sent(self, t: float, items: Iterable[tuple[int, Message]]) -> None:
        """Messages handed to the channel at time ``t`` (``(sender, message)`` pairs)."""
        for sender, msg in items:
            if isinstance(msg, EncounterRequest):
                self.requests += 1
                pending = self._pending.get(sender)
                if pending is None or pending[0] != msg.to:
                    self._pending[sender] = (msg.to, t)

    def on_event(self, t: float, kind: str, uuv: int | None, data: Mapping) -> None:
        """An agent's report: the root's first ``start`` (the start flood of Algorithm 2)
        marks the tree ready; a confirmed ``encounter`` ends its handshake."""
        if kind == "start" and self.tree_ready_s is None:
            self.tree_ready_s = t
        elif kind == "encounter" and not data.get("waypoint") and uuv is not None:
            pending = self._pending.pop(uuv, None)
            if pending is not None and pending[0] == data.get("target"):
                self.latencies.append(t - pending[1])

    def summary(self, bfs_broadcasts: Mapping[int, int]) -> dict:
        """The run-result keys (docs/results.md): tree-ready time, confirmed encounters,
        requests per confirmed encounter, handshake latency (median, mean, max) and the
        BFS re-broadcasts (a UUV's hop-count broadcasts beyond its first: re-parentings)."""
        lat = np.asarray(self.latencies, dtype=float)
        n = int(lat.size)
        extra = [max(0, int(b) - 1) for b in bfs_broadcasts.values()]
        return {
            "tree_ready_s": self.tree_ready_s,
            "encounters_confirmed": n,
            "encounter_requests": self.requests,
            "encounter_requests_per_confirmed": self.requests / n if n else None,
            "encounter_latency_median_s": float(np.median(lat)) if n else None,
            "encounter_latency_mean_s": float(lat.mean()) if n else None,
            "encounter_latency_max_s": float(lat.max()) if n else None,
            "bfs_rebroadcasts": int(sum(extra)),
            "reparented_uuvs": int(sum(1 for x in extra if x > 0)),
        }
