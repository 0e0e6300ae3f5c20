"""Protocol timing seen from outside the agents: when the tree was ready and how long
the encounter handshakes took (docs/model.md §6, §7; docs/results.md).

The simulation feeds it every send (as it drains a modem's outbox, at the instant of the
send) and every event; it never looks inside an agent. An encounter handshake starts at
a mover's first encounter request to a target and ends when the mover reports the
confirmed encounter (paper 4.4); requests to another target in between restart it (the
mover gave the first target up).

The encounter test's own length, ``encounter_ticks``, is counted from the agents' telemetry
instead (no protocol field): from the mover's first reading above P_e on a visit
(``encounter_above``) to the target's reading that confirms it (``encounter_confirmed``),
in ticks of ``dt_s``. It measures the mutual test itself (model §3, §7), not the channel:
with one reading on each side it is 1 tick when the target's first reading is above P_e,
and grows by the readings that were not.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

from uuvnet.robot.messages import EncounterRequest, Message


class HandshakeClock:
    """Collects the tree-ready time and the encounter handshake latencies of one run."""

    def __init__(self, dt_s: float) -> None:
        self.dt_s = float(dt_s)
        self.tree_ready_s: float | None = None
        self.requests = 0
        self.latencies: list[float] = []
        self._pending: dict[int, tuple[int | None, float]] = {}  # mover -> (target, t0)
        self.encounter_ticks: list[float] = []
        self._above: dict[int, tuple[int | None, float]] = {}  # mover -> (target, t_above)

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
        marks the tree ready; a confirmed ``encounter`` ends its handshake. A mover's
        ``encounter_above`` (its first reading above P_e on a visit: a new visit restarts
        it) and its target's ``encounter_confirmed`` (the first confirming reading; a
        repeat for a lost reply does not count again) bound ``encounter_ticks``."""
        if kind == "start" and self.tree_ready_s is None:
            self.tree_ready_s = t
        elif kind == "encounter_above" and uuv is not None:
            self._above[uuv] = (data.get("target"), t)
        elif kind == "encounter_confirmed" and uuv is not None:
            mover = data.get("mover")
            above = self._above.get(mover)
            if above is not None and above[0] == uuv:
                del self._above[mover]
                # both readings fall on sensing ticks: a whole number of dt_s
                self.encounter_ticks.append(float(round((t - above[1]) / self.dt_s)))
        elif kind == "encounter" and not data.get("waypoint") and uuv is not None:
            pending = self._pending.pop(uuv, None)
            if pending is not None and pending[0] == data.get("target"):
                self.latencies.append(t - pending[1])

    def summary(self, bfs_broadcasts: Mapping[int, int]) -> dict:
        """The run-result keys (docs/results.md): tree-ready time, confirmed encounters,
        requests per confirmed encounter, handshake latency (median, mean, max), the
        encounter test's length in ticks (median, mean) and the BFS re-broadcasts (a
        UUV's hop-count broadcasts beyond its first: re-parentings)."""
        lat = np.asarray(self.latencies, dtype=float)
        n = int(lat.size)
        ticks = np.asarray(self.encounter_ticks, dtype=float)
        extra = [max(0, int(b) - 1) for b in bfs_broadcasts.values()]
        return {
            "tree_ready_s": self.tree_ready_s,
            "encounters_confirmed": n,
            "encounter_requests": self.requests,
            "encounter_requests_per_confirmed": self.requests / n if n else None,
            "encounter_latency_median_s": float(np.median(lat)) if n else None,
            "encounter_latency_mean_s": float(lat.mean()) if n else None,
            "encounter_latency_max_s": float(lat.max()) if n else None,
            "encounter_ticks_median": float(np.median(ticks)) if ticks.size else None,
            "encounter_ticks_mean": float(ticks.mean()) if ticks.size else None,
            "bfs_rebroadcasts": int(sum(extra)),
            "reparented_uuvs": int(sum(1 for x in extra if x > 0)),
        }
