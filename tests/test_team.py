"""The team layer both robots share (agents/team.py), without a bus or a clock: the peer
table, extrapolating a neighbour, and eq. 11's completion with the switch rule."""

from __future__ import annotations

import pytest

from formation.agents.board import Board
from formation.agents.team import (
    ABSENT_FOR,
    MAX_AGE,
    Completion,
    PathPeer,
    Peer,
    Peers,
    age,
    heard,
    heard_path,
    roles_filled,
    where,
)
from formation.transport import messages as m
from formation.transport.messages import Entry


def peer(seq: int, x: float = 0.0, t: float = 0.0, v: float = 0.0, th: float = 0.0, z: float = 1.0) -> Peer:
    return Peer(x, 0.0, th, v, t, t, 0, z, 0.0, seq)


def test_only_a_newer_broadcast_is_news_and_the_first_heard_keep_their_rank() -> None:
    peers: Peers[Peer] = Peers()
    assert peers.is_news(4, 0)
    peers.put(4, peer(10))
    peers.put(2, peer(3))
    assert not peers.is_news(4, 10) and not peers.is_news(4, 9) and peers.is_news(4, 11)   # replays, copies
    peers.pop(4)                              # forgotten (a robot gone) ...
    peers.put(4, peer(12))                    # ... and heard again: it keeps its place
    peers.put(7, peer(1))
    assert peers.rank == {4: 0, 2: 1, 7: 2}
    assert list(peers) == [2, 4, 7]           # (the table itself: insertion order)


def test_the_live_are_those_among_the_given_heard_within_the_timeout() -> None:
    peers: Peers[Peer] = Peers()
    for j, t in ((1, 9.5), (2, 8.0), (3, 9.9)):
        peers.put(j, peer(1, t=t))
    assert peers.live(frozenset({1, 2}), 10.0, 1.0) == [peers[1]]


def test_a_neighbour_is_carried_on_along_its_heading_for_at_most_max_age() -> None:
    p = peer(1, x=1.0, t=10.0, v=0.2, th=0.0)
    assert where(p, 10.25) == pytest.approx((1.05, 0.0))
    assert where(p, 30.0) == pytest.approx((1.0 + 0.2 * MAX_AGE, 0.0))
    assert age(p, 9.0) == 0.0                 # (a sender's clock ahead of mine: no age)


def test_a_broadcast_makes_its_peer() -> None:
    s = m.State(3, "t", 1, 7, 12.0, 0.5, 0.25, 0.1, 0.05, 0, None, [], -1, 0.4, 0.1, [])
    assert heard(s, 11.5) == Peer(0.5, 0.25, 0.1, 0.05, 11.5, 11.5, 1, 0.4, 0.1, 7)   # sent "later" than heard
    ps = m.PathState(2, "t", 0, 9, 3.0, 1.5, 0.5, -0.75, 0.1, 4.0, 0.095, 1.0, 0.8, 0.05, [])
    assert heard_path(ps, 3.5) == PathPeer(1.5, 0.5, -0.75, 0.1, 3.0, 3.5, 0, 0.8, 0.05, 9, 4.0, 0.095)


def test_the_estimate_falls_once_my_task_is_done_and_crosses_the_threshold_once() -> None:
    c = Completion(0.5)
    assert c.step(0.0, True, []) is None                  # the first call: no interval yet
    zs = [c.step(0.1 * k, True, [peer(1, z=0.0)]) for k in range(1, 60)]
    assert all(z is not None for z in zs)
    assert zs[1] < zs[0] < 1.0 and min(zs) < 0.1         # done, and a neighbour at 0: z falls
    crossings = [c.crossing(z, 0.1) for z in zs if z is not None]
    assert crossings.count(True) == 1 and crossings.index(True) == next(k for k, z in enumerate(zs) if z < 0.1)
    c2 = Completion(0.5)
    c2.step(0.0, False, [])
    assert c2.step(5.0, False, [peer(1, z=1.0)]) == pytest.approx(1.0)     # nobody done: it stays


def yes() -> bool:
    return True


