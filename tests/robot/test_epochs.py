"""Stop floods by hand (uuvnet/robot/epochs.py): the merge keeps the highest power and the
lowest healthy root, a received stop is adopted, merged, answered or dropped, and UUVs
that flood different stops at once converge on one epoch that lost no claim."""

from __future__ import annotations

import itertools

import pytest

import uuvnet.robot.epochs as epochs
from uuvnet.robot.epochs import Action, Knowledge, adopt, merge, new_stop, on_stop
from uuvnet.robot.membership import Membership, Status
from uuvnet.robot.messages import Stop
from uuvnet.robot.waypoints import WaypointBook

F, A = int(Status.FAULTY), int(Status.ALIVE)


def _k(members=(), waypoints=frozenset(), power=100.0, root=11) -> Knowledge:
    return Knowledge(tuple(sorted(members)), frozenset(waypoints), power, root)


def _stop(k: Knowledge, epoch=1, sender=3, hops=2) -> Stop:
    return Stop(sender=sender, epoch=epoch, p0_db=k.power_db, root=k.root, members=k.members,
                waypoints=k.waypoints, power_db=k.power_db, reason="test", hops=hops)  # fmt: skip


@pytest.mark.parametrize("rule", [True, False])
def test_the_merge_keeps_the_highest_power(rule, monkeypatch):
    """Negative control: a merge that keeps my own power is caught."""
    if not rule:
        monkeypatch.setattr(epochs, "max", lambda a, b: a, raising=False)
    mine, theirs = _k(power=100.0), _k(power=110.0)
    for held, stop in ((mine, theirs), (theirs, mine)):
        got = merge(held.members, held.waypoints, held, stop, me=4).power_db
        assert (got == 110.0) == (rule or held is theirs)


@pytest.mark.parametrize("rule", [True, False])
def test_the_merge_keeps_the_lowest_healthy_root(rule, monkeypatch):
    """Two proposals, 2 and 6: the lower wins; a faulty one never does; both faulty:
    the merging UUV. Negative control: a rule that ignores faults proposes a dead root."""
    if not rule:
        ignores = lambda proposed, faulty, me, nominal=None: min(proposed)  # noqa: E731
        monkeypatch.setattr(epochs, "healthy_root", ignores)
    table = ((2, 0, F),)
    cases = [((), 2), (table, 6), (((2, 0, F), (6, 1, F)), 4)]
    ok = []
    for members, want in cases:
        held, stop = _k(members, root=2), _k(members, root=6)
        ok.append(merge(held.members, (), held, stop, me=4).root == want)
        ok.append(merge(stop.members, (), stop, held, me=4).root == want)  # either way
    assert all(ok) == rule


def test_a_stop_is_adopted_merged_answered_or_dropped():
    held = _k({(7, 0, F)}, power=100.0, root=11)
    same = _stop(held, epoch=3)
    assert on_stop(2, held, held, same) == epochs.Decision(Action.ADOPT, same)  # newer
    assert on_stop(3, held, held, same).action is Action.IGNORE  # mine already
    older = _stop(_k(), epoch=1)
    assert on_stop(3, held, held, older).action is Action.RESEND  # its sender is behind
    # it knows something I do not (u9 faulty): merged under an epoch above both
    theirs = _k({(9, 0, F)})
    after = _k({(7, 0, F), (9, 0, F)})
    d = on_stop(3, held, after, _stop(theirs, epoch=2, hops=5))
    assert d.action is Action.MERGE and d.stop.epoch == 4 and d.stop.hops == 0
    assert d.stop.members == after.members and d.stop.faulty == {7, 9}
    # a newer stop that lacks what I know: merged too (not adopted as it is)
    d = on_stop(3, after, after, _stop(theirs, epoch=6))
    assert d.action is Action.MERGE and d.stop.epoch == 7


