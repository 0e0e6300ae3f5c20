"""The membership core without SimPy: SWIM's probe, ping-req, suspicion, confirmation,
and incarnation refutation (docs/model.md §8)."""

from __future__ import annotations

import math
import random

import pytest

from uuvnet.robot.membership import MIN_SUSPICION_SHARE, MOTION_DB, Membership, Status, Update


def test_direct_probe_acknowledged_leaves_member_alive():
    m = Membership(me=0)
    p = m.probe(5, now=0.0)
    assert m.acked(p.seq, incarnation=0, now=0.5) is None  # nothing new: alive at 0
    assert m.status(5) == Status.ALIVE and not m.probes


def test_missed_probe_goes_indirect_then_suspect_then_confirm():
    m = Membership(me=0, suspicion_timeout_s=4.0, indirect_probes=2)
    p = m.probe(5, now=0.0)
    kind, helpers = m.timed_out(p.seq, [1, 5, 2, 3], now=1.0)
    assert kind == "indirect" and helpers == (1, 2)  # never the member, at most 2
    kind, update = m.timed_out(p.seq, [1, 2, 3], now=3.0)
    assert kind == "suspect" and update == Update(5, 0, Status.SUSPECT)
    assert m.expired(now=6.9) == []  # silence alone is not proof before the timeout
    assert m.expired(now=7.0) == [5]
    assert m.confirm(5, now=7.0) == Update(5, 0, Status.FAULTY)
    assert m.faulty() == {5}


def test_indirect_ack_through_a_helper_refutes_occlusion():
    """An occluded member answers a helper's ping: no suspicion at all."""
    m = Membership(me=0)
    p = m.probe(5, now=0.0)
    m.timed_out(p.seq, [1], now=1.0)
    m.acked(p.seq, incarnation=0, now=1.5)
    assert m.status(5) == Status.ALIVE and m.raised == 0


def test_suspected_member_refutes_with_a_higher_incarnation():
    suspecter, suspect = Membership(me=0), Membership(me=5)
    suspecter.suspect(5, now=0.0)
    claim = suspecter.view[5]
    answer = suspect.apply(claim, now=0.1)
    assert answer == Update(5, 1, Status.ALIVE) and suspect.incarnation == 1
    assert suspecter.apply(answer, now=0.2) == answer
    assert suspecter.status(5) == Status.ALIVE and suspecter.expired(now=100.0) == []
    assert suspecter.cleared == 1


def test_wrongly_confirmed_member_comes_back():
    a, victim = Membership(me=0), Membership(me=5)
    a.confirm(5, now=0.0)
    back = victim.apply(a.view[5], now=1.0)
    assert back is not None and back.incarnation == 1
    a.apply(back, now=2.0)
    assert 5 not in a.faulty()


def test_stale_alive_claim_does_not_override_a_suspicion():
    """Negative control for the ordering: alive at the same incarnation loses."""
    m = Membership(me=0)
    m.suspect(5, now=0.0)
    assert m.apply(Update(5, 0, Status.ALIVE), now=1.0) is None
    assert m.status(5) == Status.SUSPECT


def test_table_carries_faults_and_refutations_not_suspicions():
    m = Membership(me=0)
    m.suspect(4, now=0.0)
    m.confirm(6, now=0.0)
    m.apply(Update(0, 0, Status.FAULTY), now=0.0)  # about me: refuted
    assert m.table() == (Update(0, 1, Status.ALIVE), Update(6, 0, Status.FAULTY))


def test_merge_is_order_independent():
    """Claims commute: any delivery order gives the same view (the fleet converges)."""
    rng = random.Random(7)
    for _ in range(200):
        updates = [
            Update(rng.randint(1, 4), rng.randint(0, 3), rng.choice(list(Status)))
            for _ in range(rng.randint(0, 8))
        ]
        views = []
        for _ in range(5):
            m = Membership(me=0)
            m.merge(rng.sample(updates, len(updates)), now=0.0)
            views.append(dict(m.view))
        assert all(v == views[0] for v in views)


# ---------------------------------------------------------------- evidence before probes


