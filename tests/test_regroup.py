"""Regrouping after a lost majority (agents/regroup.py), without a bus or a clock."""

from __future__ import annotations

from formation.agents.board import Board
from formation.agents.regroup import REGROUP_AFTER, REGROUP_DONE_AFTER, Regroup
from formation.agents.team import Peer, Peers
from formation.transport.messages import Entry


def cut_off() -> tuple[Board, Peers[Peer]]:
    """Robot 0 heard robots 1-3, whose lines have all gone stale: no majority."""
    board, peers = Board(0, stale_after=4.0), Peers()
    for j, x in ((1, 1.0), (2, 2.0), (3, 3.0)):
        peers.put(j, Peer(x, 1.0, 0.0, 0.0, 0.0, 0.0, 0, 1.0, 0.0, 1))
    board.merge([Entry(j, 1, 0, 0, False, False, -1, False) for j in (1, 2, 3)])
    board.tick(10.0)
    return board, peers


def test_without_a_majority_for_a_while_drive_to_where_the_others_were_last_heard() -> None:
    board, peers = cut_off()
    g = Regroup()
    assert not board.quorum()
    assert not g.check(20.0, True, board, peers)                    # no majority since now
    assert not g.check(20.0 + 0.5 * REGROUP_AFTER, True, board, peers) and g.point is None
    assert g.check(20.0 + REGROUP_AFTER, True, board, peers)
    assert g.point == (2.0, 1.0)                                    # their centroid
    assert g.check(21.0 + REGROUP_AFTER, True, board, peers)        # (and again at every check)


def test_a_majority_again_or_another_phase_ends_it() -> None:
    board, peers = cut_off()
    g = Regroup()
    g.check(20.0, True, board, peers)
    g.check(20.0 + REGROUP_AFTER, True, board, peers)
    assert g.point is not None
    assert not g.check(27.0, False, board, peers) and (g.since, g.point) == (None, None)   # not agreeing, moving
    g.check(30.0, True, board, peers)
    g.check(30.0 + REGROUP_AFTER, True, board, peers)
    board.merge([Entry(j, 2, 0, 0, False, False, -1, False) for j in (1, 2)])             # heard of again
    assert board.quorum() and not g.check(37.0, True, board, peers) and g.point is None


def test_with_a_majority_nothing_happens() -> None:
    board, peers = Board(0, stale_after=4.0), Peers()
    g = Regroup()
    assert board.quorum()
    assert not any(g.check(t, True, board, peers) for t in (0.0, 10.0, 100.0)) and g.since is None


def test_nobody_where_they_were_last_heard_then_the_formations_nearest_point() -> None:
    """Robot 0 drove to where robots 1-3 were last heard (their centroid) and still counts
    no majority: they moved on.  It heads for the formation's point nearest to it — the
    team stands on its points — and keeps to that while it counts no majority, even once
    away from where they were heard; without a placement, where they were heard it is."""
    board, peers = cut_off()
    targets = [(5.0, 1.0), (2.5, 3.0), (9.0, 9.0)]
    g = Regroup()
    g.check(20.0, True, board, peers, (0.0, 0.0), targets)
    assert g.check(20.0 + REGROUP_AFTER, True, board, peers, (0.0, 0.0), targets) and g.point == (2.0, 1.0)
    assert g.check(21.0 + REGROUP_AFTER, True, board, peers, (2.05, 1.0), targets) and g.point == (2.5, 3.0)
    assert g.check(22.0 + REGROUP_AFTER, True, board, peers, (2.4, 2.0), targets) and g.point == (2.5, 3.0)
    h = Regroup()
    h.check(20.0, True, board, peers, (2.05, 1.0), None)
    assert h.check(20.0 + REGROUP_AFTER, True, board, peers, (2.05, 1.0), None) and h.point == (2.0, 1.0)


def test_a_robot_done_on_its_point_holds_it_longer() -> None:
    """A point may lie out of radio range of every other point: the team counts my body
    on it and completes the formation, with me on it only if I am still there."""
    board, peers = cut_off()
    g = Regroup()
    g.check(20.0, True, board, peers, done=True)
    assert not g.check(20.0 + REGROUP_AFTER, True, board, peers, done=True)
    assert not g.check(19.0 + REGROUP_DONE_AFTER, True, board, peers, done=True)
    assert g.check(20.0 + REGROUP_DONE_AFTER, True, board, peers, done=True)