def test_a_new_stop_never_proposes_a_faulty_root_and_adoption_forwards_it():
    held = _k({(11, 0, F)}, power=100.0, root=11)
    stop = new_stop(4, epoch=2, p0_db=100.0, held=held, reason="probe of u11")
    assert stop.epoch == 3 and stop.root == 4 and stop.power_db == 100.0
    raised = new_stop(4, 2, 100.0, held, "not in the tree", root=1, power_db=110.0)
    assert raised.root == 1 and raised.power_db == 110.0
    a = adopt(raised, me=6, hops=float("inf"), prev_hops=3)
    assert (a.epoch, a.root, a.power_db, a.stop_hops, a.prev_hops) == (3, 1, 110.0, 0, 3)
    assert a.faulty == {11} and a.forward.sender == 6 and a.forward.hops == 1
    assert a.forward.p0_db == 110.0 and a.forward.to is None
    assert adopt(raised, me=11, hops=2, prev_hops=3).faulty == frozenset()  # never me
    assert adopt(raised, me=6, hops=2, prev_hops=3).prev_hops == 2


class Holder:
    """One UUV's stop handling as the agent does it: the stop's claims into its
    membership and its book, then :func:`merge` and :func:`on_stop`."""

    def __init__(self, me: int, faulty=(), waypoints=(), power=100.0, root=11):
        self.me, self.epoch, self.power, self.root = me, 0, power, root
        self.members, self.book = Membership(me=me), WaypointBook()
        for f in faulty:
            self.members.confirm(f, now=0.0)
        self.book.learn({(w, 0) for w in waypoints}, me, self.members.claim)
        self.last: Stop | None = None

    def held(self) -> Knowledge:
        claims = self.book.claims(self.book.named, self.members.claim)
        return Knowledge(self.members.table_rows(), claims, self.power, self.root)

    def flood(self) -> Stop:
        self.adopt(new_stop(self.me, self.epoch, self.power, self.held(), "detected"))
        return self.last

    def adopt(self, stop: Stop) -> None:
        a = adopt(stop, self.me, 1, 1)
        self.epoch, self.root, self.power, self.last = a.epoch, a.root, a.power_db, a.forward

    def receive(self, stop: Stop) -> Stop | None:
        """What I send back (a merged or adopted stop, or mine to one behind)."""
        before = self.held()
        self.members.receive(stop.members, stop.sender, now=1.0)
        self.book.learn(stop.waypoints, self.me, self.members.claim)
        claims = self.book.claims(self.book.named, self.members.claim)
        after = epochs.merge(self.members.table_rows(), claims, before, Knowledge.of(stop), self.me)
        d = on_stop(self.epoch, before, after, stop)
        if d.action in (Action.ADOPT, Action.MERGE):
            self.adopt(d.stop)
            return self.last
        return self.last if d.action is Action.RESEND else None


def _exchange(holders: list[Holder]) -> list[Knowledge] | None:
    """Every holder floods at once; a stop reaches the holders next to its sender in the
    line (so news from one end reaches the other only through merged or forwarded
    stops), until nobody sends anything (None: still sending after 200 deliveries)."""
    queue = [(k, h.flood()) for k, h in enumerate(holders)]
    for _ in range(200):
        if not queue:
            return [h.held() for h in holders]
        k, stop = queue.pop(0)
        for j in (k - 1, k + 1):
            if 0 <= j < len(holders):
                out = holders[j].receive(stop)
                if out is not None:
                    queue.append((j, out))
    return None


@pytest.mark.parametrize("rule", ["on", "merge drops a claim", "book drops claims"])
def test_concurrent_stops_converge_on_one_tree_that_lost_no_claim(rule, monkeypatch):
    """Three UUVs in a line flood stops at once, each knowing other faults, waypoints,
    powers and roots; in any order along the line they settle on one epoch: every claim, the highest
    power, the lowest healthy root. Negative controls: a merge that drops a claim of
    the table, and a book that drops the claims it is sent, are caught."""
    if rule == "merge drops a claim":
        real = epochs.merge
        monkeypatch.setattr(epochs, "merge", lambda m, w, h, s, me: real(m[:-1], w, h, s, me))
    elif rule == "book drops claims":
        monkeypatch.setattr(WaypointBook, "learn", lambda self, c, me, claim_of: ([], frozenset()))
    results = []
    for order in itertools.permutations(range(3)):
        specs = [
            dict(me=2, faulty=(11,), waypoints=(5,), power=100.0, root=2),
            dict(me=6, faulty=(9,), waypoints=(), power=110.0, root=6),
            dict(me=3, faulty=(), waypoints=(8,), power=100.0, root=11),
        ]
        start = [Holder(**specs[k]) for k in order]
        if rule == "book drops claims":
            for h, k in zip(start, order, strict=True):  # what each started with, by hand
                h.book.named = {w: 0 for w in specs[k]["waypoints"]}
        snapshot = [h.held() for h in start]
        end = _exchange(start)
        if end is None:
            results.append(False)
            continue
        k = end[0]
        faults = {f for s in snapshot for f in s.faulty}
        wps = {w for s in snapshot for w in s.waypoints}
        results.append(
            all(e == k for e in end) and len({h.epoch for h in start}) == 1
            and faults <= k.faulty and wps <= k.waypoints  # only grew
            and k.power_db == 110.0 and k.root == 2 and k.faulty == {9, 11}
        )  # fmt: skip
    assert all(results) == (rule == "on")


