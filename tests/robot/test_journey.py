"""The mutual encounter test of robot/journey.py (model §3, §7; docs/protocol.md): both
measurements above P_e, one each. The journey's activities are generators of plain
requests (robot/requests.py), so these tests step them by hand on a real agent of a
`quick` fleet, hand it six readings per sample and read the messages it sends: nothing
runs but the code under test.

Readings: P_e is 100 dB (eq 7 at epsilon = 1 m, nominal P0 = 100 dB); ``ABOVE`` has a
six-sensor mean (eq 6) of 101 dB, ``BELOW`` of 98 dB, each with a gradient along +x.
"""

from __future__ import annotations

import numpy as np
import pytest

from uuvnet.app.scenarios import load_scenario_with_path
from uuvnet.robot.autopilot import Wake
from uuvnet.robot.journey import Journey
from uuvnet.robot.messages import EncounterReply, EncounterRequest
from uuvnet.robot.requests import AUTOPILOT, SENSE, SPAWN, FirstOf
from uuvnet.sim.simulation import Simulation

ABOVE = np.array([104.0, 98.0, 101.0, 101.0, 101.0, 101.0])  # mean 101 dB
BELOW = np.array([101.0, 95.0, 98.0, 98.0, 98.0, 98.0])  # mean 98 dB
MOVER, TARGET, ME = 5, 7, 3


def _agent(overrides: dict | None = None):
    """UUV 3 of `quick` seed 1, never run; its journey's sends recorded, not sent."""
    scenario, path = load_scenario_with_path("quick", overrides)
    sim = Simulation(scenario, 1, base_dir=path.parent, record_trajectory=False)
    agent = sim.agents[ME]
    sent: list[tuple[type, int | None, dict]] = []
    agent.travel._send = lambda cls, to=None, **f: sent.append((cls, to, f))
    return sim, agent, sent


def _replies(sent) -> list[bool]:
    return [f["confirmed"] for cls, _, f in sent if cls is EncounterReply]


def _requests(sent) -> int:
    return sum(1 for cls, _, _ in sent if cls is EncounterRequest)


def _request_arrives(agent, mover: int = MOVER):
    """The target's side: ``mover``'s request arrives; the watch it spawned (or None)."""
    before = len(agent.effects)
    agent.travel.on_encounter_request(EncounterRequest(sender=mover, epoch=0, p0_db=100.0, to=ME))
    spawned = [a for kind, a, _ in agent.effects[before:] if kind == SPAWN]
    return spawned[0] if spawned else None


def _feed(agent, watch, readings: list[np.ndarray | None], mover: int = MOVER) -> int:
    """Step a target's watch, one sample of ``mover`` per SENSE it yields, until it ends;
    how many samples it took."""
    taken = 0
    request = next(watch)
    while True:
        assert request is SENSE
        r = readings[taken]
        agent.body.latest = {} if r is None else {mover: r}
        taken += 1
        try:
            request = watch.send(None)
        except StopIteration:
            return taken


def first_answer(agent, readings) -> tuple[bool, int]:
    """The target's answer to one request, given the readings of its next samples, and
    how many samples it used."""
    sent_before = len(_replies(agent._sent))
    taken = _feed(agent, _request_arrives(agent), readings)
    return _replies(agent._sent)[sent_before], taken


@pytest.fixture
def target():
    _, agent, sent = _agent()
    agent._sent = sent
    return agent


class _SecondLook(Journey):
    """Planted fault: a target that, its first reading below P_e, takes a second one."""

    def _watch_encounter(self, mover, epoch):
        host, body = self.host, self.body
        ok = False
        for _ in range(2):
            yield body.sense((mover,))
            r = body.latest.get(mover)
            if r is not None and float(r.mean()) > self.p_e_for(mover):
                ok = True
                break
        self.watching.discard(mover)
        self._send(EncounterReply, to=mover, confirmed=ok, incarnation=host.members.incarnation)


