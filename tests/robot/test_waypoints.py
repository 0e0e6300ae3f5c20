"""The waypoint book (uuvnet/robot/waypoints.py) by hand: naming, refutation by a higher
alive incarnation, a merge that only grows, and the waypoints met in an epoch."""

from __future__ import annotations

import itertools

import pytest

from uuvnet.robot.membership import Membership, Status, Update
from uuvnet.robot.waypoints import WaypointBook

ME = 0


def _book(claims) -> tuple[WaypointBook, Membership]:
    m = Membership(me=ME)
    book = WaypointBook()
    book.learn(claims, ME, m.claim)
    return book, m


@pytest.mark.parametrize("rule", [True, False])
def test_a_higher_alive_incarnation_refutes_a_claim(rule, monkeypatch):
    """u5 named at incarnation 1: an alive claim at 1 leaves it a waypoint, one at 2
    refutes it (a healthy UUV wrongly named comes back). Negative control: a book that
    ignores incarnations keeps the refuted claim."""
    if not rule:
        monkeypatch.setattr(WaypointBook, "refuted", staticmethod(lambda inc, claim: False))
    book, m = _book({(5, 1)})
    m.apply(Update(5, 1, Status.ALIVE), now=0.0)
    assert book.holds(5, m.claim) and book.current(m.claim) == {5}
    m.apply(Update(5, 2, Status.ALIVE), now=1.0)
    refuted = not book.holds(5, m.claim) and not book.current(m.claim)
    assert refuted == rule
    assert (book.claims({5}, m.claim) == frozenset()) == rule


def _grows(before: dict[int, int], after: dict[int, int]) -> bool:
    """Every member named before is still named, at an incarnation no lower."""
    return all(m in after and after[m] >= inc for m, inc in before.items())


@pytest.mark.parametrize("rule", [True, False])
def test_learning_only_grows_and_commutes(rule, monkeypatch):
    """Claims merged in any order give the same book, the higher incarnation per member,
    and no merge loses a claim. Negative control: a merge that takes the last claim seen
    (not the higher) loses one, and the order matters."""
    if not rule:

        def last_wins(self, claims, me, claim_of):
            for m, inc in claims:
                if m != me:
                    self.named[m] = inc
            return [], frozenset()

        monkeypatch.setattr(WaypointBook, "learn", last_wins)
    claims = [(3, 2), (3, 0), (4, 1), (7, 5), (4, 3)]
    books = []
    for order in itertools.permutations(claims):
        book = WaypointBook()
        m = Membership(me=ME)
        grew = True
        for c in order:
            before = dict(book.named)
            book.learn([c], ME, m.claim)
            grew = grew and _grows(before, book.named)
        books.append((grew, book.named))
    expected = {3: 2, 4: 3, 7: 5}
    assert all(g and named == expected for g, named in books) == rule


def test_a_claim_naming_me_is_returned_to_refute_and_not_stored():
    book, m = WaypointBook(), Membership(me=ME)
    about_me, new = book.learn({(ME, 4), (6, 0)}, ME, m.claim)
    assert about_me == [4] and new == {6}
    assert ME not in book.named and book.named == {6: 0}
    again, new = book.learn({(6, 0)}, ME, m.claim)
    assert again == [] and new == frozenset()  # nothing new: my ancestors know already


def test_naming_uses_the_current_incarnation_and_never_lowers_it():
    book, m = WaypointBook(), Membership(me=ME)
    m.apply(Update(8, 3, Status.ALIVE), now=0.0)
    book.name((8,), m.incarnation_of)
    assert book.named == {8: 3} and book.holds(8, m.claim)  # held until alive above 3
    m.apply(Update(8, 4, Status.ALIVE), now=1.0)
    assert not book.holds(8, m.claim)
    book.learn({(8, 6)}, ME, m.claim)
    book.name((8,), m.incarnation_of)  # at 4 now: the claim named at 6 stays
    assert book.named == {8: 6}


@pytest.mark.parametrize("rule", [True, False])
def test_met_waypoints_are_news_once_per_epoch(rule, monkeypatch):
    """A waypoint met (or reported by my subtree) is news once: my ancestors are told
    once; a member not held a waypoint is never met; a new epoch starts from the held
    ones. Negative control: a book that forgets what it met tells them every time."""
    book, m = _book({(2, 0), (9, 0)})
    if not rule:
        monkeypatch.setattr(
            WaypointBook, "met", property(lambda self: frozenset(), lambda s, v: None)
        )
    book_news = [book.meet({2}, m.claim), book.meet({2}, m.claim), book.meet({5}, m.claim)]
    assert (book_news == [True, False, False]) == rule
    if rule:
        assert book.met == {2}
        book.new_epoch(m.claim)
        assert book.met == {2, 9} and not book.meet({9}, m.claim)
