"""Tree-ready time, encounter handshake latency and BFS re-broadcasts in the run results
(uuvnet/sim/handshakes.py), checked against the channel's own message log."""

from __future__ import annotations

import numpy as np
import pytest

from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.core.observe import Observer
from uuvnet.robot.messages import EncounterRequest, HopCount
from uuvnet.sim.handshakes import HandshakeClock
from uuvnet.sim.simulation import Simulation


class _MessageLog(Observer):
    """Every delivery the channel reports: (t_sent, t_arrival, kind, sender, receiver)."""

    wants_messages = True

    def __init__(self) -> None:
        self.log: list[tuple[float, float, str, int, int]] = []
        self.events: list = []  # every event, the transient kinds too (core.observe)

    def on_message(self, t_sent, t, kind, sender, receiver) -> None:
        self.log.append((t_sent, t, kind, sender, receiver))

    def on_event(self, event) -> None:
        self.events.append(event)


def _run(overrides: dict, seed: int = 0):
    scenario, path = load_scenario_with_path("quick", overrides)
    log = _MessageLog()
    result = Simulation(scenario, seed, base_dir=path.parent, observers=[log]).run()
    result.observed = log.events
    return result, log.log


def _req(sender: int, to: int) -> tuple[int, EncounterRequest]:
    return sender, EncounterRequest(sender=sender, epoch=0, p0_db=100.0, to=to)


# ------------------------------------------------------------------ the clock alone


def test_latency_runs_from_first_request_to_confirmation():
    c = HandshakeClock(0.3)
    c.on_sent(1.0, [_req(3, 7)])
    c.on_sent(1.3, [_req(3, 7)])  # a retry: the handshake still started at 1.0
    c.on_event(2.2, "encounter", 3, {"target": 7})
    s = c.summary({3: 1, 7: 1})
    assert s["encounter_latency_median_s"] == pytest.approx(1.2)
    assert s["encounters_confirmed"] == 1
    assert s["encounter_requests"] == 2
    assert s["encounter_requests_per_confirmed"] == 2.0


def test_a_new_target_restarts_the_handshake_and_waypoints_do_not_count():
    """Negative control of the reset: a mover that gave up target 7 (faulty) and then
    met 9 is timed from its first request to 9, not to 7."""
    c = HandshakeClock(0.3)
    c.on_sent(1.0, [_req(3, 7)])
    c.on_sent(5.0, [_req(3, 9)])
    c.on_event(5.6, "encounter", 3, {"target": 9})
    c.on_event(6.0, "encounter", 4, {"target": 3, "waypoint": True})  # no request
    s = c.summary({})
    assert s["encounters_confirmed"] == 1
    assert s["encounter_latency_max_s"] == pytest.approx(0.6)


def test_encounter_ticks_run_from_the_movers_first_reading_above_to_the_confirming_one():
    """Ticks of dt from a mover's ``encounter_above`` to its target's first
    ``encounter_confirmed`` for it: a new visit (above again) restarts the count, a
    repeated confirmation (a lost reply) and another target's confirmation do not count."""
    c = HandshakeClock(0.3)
    c.on_event(1.0, "encounter_above", 3, {"target": 7})
    c.on_event(1.3, "encounter_confirmed", 9, {"mover": 3})  # not my target
    c.on_event(1.9, "encounter_confirmed", 7, {"mover": 3})  # 3 ticks
    c.on_event(2.5, "encounter_confirmed", 7, {"mover": 3})  # the same, again: no count
    c.on_event(4.0, "encounter_above", 4, {"target": 7})
    c.on_event(5.0, "encounter_above", 4, {"target": 7})  # a new visit restarts it
    c.on_event(5.3, "encounter_confirmed", 7, {"mover": 4})  # 1 tick
    s = c.summary({})
    assert s["encounter_ticks_median"] == pytest.approx(2.0)
    assert s["encounter_ticks_mean"] == pytest.approx(2.0)
    assert HandshakeClock(0.3).summary({})["encounter_ticks_median"] is None


def test_tree_ready_is_the_first_start_and_rebroadcasts_count_extra_floods():
    c = HandshakeClock(0.3)
    c.on_sent(0.5, [(1, HopCount(sender=1, epoch=0, p0_db=100.0))])  # not a request
    c.on_event(2.0, "start", 0, {"epoch": 0})
    c.on_event(9.0, "start", 0, {"epoch": 1})  # a rebuild's start: not the first
    s = c.summary({0: 1, 1: 3, 2: 2, 3: 0})
    assert s["tree_ready_s"] == 2.0
    assert s["bfs_rebroadcasts"] == 3 and s["reparented_uuvs"] == 2
    assert s["encounter_requests"] == 0
    assert s["encounter_latency_median_s"] is None
    assert s["encounter_requests_per_confirmed"] is None


# ------------------------------------------------------------------ in a run