@pytest.mark.parametrize("rule", ["nominal", "old"])
def test_a_refuted_root_stays_the_root(rule, monkeypatch):
    """The nominal root (11, known a priori) was confirmed faulty and the detecting UUV
    (4) proposed itself; once 11 refuted (alive at a higher incarnation) the merge and
    any new stop go back to 11, whatever was proposed; while 11 is held faulty the
    lowest healthy proposal wins. Negative control: the old rule (lowest healthy
    proposal) keeps the fleet on 4."""
    if rule == "old":

        def old(proposed, faulty, me, nominal=None):
            roots = [r for r in proposed if r not in faulty]
            return min(roots) if roots else me

        monkeypatch.setattr(epochs, "healthy_root", old)
    refuted = _k({(11, 1, A)}, root=4)  # what I hold once 11 refuted
    stop = _k({(11, 0, F)}, root=4)  # the stop its confirmation flooded
    ok = [
        merge(refuted.members, (), refuted, stop, me=7, nominal=11).root == 11,
        new_stop(7, 3, 100.0, refuted, "u11 alive", root=4, nominal=11).root == 11,
        merge(stop.members, (), stop, _k(stop.members, root=6), me=7, nominal=11).root == 4,
    ]
    assert ok[2]  # 11 held faulty: the lowest healthy proposal, either rule
    assert all(ok) == (rule == "nominal")


def test_a_refutation_is_no_reason_for_a_new_epoch():
    """A stop (epoch 3) left u9 out for a fault; u9 refuted (alive at incarnation 1).
    Newer and differing from what I hold only by u9 taken back: adopted, carrying my
    claims (u9 alive), no merge. Of my epoch and bringing only u9's refutation:
    REVIVE (taken back, no rebuild). A stop that brings a fault I do not hold, or a
    refuted stop whose root was the refuted member's replacement, still merges."""
    named = _k({(7, 0, F), (9, 0, F)})
    refuted = _k({(7, 0, F), (9, 1, A)})
    stop = _stop(named, epoch=3)
    d = on_stop(2, refuted, refuted, stop)  # I heard u9's refutation first
    assert d.action is Action.ADOPT and d.stop.epoch == 3 and d.stop.members == refuted.members
    assert d.stop.faulty == {7}
    d = on_stop(3, named, refuted, _stop(refuted, epoch=3))  # its refutation, in my epoch
    assert d.action is Action.REVIVE and d.stop.faulty == {7}
    assert on_stop(3, refuted, refuted, stop).action is Action.IGNORE  # old news to me
    more = _k({(7, 0, F), (8, 0, F), (9, 1, A)})  # a fault the stop lacks: a real merge
    assert on_stop(2, more, more, stop).action is Action.MERGE
    assert on_stop(3, named, more, _stop(_k({(8, 0, F), (9, 1, A)}), epoch=3)).action is (
        Action.MERGE
    )
    root_back = _k({(11, 1, A)}, root=11)  # the nominal root refuted: back to it
    d = on_stop(2, root_back, root_back, _stop(_k({(11, 0, F)}, root=4), epoch=3))
    assert d.action is Action.MERGE and d.stop.root == 11 and d.stop.epoch == 4