# ------------------------------------------------------------------ the target's side


def test_the_target_answers_from_its_first_reading_only(target):
    """A reading below P_e, then one above: the answer is "not yet" from that one
    reading; the next request is answered from its own first reading (above: confirmed).
    Not detected at all is "not yet" too."""
    assert first_answer(target, [BELOW, ABOVE]) == (False, 1)
    assert first_answer(target, [ABOVE]) == (True, 1)
    assert MOVER in target.encountered
    assert first_answer(target, [None, ABOVE])[0] is False


def test_negative_control_a_target_that_takes_a_second_reading_is_caught(target):
    """The check above on a planted target that looks twice: it confirms from the
    second reading, so ``first_answer(...) == (False, 1)`` fails for it."""
    planted = _SecondLook(target, target.detector)
    planted._send = target.travel._send
    target.travel = planted
    assert first_answer(target, [BELOW, ABOVE]) == (True, 2)


def test_a_repeated_request_during_the_reading_is_answered_once(target):
    """The same mover's request arrives again while the target takes its reading for
    it: no second watch, one answer."""
    watch = _request_arrives(target)
    assert next(watch) is SENSE
    assert _request_arrives(target) is None  # already watching this mover
    target.body.latest = {MOVER: ABOVE}
    with pytest.raises(StopIteration):
        watch.send(None)
    assert _replies(target._sent) == [True]
    assert _request_arrives(target) is not None  # answered: a new request, a new watch


def test_the_window_key_restores_the_sampling_target():
    """``protocol.encounter_test = "window"``: the baseline target samples the mover for
    up to int(0.75 * 2 s / 0.3 s) = 5 readings and confirms at any above P_e, so
    below, below, above confirms (3 readings) and five below say "not yet"."""
    _, agent, sent = _agent({"protocol.encounter_test": "window"})
    agent._sent = sent
    assert agent.params.encounter_test == "window"
    assert first_answer(agent, [BELOW, BELOW, ABOVE]) == (True, 3)
    assert first_answer(agent, [BELOW] * 5) == (False, 5)


def test_the_target_scales_p_e_by_the_movers_raised_power(target):
    """Section 4.3, ``UUVAgent.p_e_for``: P_e + P0_mover - P0 = 100 + 110 - 100 = 110 dB
    for a mover whose messages carry 110 dB. A reading of 105 dB (5 dB above the nominal
    P_e, 5 dB below the scaled one) is "not yet", 111 dB confirms. Checked by planting
    the sign flip (P_e - (P0_mover - P0) = 90 dB) in agent.py: 105 dB then confirms and
    this test fails (the mover shares the mistake, so a run alone does not show it)."""
    target.p0_of[MOVER] = 110.0
    assert target.p_e_for(MOVER) == pytest.approx(110.0)
    assert target.p_e_for(TARGET) == pytest.approx(100.0)  # never heard: nominal
    assert first_answer(target, [ABOVE + 4.0]) == (False, 1)  # mean 105 dB
    assert first_answer(target, [ABOVE + 10.0]) == (True, 1)  # mean 111 dB


# ------------------------------------------------------------------ the mover's side


def _mover(overrides: dict | None = None):
    _, agent, sent = _agent(overrides)
    visit = agent.travel._visit(TARGET)
    assert next(visit) is AUTOPILOT
    return agent, sent, visit


def _reached(readings) -> Wake:
    return Wake("reached", readings, (), 1)


def test_the_mover_engages_its_autopilot_with_p_e_scaled_by_the_targets_power():
    """The mover's threshold for a target at 110 dB: 100 + 110 - 100 = 110 dB (by hand),
    handed to its autopilot. Checked by planting the sign flip in agent.py (90 dB)."""
    _, agent, _ = _agent()
    agent.p0_of[TARGET] = 110.0
    visit = agent.travel._visit(TARGET)
    assert next(visit) is AUTOPILOT
    assert agent.body.take_engagement().p_e_db == pytest.approx(110.0)


