"""Per-UUV handles: a telemetry handle reports for its own UUV only, the feed drains each."""

from __future__ import annotations

import pytest
import simpy

from uuvnet.robot.ports import Telemetry, TelemetryFeed


def test_a_telemetry_handle_reports_only_for_its_own_uuv():
    env = simpy.Environment()
    feed = TelemetryFeed()
    mine, other = feed.handle(env, 1), feed.handle(env, 2)
    env.timeout(2.5).callbacks.append(lambda _ev: mine.emit("arrived", 1, epoch=0))
    env.run(until=3)
    other.emit("stop", 2, epoch=1)
    with pytest.raises(ValueError, match="u1 cannot report for u2"):
        mine.emit("arrived", 2)
    assert feed.drain(1) == [(2.5, "arrived", 1, {"epoch": 0})]
    assert feed.drain(1) == []  # drained once
    assert feed.drain(2) == [(3, "stop", 2, {"epoch": 1})]
    # the handle can append, nothing more: no drain, no way to the feed or to u2's events
    assert not hasattr(Telemetry, "drain") and not hasattr(mine, "__dict__")
    assert {type(getattr(mine, s)) for s in Telemetry.__slots__} == {
        int,
        simpy.Environment,
        type(mine._queue),
    }