def test_a_member_with_recent_evidence_is_not_probed():
    """A message from a member within the probe interval is evidence: no probe. Control:
    the same member with no evidence is due."""
    m = Membership(me=0, probe_interval_s=2.0)
    m.message_from(5, now=9.0)
    assert m.next_probes(10.0, needed={5}) == []  # 1 s old
    assert m.next_probes(11.0, needed={5}) == [5]  # 2 s old: stale
    fresh = Membership(me=0, probe_interval_s=2.0)
    assert fresh.next_probes(10.0, needed={5}) == [5]


def test_only_needed_members_are_probed():
    m = Membership(me=0)
    assert m.next_probes(100.0, needed=set()) == []
    assert m.next_probes(100.0, needed={3}) == [3]


@pytest.mark.parametrize("change_db", [MOTION_DB + 0.5, MOTION_DB - 1.0])
def test_a_moving_signal_is_evidence_a_steady_one_is_not(change_db):
    """While I stand, a member whose mean reading moved by MOTION_DB moves: evidence (no
    broken UUV moves). A steady reading (a static beacon, or a UUV standing) is not."""
    m = Membership(me=0, probe_interval_s=2.0)
    m.observe({5: 85.0}, now=0.0)
    m.observe({5: 85.0 + change_db}, now=2.0)
    due = m.next_probes(2.0, needed={5})
    assert due == ([] if change_db >= MOTION_DB else [5])


def test_a_member_that_falls_silent_is_probed_first():
    """Heard above the loud threshold, then not detected at all: probed before the round
    robin's next member. A member only ever at the edge of detection is not 'silenced'."""
    m = Membership(me=0, per_period=1)
    m.observe({3: 90.0, 4: 70.0, 5: 90.0}, now=0.0, loud_db=80.0)
    silenced = m.observe({3: 90.0}, now=2.0, loud_db=80.0)
    assert silenced == {5}  # 4 was below the loud threshold: no news in its silence
    assert m.next_probes(2.0, needed={3, 4, 5}, urgent=silenced) == [5]
    assert set(m.silent) == {5}  # until it is detected again or answers


def test_silence_newer_than_the_evidence_makes_a_member_due():
    """A message 1 s ago, then a sample that misses the member: the silence is the newer
    news, so it is probed despite the fresh evidence; once detected again it is not."""
    m = Membership(me=0, probe_interval_s=2.0)
    m.observe({5: 90.0}, now=0.0, loud_db=80.0)
    m.message_from(5, now=1.0)
    m.observe({}, now=2.0, loud_db=80.0)
    assert m.next_probes(2.0, needed={5}) == [5]
    m.observe({5: 90.0}, now=2.5, loud_db=80.0)
    m.message_from(5, now=2.5)
    assert m.next_probes(3.0, needed={5}) == []


@pytest.mark.parametrize("per_period", [1, 2])
def test_probes_per_period_round_robin(per_period):
    m = Membership(me=0, per_period=per_period)
    picks = []
    for k in range(4):
        got = m.next_probes(10.0 * k, needed={2, 7, 9})
        assert len(got) == per_period
        picks += got
        for p in got:
            m.message_from(p, 10.0 * k + 1)  # answered; stale again by the next period
    assert picks[:4] == [2, 7, 9, 2]


def test_one_probe_per_period_round_robin():
    m = Membership(me=0, per_period=1)
    picks = []
    for k in range(4):
        (pick,) = m.next_probes(10.0 * k, needed={2, 7, 9})
        picks.append(pick)
        m.message_from(pick, 10.0 * k + 1)  # answered; stale again by the next period
    assert picks == [2, 7, 9, 2]


def test_a_member_whose_link_is_in_question_is_probed_despite_evidence():
    m = Membership(me=0)
    m.message_from(5, now=9.9)
    assert m.next_probes(10.0, needed={5}) == []
    assert m.next_probes(10.0, needed={5}, links={5}) == [5]


def test_helpers_come_from_the_route_first_then_the_loudest_without_a_sort():
    m = Membership(me=0, indirect_probes=3)
    m.observe({1: 80.0, 2: 95.0, 3: 90.0, 4: 85.0}, now=0.0)
    m.confirm(3, now=0.0)
    assert m.helpers([7], exclude={5}) == [7, 2, 4]  # 3 is faulty: never a helper


# ---------------------------------------------------------------- Lifeguard