@pytest.mark.parametrize("propagation", ["none", "constant"])
def test_run_results_agree_with_the_channel_log(propagation):
    r, log = _run({"channel.propagation": propagation})
    s = r.summary
    assert s["success"]
    # the root's start flood: its first transmission in the channel's own log
    starts = [t_sent for t_sent, _, kind, _, _ in log if kind == "start"]
    assert s["tree_ready_s"] == pytest.approx(min(starts), abs=1e-12)
    assert s["tree_ready_s"] < s["rendezvous_time_s"]
    # every request is counted once, as the channel counts its sends
    assert s["encounter_requests"] == s["messages_sent"]["encounter"]
    # one confirmed encounter per UUV but the root on a fault-free run
    confirmed = [e for e in r.events if e.kind == "encounter" and not e.data.get("waypoint")]
    assert s["encounters_confirmed"] == len(confirmed) >= s["n_uuvs"] - 1
    assert s["encounter_requests_per_confirmed"] >= 1.0
    # every handshake ends with a request the target received at most one
    # latency earlier: the longest handshake is bounded by the run
    assert 0.0 <= s["encounter_latency_median_s"] <= s["encounter_latency_max_s"]
    assert s["encounter_latency_max_s"] < s["rendezvous_time_s"]
    assert s["bfs_rebroadcasts"] == sum(max(0, b - 1) for b in s["bfs_broadcasts"].values())


def test_without_delay_a_handshake_lasts_whole_sensing_ticks_and_delay_adds_to_it():
    """With no propagation delay a request and the confirming reply happen at sense ticks
    (multiples of dt = 0.3 s): every latency is a whole number of ticks. A slow medium
    (c = 10 m/s, 0.1 s per metre each way) makes the tree slower and puts the reply's
    flight time into every handshake (latencies off the tick grid): a planted delay the
    metrics must see."""
    dt = 0.3
    r, _ = _run({"channel.propagation": "none"})
    s = r.summary
    assert s["tree_ready_s"] == pytest.approx(dt * round(s["tree_ready_s"] / dt), abs=1e-9)
    ticks = s["encounter_latency_max_s"] / dt
    assert ticks == pytest.approx(round(ticks), abs=1e-6)
    slow = _run({"channel.sound_speed_m_s": 10.0})[0].summary
    assert slow["success"]
    assert slow["tree_ready_s"] > s["tree_ready_s"] + 5.0
    off_grid = slow["encounter_latency_max_s"] / dt - round(slow["encounter_latency_max_s"] / dt)
    assert abs(off_grid) * dt > 0.005  # the reply's flight, d / c, on top of whole ticks


def test_rebroadcasts_appear_when_a_lossy_channel_forces_reparenting():
    """Loss delays hop counts, so some UUVs hear a shorter path later and broadcast
    again (Algorithm 1 line 9): the counter must rise above the loss-free run's."""
    clean = _run({}, seed=1)[0].summary
    # the trees are built in the first seconds; at 30 % loss the rest of the run is a
    # storm of stops (docs/findings.md), which says nothing about Algorithm 1's counter
    short = {"channel.loss_probability": 0.3, "run.t_max_s": 60.0}
    lossy = [_run(short, seed=s)[0].summary for s in range(3)]
    assert clean["bfs_rebroadcasts"] == 0
    assert max(x["bfs_rebroadcasts"] for x in lossy) > 0
    assert all(np.isfinite(x["bfs_rebroadcasts"]) for x in lossy)


@pytest.mark.parametrize("test", ["one_reading", "window"])
def test_the_target_decides_from_its_first_reading_after_the_request(test):
    """From the outside, against the channel's own log: every confirming reading of a
    target (``encounter_confirmed``) is its first sample after the mover's last request
    arrived, less than one tick later, with ``protocol.encounter_test = "one_reading"``;
    the encounter test then lasts whole ticks, at least one. Negative control: the
    ``window`` baseline confirms from later samples of its watch too (a target that
    waits for a second reading fails the first assertion the same way)."""
    dt = 0.3
    r, log = _run({"protocol.encounter_test": test})
    assert r.summary["success"]
    arrivals: dict[tuple[int, int], list[float]] = {}
    for _, t, kind, sender, receiver in log:
        if kind == "encounter":
            arrivals.setdefault((sender, receiver), []).append(t)
    waits = []
    assert not [e for e in r.events if e.kind == "encounter_confirmed"]  # (transient)
    for e in r.observed:
        if e.kind == "encounter_confirmed":
            last = max(t for t in arrivals[(e.data["mover"], e.uuv)] if t <= e.t)
            waits.append(e.t - last)
    assert len(waits) >= r.summary["n_uuvs"] - 1
    if test == "one_reading":
        assert max(waits) < dt
        ticks = r.summary["encounter_ticks_median"]
        assert ticks >= 1.0 - 1e-9
    else:
        assert max(waits) > dt


def test_the_one_reading_test_is_stricter_than_the_window():
    """One reading each side asks more often than a target that samples a window, and
    takes longer from the first reading above P_e to the confirmation (quick, seeds 0-2:
    requests per confirmed encounter and the run mean of ``encounter_ticks``)."""
    one = [_run({}, seed=s)[0].summary for s in range(3)]
    window = [_run({"protocol.encounter_test": "window"}, seed=s)[0].summary for s in range(3)]
    per = "encounter_requests_per_confirmed"
    assert np.mean([x[per] for x in one]) > np.mean([x[per] for x in window]) + 0.3
    mean = "encounter_ticks_mean"
    assert np.mean([x[mean] for x in one]) > np.mean([x[mean] for x in window])