def test_the_switch_is_due_under_the_threshold_and_with_the_board_s_word() -> None:
    board = Board(0, stale_after=4.0)
    board.merge([Entry(1, 1, 0, 0, False, False, 0, False), Entry(2, 1, 0, 0, False, False, 1, True)])
    c = Completion(0.5)
    c.estimator.z = 0.05
    assert c.due(0.1, False, board, 0, yes)                    # without confirm: the estimate alone
    assert not c.due(0.1, True, board, 0, yes)                 # robots 0 and 1 are not done
    board.set_own(done=True)
    board.merge([Entry(1, 2, 0, 0, False, False, 0, True)])
    assert c.due(0.1, True, board, 0, yes)
    board.tick(10.0)                                      # 1 and 2 stale: every counted robot done, no majority
    assert board.all_done(0) and not board.quorum() and not c.due(0.1, True, board, 0, yes)
    c.estimator.z = 0.2
    assert not c.due(0.1, False, board, 0, yes)


def test_every_robot_done_is_not_enough_while_a_role_is_free_or_held_twice() -> None:
    """Robot 0 has no role (done at once); its team of three holds two of the three roles:
    the one of a robot no longer counted is free until 0 takes it and its line says so."""
    board = Board(0, stale_after=4.0)
    board.set_own(done=True)
    board.merge([Entry(1, 1, 0, 0, False, False, 0, True), Entry(2, 1, 0, 0, False, False, 1, True)])
    assert board.idle(0) == 1
    assert not roles_filled(board.claims(0), board.idle(0), 3)     # three roles: one free
    assert roles_filled(board.claims(0), board.idle(0), 2)         # two: 0 is a surplus robot
    c = Completion(0.5)
    c.estimator.z = 0.05
    assert board.all_done(0) and board.quorum()
    assert not c.due(0.1, True, board, 0, lambda: roles_filled(board.claims(0), board.idle(0), 3))
    board.merge([Entry(2, 2, 0, 0, False, False, 0, True)])      # 2 claims 1's role too
    assert board.all_done(0) and not roles_filled(board.claims(0), board.idle(0), 2)
    board.merge([Entry(1, 2, 1, 0, False, False, 0, False)])     # 1 has gone on to the next formation
    assert board.idle(0) == -1 and roles_filled(board.claims(0), board.idle(0), 2)


def _three_of_four_held_and_robot_3_cut_off() -> Board:
    board = Board(0, stale_after=4.0)
    board.set_own(role=0, done=True)

    def others(v: int) -> list[Entry]:
        return [Entry(1, v, 0, 0, False, False, 1, True), Entry(2, v, 0, 0, False, False, 2, True)]

    board.merge([*others(1), Entry(3, 1, 0, 0, False, False, -1, False)])
    for t in range(1, 11):
        board.tick(float(t))
        board.merge(others(t + 1))
    assert board.stale_robots() == {3} and board.idle(0) == 0 and board.quorum() and board.all_done(0)
    return board


def test_roles_stand_free_for_a_robot_cut_off_until_it_is_known_dead_or_long_unheard() -> None:
    """Robots 0-2 hold three of four roles; robot 3 (no role) falls silent and nobody in
    its radio range found it dead.  Cut off (a partition), it may come back and fill the
    fourth: the formation is not complete without it for ABSENT_FOR s — unless it is
    known dead, or the roles are held all the same."""
    board = _three_of_four_held_and_robot_3_cut_off()
    absent = len(board.lapsed_within(ABSENT_FOR))
    assert absent == 1
    assert not roles_filled(board.claims(0), board.idle(0), 4, absent)
    assert roles_filled(board.claims(0), board.idle(0), 3, absent)      # all held: nothing to wait for
    board.tick(10.0 + ABSENT_FOR)
    assert 3 not in board.lapsed_within(ABSENT_FOR)                      # long unheard: it may be dead
    board = _three_of_four_held_and_robot_3_cut_off()
    board.forget(3)                                                      # found dead by a neighbour
    assert board.lapsed_within(ABSENT_FOR) == set()
    assert roles_filled(board.claims(0), board.idle(0), 4, 0)