@pytest.mark.parametrize("rule", [True, False])
def test_local_health_stretches_the_interval_and_the_waits(rule):
    """Lifeguard's multiplier: my probe of a member I hear answered only through a
    helper (others reach it, I do not) counts against me; a direct answer heals.
    Negative control: with the multiplier capped at zero nothing stretches."""
    m = Membership(me=0, probe_interval_s=2.0, ack_timeout_s=1.0)
    if not rule:
        m.health_cap = 0
    p = m.probe(5, now=0.0, loud=True)
    m.timed_out(p.seq, [1], now=2.0)
    m.acked(p.seq, incarnation=0, now=3.0)
    if rule:
        assert m.multiplier == 2 and m.interval_s == 4.0 and m.direct_wait_s == 4.0
        q = m.probe(5, now=10.0)
        m.acked(q.seq, incarnation=0, now=10.5)  # direct
        assert m.multiplier == 1 and m.interval_s == 2.0
    else:
        assert m.multiplier == 1 and m.interval_s == 2.0 and m.direct_wait_s == 2.0


def test_a_far_member_answering_only_through_helpers_does_not_count_against_me():
    m = Membership(me=0)
    p = m.probe(5, now=0.0, loud=False)  # not loud: its answer goes the long way
    m.timed_out(p.seq, [1], now=2.0)
    m.acked(p.seq, incarnation=0, now=3.0)
    assert m.multiplier == 1


def test_having_to_refute_counts_against_me():
    m = Membership(me=0)
    m.apply(Update(0, 0, Status.SUSPECT), now=0.0)
    assert m.incarnation == 1 and m.multiplier == 2


@pytest.mark.parametrize("independent", [True, False])
def test_suspicion_timeout_shrinks_with_independent_confirmations(independent):
    """Lifeguard: a suspicion starts at its full timeout and shrinks as other UUVs'
    suspicions of the same member arrive (piggybacked), to a quarter with K of them.
    Negative control: the same suspecter repeating itself is one confirmation. (A
    quarter-second ack timeout: the suspect's refutation window, 1 s, is no floor here.)"""
    m = Membership(me=0, suspicion_timeout_s=4.0, ack_timeout_s=0.25)
    m.suspect(5, now=0.0)
    assert m.suspicion_timeout(5) == 4.0
    senders = [1, 2, 3] if independent else [1, 1, 1]
    for s in senders:
        m.receive([(5, 0, int(Status.SUSPECT))], sender=s, now=0.5)
    if independent:
        assert m.suspicion_timeout(5) == pytest.approx(4.0 * MIN_SUSPICION_SHARE)
        assert m.expired(now=1.0) == [5]
    else:
        assert 1.0 < m.suspicion_timeout(5) < 4.0
        assert m.expired(now=1.0) == []
    assert m.status(5) == Status.SUSPECT  # never adopted from hearsay alone


def test_a_suspicion_i_do_not_hold_is_not_adopted():
    m = Membership(me=0)
    m.receive([(5, 0, int(Status.SUSPECT))], sender=1, now=0.0)
    assert m.status(5) == Status.ALIVE and not m.confirmations


def test_claims_are_piggybacked_a_bounded_number_of_times():
    """A suspicion rides on about 3 log10(N + 1) of my messages, then no more; a claim
    my view has overtaken is dropped at once."""
    m = Membership(me=0, fleet_size=50)
    m.suspect(5, now=0.0)
    rows = [m.piggyback() for _ in range(10)]
    n = math.ceil(3 * math.log10(51))
    assert rows[:n] == [((5, 0, int(Status.SUSPECT)),)] * n and rows[n:] == [()] * (10 - n)
    m.suspect(6, now=0.0)
    m.apply(Update(6, 1, Status.ALIVE), now=0.1)  # refuted before it was sent
    assert m.piggyback() == ()


@pytest.mark.parametrize("merged", [True, False])
def test_a_relayed_ack_with_a_newer_incarnation_revives_the_member(merged):
    """A member I hold faulty answers a helper's ping at a higher incarnation: the relayed
    acknowledgement updates my view and it is alive again. Negative control (a planted
    fault): an acknowledgement handler that closes indirect probes without merging the
    incarnation leaves it faulty."""
    m = Membership(me=0)
    m.confirm(5, now=0.0)
    p = m.probe(5, now=1.0)
    assert m.timed_out(p.seq, [1, 2], now=3.0) == ("indirect", (1, 2))
    if merged:
        m.acked(p.seq, incarnation=1, now=4.0)
    else:
        m.probes.pop(p.seq)  # closed, incarnation dropped
    assert (m.status(5) == Status.ALIVE) is merged
    assert (5 in m.faulty()) is not merged


