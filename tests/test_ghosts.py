"""A path-following robot that has lost neighbours dead-reckons them (agents/ghosts.py):
moved on from their last broadcast as the team moves along the path."""

from __future__ import annotations

import pytest

from formation.agents.ghosts import GHOST_FOR, Ghosts
from formation.agents.team import PathPeer

GRACE = 5.0


def peer(s: float, s_dot: float, t: float, seq: int = 1) -> PathPeer:
    return PathPeer(0.0, 0.0, 0.0, 0.1, t, t, 0, 0.0, 0.0, seq, s, s_dot)


def flat(_s: float) -> float:
    return 0.1


def bend(s: float) -> float:
    """The team's speed: 0.1 m/s, half that past s = 2 m (a bend the team slows for)."""
    return 0.1 if s < 2.0 else 0.05


def lose(g: Ghosts, at: float, *, was: set[int], now: set[int] = frozenset(), counted=lambda j: False,
         steady: bool = True) -> None:
    g.track(frozenset(was), at - 0.04, lambda j: True, steady)
    g.track(frozenset(now), at, counted, steady)


def test_a_neighbour_goes_on_at_the_team_s_speed_not_at_the_rate_it_last_sent() -> None:
    """The rate a robot last sent is a moment's (the team speeding up, 20 % slow): a part
    cut off that went on at it would drift 20 cm from the rest in 10 s."""
    g = Ghosts()
    lose(g, 10.0, was={1})
    [(s, s_dot)] = g.now({1: peer(1.0, 0.08, t=10.0)}, 20.0, flat, alone=True, grace=GRACE)
    assert s == pytest.approx(2.0) and s_dot == pytest.approx(0.1)


def test_in_a_bend_the_ghost_slows_as_the_team_does() -> None:
    """A straight line at the last rate would run on 0.5 m past where the team is."""
    g = Ghosts()
    lose(g, 0.0, was={1})
    [(s, s_dot)] = g.now({1: peer(1.5, 0.1, t=0.0)}, 15.0, bend, alone=True, grace=GRACE)
    # 5 s to reach 2 m, then 10 s at 0.05 m/s
    assert s == pytest.approx(2.5, abs=0.011) and s_dot == pytest.approx(0.05)


def test_it_integrates_on_from_where_it_was() -> None:
    g, nb = Ghosts(), {1: peer(1.5, 0.1, t=0.0)}
    lose(g, 0.0, was={1})
    for now in (3.0, 7.5, 15.0):
        [(s, _)] = g.now(nb, now, bend, alone=True, grace=GRACE)
    assert s == pytest.approx(2.5, abs=0.011)


def test_alone_the_neighbours_gone_from_range_long_before_do_not_count() -> None:
    """Robot 2 went out of my range when the team gathered; robot 1 was with me until the
    cut: only robot 1 says where the team is now, and only for GHOST_FOR."""
    g = Ghosts()
    lose(g, 5.0, was={1, 2}, now={1})
    lose(g, 30.0, was={1})
    nbs = {1: peer(3.0, 0.1, t=29.96), 2: peer(0.4, 0.11, t=4.96)}
    assert [round(s, 3) for s, _ in g.now(nbs, 31.0, flat, alone=True, grace=GRACE)] == [3.104]
    assert list(g.now(nbs, 29.96 + GHOST_FOR + 0.1, flat, alone=True, grace=GRACE)) == []


def test_with_neighbours_still_heard_only_those_the_team_stopped_counting() -> None:
    """A robot out of my range but relayed by the others is coordinated with by them; one
    the team has stopped counting (cut off, or dead) is mine to dead-reckon — unless the
    team went on counting it long after I lost it (somebody heard it after me)."""
    nbs = {1: peer(3.0, 0.1, t=9.96), 2: peer(3.0, 0.1, t=9.96)}
    for stale_2, ghosts in ((14.0, 2), (17.0, 1)):
        g = Ghosts()
        lose(g, 10.0, was={1, 2, 3}, now={3}, counted=lambda j: True)
        assert list(g.now(nbs, 10.0, flat, alone=False, grace=GRACE)) == []        # both still counted
        g.track(frozenset({3}), 13.0, lambda j: j == 2, True)                           # 1 stale at 13 s
        assert len(list(g.now(nbs, 13.0, flat, alone=False, grace=GRACE))) == 1
        g.track(frozenset({3}), stale_2 - 1.0, lambda j: j == 2, True)
        g.track(frozenset({3}), stale_2, lambda j: False, True)                       # 2 stale: at 14 s, within
        assert len(list(g.now(nbs, 18.0, flat, alone=False, grace=GRACE))) == ghosts   # the grace; at 17 s, not


def test_a_robot_heard_again_is_no_ghost_and_a_new_loss_starts_afresh() -> None:
    g = Ghosts()
    lose(g, 10.0, was={1})
    g.now({1: peer(1.0, 0.1, t=10.0, seq=1)}, 12.0, flat, alone=True, grace=GRACE)
    g.track(frozenset({1}), 20.0, lambda j: True, True)
    assert list(g.now({1: peer(2.0, 0.1, t=20.0, seq=2)}, 20.0, flat, alone=False, grace=GRACE)) == []
    lose(g, 30.0, was={1})
    [(s, _)] = g.now({1: peer(5.0, 0.1, t=30.0, seq=3)}, 31.0, flat, alone=True, grace=GRACE)
    assert s == pytest.approx(5.1)


def test_with_neighbours_still_heard_one_lost_on_the_way_to_our_places_is_not_dead_reckoned() -> None:
    """Robots still gathering into the formation move at all rates: a robot lost then (a
    death, mostly) says nothing of where the team will be."""
    nbs = {1: peer(3.0, 0.14, t=4.96)}
    g = Ghosts()
    lose(g, 5.0, was={1, 3}, now={3}, steady=False)
    assert list(g.now(nbs, 12.0, flat, alone=False, grace=GRACE)) == []
    assert len(list(g.now(nbs, 12.0, flat, alone=True, grace=GRACE))) == 1      # alone: the only word


def test_without_a_majority_one_lost_on_the_way_to_our_places_is_dead_reckoned_too() -> None:
    """A column cut in two by a body: the part ahead lost the part held up behind it
    before either held its places; neither is a majority, so nothing completes until
    they meet again, and the part ahead must wait for where the rest should be."""
    nbs = {1: peer(3.0, 0.14, t=4.96)}
    g = Ghosts()
    lose(g, 5.0, was={1, 3}, now={3}, steady=False)
    [(s, _)] = g.now(nbs, 12.0, flat, alone=False, grace=GRACE, regroup=True)
    assert s == pytest.approx(3.0 + 0.1 * (12.0 - 4.96))