def test_after_not_yet_the_mover_asks_again_only_from_a_fresh_reading_above_p_e():
    """Its request came from the autopilot's reading above P_e; the "not yet" arrives
    before any new sample: it must not ask again from that reading but hand over to the
    autopilot, and ask only when the autopilot wakes it with a new reading above P_e.
    Checked by planting a mover that asks again at once from its last readings: the
    first ``_requests(sent) == 1`` fails."""
    agent, sent, visit = _mover()
    wait = visit.send(_reached(ABOVE))
    assert isinstance(wait, FirstOf) and _requests(sent) == 1
    agent.travel.reply.succeed(False)  # "not yet", before my next sample
    assert visit.send((1, False)) is AUTOPILOT
    assert _requests(sent) == 1
    wait = visit.send(_reached(ABOVE + 0.5))  # a new reading above P_e
    assert isinstance(wait, FirstOf) and _requests(sent) == 2


def test_a_reading_above_p_e_taken_while_waiting_is_the_next_ask_one_below_is_not():
    """While its request waits the mover keeps sensing. A "not yet" after a sample above
    P_e asks again from that sample (taken after the request: fresh); after a sample
    below P_e it waits for the autopilot's next reading above. One request per reading."""
    agent, sent, visit = _mover()
    visit.send(_reached(ABOVE))
    agent.body.latest = {TARGET: ABOVE + 0.5}
    wait = visit.send((0, None))  # my next sample: above, my request still waits
    assert isinstance(wait, FirstOf) and _requests(sent) == 1
    agent.travel.reply.succeed(False)
    wait = visit.send((1, False))
    assert isinstance(wait, FirstOf) and _requests(sent) == 2  # from the waiting sample
    agent.body.latest = {TARGET: BELOW}
    visit.send((0, None))  # below: eq 17 moves me closer
    agent.travel.reply.succeed(False)
    assert visit.send((1, False)) is AUTOPILOT  # no fresh reading above: no request
    assert _requests(sent) == 2


def test_a_sample_of_the_instant_of_the_not_yet_counts_as_fresh():
    """Without propagation delay the target's reply and my own sample of the same tick
    come at one instant, in either order. Reply first: the sample, taken after my
    request and not yet steered from, is the next ask (the same as sample first), so the
    order of events does not change the test."""
    agent, sent, visit = _mover()
    visit.send(_reached(ABOVE))
    agent.body.latest = {TARGET: ABOVE + 0.5}  # the world's sample of this tick
    agent.travel.reply.succeed(False)  # ... and the reply, resumed first
    wait = visit.send((1, False))
    assert isinstance(wait, FirstOf) and _requests(sent) == 2


def test_the_window_key_restores_the_mover_that_waits_for_a_reading_after_the_answer():
    """The baseline mover never asks from a sample taken while it waited: on "not yet"
    it hands over to the autopilot (the same steps asked again from that sample above)."""
    agent, sent, visit = _mover({"protocol.encounter_test": "window"})
    visit.send(_reached(ABOVE))
    agent.body.latest = {TARGET: ABOVE + 0.5}
    visit.send((0, None))
    agent.travel.reply.succeed(False)
    assert visit.send((1, False)) is AUTOPILOT
    assert _requests(sent) == 1


def test_the_first_reading_above_p_e_of_a_visit_is_reported_once():
    """``encounter_above`` (telemetry, the start of ``encounter_ticks``): once per visit,
    however many requests follow."""
    agent, sent, visit = _mover()
    visit.send(_reached(ABOVE))
    agent.travel.reply.succeed(False)
    visit.send((1, False))
    visit.send(_reached(ABOVE))
    queue = agent.telemetry._queue
    assert [r[1] for r in queue].count("encounter_above") == 1
    assert _requests(sent) == 2