def test_a_suspicion_gives_its_suspect_the_time_to_refute():
    """One accusation and its refutation take two round trips (through a helper): the
    suspicion's timeout is never shorter than that, nor than the configured one. With
    ``tries`` accusations (lossy channel) it is ``tries`` such windows; Lifeguard's
    independent confirmations shrink it, never below the time to refute. Worked by hand:
    ack_timeout 1.5 s, window 4 x 1.5 = 6 s; configured 4 s."""
    m = Membership(me=0, suspicion_timeout_s=4.0, ack_timeout_s=1.5)
    m.suspect(5, now=0.0)
    assert m.refute_window_s == 6.0 and m.suspicion_timeout(5) == 6.0
    m.suspect(6, now=0.0, tries=3)
    assert m.suspicion_timeout(6) == 18.0
    for s in (1, 2, 3):  # K independent confirmations: a quarter of 18 s, but not < 18 s
        m.receive([(6, 0, int(Status.SUSPECT))], sender=s, now=0.5)
    assert m.suspicion_timeout(6) == 18.0
    assert m.expired(now=17.9) == [5] and m.expired(now=18.0) == [5, 6]
    fast = Membership(me=0, suspicion_timeout_s=4.0, ack_timeout_s=0.1)
    fast.suspect(5, now=0.0)
    assert fast.suspicion_timeout(5) == 4.0  # never below the configured timeout
    fast.reprobe(5, now=1.0)
    assert 5 not in fast.tries  # a suspicion's tries go with it


def test_the_loss_meter_counts_a_miss_once_the_peer_answers_again():
    """Hand calculation (ALPHA = 1e-3, PRIOR = 4): no loss seen, the base; 16 exchanges
    of which 4 unanswered: q = 4 / (16 + 4) = 0.2, ln(1e-3) / ln(0.2) = 4.29 -> 5; q >= 0.9:
    ln(1e-3) / ln(0.9) = 65.6 -> 66. A peer's misses count only once it answers directly
    again (then as losses); a peer confirmed faulty (explained) leaves no loss."""
    from uuvnet.robot.loss import LossMeter

    assert LossMeter().need(2) == 2
    assert LossMeter(asked=16, missed=4).need(2) == 5 and LossMeter(16, 4).need(7) == 7
    assert LossMeter(asked=10, missed=10).need(1) == 21  # q = 10 / 14: 6.91 / 0.34 = 20.5
    assert LossMeter(asked=100, missed=99).need(1) == 66
    assert LossMeter(asked=10, missed=10).round_trip_loss == pytest.approx(10 / 14)
    m = LossMeter()
    for _ in range(3):
        m.answered(5)
    m.unanswered(5)
    m.unanswered(9)
    m.unanswered(9)
    assert (m.asked, m.missed, m.need(2)) == (3, 0, 2)  # nothing attributed yet
    m.answered(5)  # u5 answers: its miss was a loss
    assert (m.asked, m.missed) == (5, 1)
    m.explained(9)  # u9 confirmed faulty: its misses were its fault
    m.answered(9)
    assert (m.asked, m.missed) == (6, 1)
    assert m.need(2) == 3  # q = 1 / (6 + 4) = 0.1: ln(1e-3) / ln(0.1) = 3


def test_a_suspicion_passed_on_by_others_is_no_independent_confirmation():
    """An accusation travels in announcements passed on by UUVs that do not suspect the
    member themselves (``sender`` None): counted, my own suspicion coming back would
    shrink my timeout. The original announcement (its sender suspects) counts."""
    m = Membership(me=0, suspicion_timeout_s=4.0, ack_timeout_s=0.25)
    m.suspect(5, now=0.0)
    for _ in range(3):
        m.receive([(5, 0, int(Status.SUSPECT))], sender=None, now=0.5)
    assert not m.confirmations.get(5) and m.suspicion_timeout(5) == 4.0
    m.receive([(5, 0, int(Status.SUSPECT))], sender=2, now=0.5)
    assert m.confirmations[5] == {2} and m.suspicion_timeout(5) < 4.0
