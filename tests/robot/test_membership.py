"""The membership core without SimPy: SWIM's probe, ping-req, suspicion, confirmation,
and incarnation refutation (docs/model.md §8)."""

from __future__ import annotations

import random

from uuvnet.robot.membership import Membership, Status, Update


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
