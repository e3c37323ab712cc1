"""Who takes which point (agents/roles.py), without a bus or a clock: claims, Algorithm 1
between two neighbours, trading, a task done, losing a role to a done robot or a body,
and leaving it to regroup — each robot's outbox holds what it would send."""

from __future__ import annotations

import pytest

from formation.agents.board import Board
from formation.agents.bodies import TELL_EVERY, UNHEARD, Bodies
from formation.agents.config import RobotConfig
from formation.agents.deaths import TOLD_WITHIN
from formation.agents.negotiation import NEGOTIATE_RETRY, STUCK_AFTER
from formation.agents.roles import BODY, RESERVE_FOR, TEAM_GRACE, Roles
from formation.agents.team import Out, Peer, Peers, Report
from formation.transport import messages as m
from formation.transport.messages import Entry

POINTS = [(0.0, 0.0), (1.0, 0.0)]
CFG = RobotConfig(team="t", formations=(("pair", tuple(POINTS)),))


def roles_of(me: int, **cfg: str) -> Roles:
    c = RobotConfig(team="t", formations=CFG.formations, **cfg) if cfg else CFG
    board, peers, out = Board(me, stale_after=c.stale_after), Peers(), list[Out]()
    r = Roles(me, 0, c, board, Bodies(me, c, board, peers, out), out)
    r.place(list(POINTS), (0.5, 0.0))
    return r


def outbox(r: Roles) -> list[Out]:
    """What ``r`` put in its outbox since the last look."""
    out = r.out
    assert isinstance(out, list)
    got = list(out)
    out.clear()
    return got


def claim(r: Roles, j: int, role: int, done: bool = False, version: int = 1) -> None:
    """Robot ``j``'s board line, as it reaches ``r``, claiming ``role``."""
    r.board.merge([Entry(j, version, 0, 0, False, False, role, done)])


def peer(x: float, y: float = 0.1) -> Peer:
    return Peer(x, y, 0.0, 0.0, 0.0, 0.0, 0, 1.0, 0.0, 1)


def test_a_role_goes_on_the_board_and_in_the_trace_once() -> None:
    r = roles_of(0)
    r.set_role(1, "test", extra=3)
    assert r.board.own.role == 1 and outbox(r) == [Report("role", {"role": 1, "reason": "test", "extra": 3})]
    r.set_role(1, "again")
    assert outbox(r) == []
    r.done = True
    r.set_role(0, "taken over")               # a done robot made to move on is no longer done
    assert [x.kind for x in outbox(r)] == ["undone", "role"] and not r.done and not r.board.own.done


def test_algorithm_1_the_higher_id_asks_the_nearer_keeps_the_role_the_other_takes_a_free_one() -> None:
    r0, r1 = roles_of(0), roles_of(1)
    pos0, pos1 = (0.1, 0.0), (0.4, 0.0)
    for r, other in ((r0, 1), (r1, 0)):
        r.set_role(0, "hungarian")
        claim(r, other, 0)
        outbox(r)
    r0.negotiate(1.0, pos0, {1: peer(*pos1)})
    assert outbox(r0) == []                   # the lower id waits to be asked
    r1.negotiate(1.0, pos1, {0: peer(*pos0)})
    (ask,) = outbox(r1)
    assert isinstance(ask, m.Negotiate) and (ask.to, ask.role, ask.d) == (0, 0, pytest.approx(0.4))
    r1.negotiate(1.0 + 0.5 * NEGOTIATE_RETRY, pos1, {0: peer(*pos0)})
    assert outbox(r1) == []                   # one request open at a time, repeated after a while
    r0.on_negotiate(ask, 1.1, pos0)
    verdict, said = outbox(r0)
    assert isinstance(verdict, m.Verdict) and (verdict.to, verdict.role, verdict.winner) == (1, 0, 0)
    assert said == Report("negotiation", {"role": 0, "asked_by": 1, "winner": 0, "d_self": pytest.approx(0.1),
                                          "d_other": pytest.approx(0.4)})
    assert r0.role == 0
    r1.on_verdict(verdict, 1.2, pos1)
    assert r1.role == 1 and r1.pending == {}
    assert outbox(r1) == [Report("role", {"role": 1, "reason": "lost", "to": 0, "lost": 0})]


def test_a_done_robot_keeps_its_role_even_when_farther() -> None:
    r0 = roles_of(0)
    r0.set_role(0, "hungarian")
    r0.done = True
    outbox(r0)
    r0.on_negotiate(m.Negotiate(1, "t", 0, 0, 0, 0.01, False, 7), 2.0, (0.04, 0.0))
    verdict, _ = outbox(r0)
    assert isinstance(verdict, m.Verdict) and verdict.winner == 0 and r0.role == 0


def test_my_task_is_done_at_my_point_with_no_conflict_open() -> None:
    r = roles_of(0)
    r.set_role(0, "hungarian")
    outbox(r)
    r.step(1.0, (0.2, 0.0), {})
    assert not r.done                         # 20 cm off
    r.pending[1] = (1, 1.0)
    r._check_done(1.1, (0.01, 0.0), {})
    assert not r.done                         # a negotiation open
    r.pending.clear()
    claim(r, 1, 0)
    r._check_done(1.2, (0.01, 0.0), {1: peer(0.3)})
    assert not r.done                         # a neighbour claims my point too
    claim(r, 1, 1, version=2)
    r._check_done(1.3, (0.01, 0.0), {1: peer(0.3)})
    assert r.done and r.board.own.done
    assert outbox(r) == [Report("done", {"role": 0, "d": pytest.approx(0.01)})]


def test_without_a_role_done_once_every_point_is_claimed_and_i_keep_clear() -> None:
    r = roles_of(2)
    claim(r, 0, 0)
    r._check_done(1.0, (0.5, 2.0), {})
    assert not r.done                         # point 1 unclaimed
    claim(r, 1, 1)
    r._check_done(1.0, (0.9, 0.1), {})
    assert not r.done                         # too near a point (under 0.9 of the clearance)
    r._check_done(1.0, (0.5, 2.0), {})
    assert r.done and outbox(r)[-1] == Report("done", {"role": None, "d": None})


def test_without_a_role_done_between_points_whose_robots_are_done_on_them() -> None:
    r = roles_of(2)
    claim(r, 0, 0)
    claim(r, 1, 1)
    r._check_done(1.0, (0.8, 0.0), {})
    assert not r.done                         # 20 cm from point 1, which robot 1 is still driving to
    claim(r, 0, 0, done=True, version=2)
    claim(r, 1, 1, done=True, version=2)
    r._check_done(1.1, (0.9, 0.0), {})
    assert not r.done                         # 10 cm from it: on it, for a robot done there
    r._check_done(1.2, (0.8, 0.0), {})
    assert r.done                             # off both points, and nobody is coming to either


def test_a_role_the_board_shows_a_done_robot_holding_is_lost() -> None:
    r = roles_of(0)
    r.set_role(1, "test")
    claim(r, 1, 1)
    r.check_taken_by_done(3.0, (0.9, 0.0))
    assert r.role == 1                        # robot 1 claims it, not done: negotiation's business
    claim(r, 1, 1, done=True, version=2)
    r.check_taken_by_done(3.0, (0.9, 0.0))
    assert r.role == 0


def test_a_body_on_a_point_claims_it_and_a_robot_holding_it_moves_on() -> None:
    r = roles_of(0)
    r.bodies.ghosts = [(1.02, 0.0)]           # sensed, never heard: a body on point 1
    assert r.claims(1.0) == {BODY - 1: 1}
    assert r.bodies.roles(r.targets, 1.0) == {1: UNHEARD}
    r.set_role(1, "hungarian")
    r.step(1.0, (0.9, 0.0), {})
    assert r.role == 0


def test_word_of_a_body_reaches_a_neighbour_that_claims_its_point_and_never_saw_it() -> None:
    knower, claimant = roles_of(0), roles_of(2)
    knower.bodies.ghosts = [(1.02, 0.0)]      # I sensed a body on point 1
    claim(knower, 2, 1)                       # my neighbour 2 claims point 1 (it saw no body)
    claim(knower, 3, 1, done=True)            # robot 3 is done on it: what stands there is robot 3
    knower.step(1.0, (0.5, 1.0), {2: peer(1.5, 0.5), 3: peer(1.0, 0.0)})
    words = [x for x in outbox(knower) if isinstance(x, m.Verdict)]
    assert [(w.to, w.role, w.winner, w.nonce) for w in words] == [(2, 1, m.BODY_HOLDS, -1)]
    knower.step(1.0 + 0.5 * TELL_EVERY, (0.5, 1.0), {2: peer(1.5, 0.5)})
    assert not any(isinstance(x, m.Verdict) for x in outbox(knower))     # again only after a while

    claimant.set_role(1, "hungarian")
    claim(claimant, 1, 0)                     # point 0 is held
    outbox(claimant)
    claimant.on_verdict(words[0], 1.1, (1.5, 0.5))
    assert outbox(claimant) == [Report("body_told", {"role": 1, "by": 0})]
    claimant.step(1.2, (1.5, 0.5), {})
    assert claimant.role is None              # point 1 lost to the body, point 0 held: surplus
    assert claimant.claims(1.2) == {1: 0, BODY - 1: 1}
    claimant._check_done(1.3, (1.5, 1.5), {})
    assert claimant.done                      # every point held, one of them by the body

    # near enough to see the point, my own sensor shows nothing on it: free again
    claimant.step(1.4, (1.35, 0.0), {})
    assert 1 in claimant.told                 # (35 cm off: a body on it could be out of view)
    claimant.bodies.nearby = [(0.9, 0.2)]     # a robot beside it, not on it
    claimant.step(1.5, (1.05, 0.0), {})
    assert claimant.told == set() and claimant.role == 1     # and it is mine to take


def test_a_robot_told_of_a_body_takes_no_trade_onto_its_point() -> None:
    r = roles_of(2)
    r.set_role(0, "hungarian")
    r.on_verdict(m.Verdict(0, "t", 0, 2, 1, m.BODY_HOLDS, -1), 1.0, (0.9, 0.0))
    outbox(r)
    r.on_swap(m.Swap(5, "t", 0, 2, 1, 0, 10.0, 3), 1.1, (0.9, 0.0))   # point 1 for my 0: a big saving
    (v,) = outbox(r)
    assert isinstance(v, m.Verdict) and v.winner == -1 and r.role == 0


def test_a_robot_done_on_its_point_ignores_word_of_a_body_there() -> None:
    r = roles_of(2)
    r.set_role(1, "hungarian")
    r.done = True
    outbox(r)
    r.on_verdict(m.Verdict(0, "t", 0, 2, 1, m.BODY_HOLDS, -1), 1.0, (1.0, 0.0))
    assert r.told == set() and r.role == 1 and outbox(r) == []


def test_regrouping_leaves_the_point_done_and_the_role_in_that_order() -> None:
    r = roles_of(0)
    r.set_role(1, "hungarian")
    r.done = r.arrived = True
    outbox(r)
    r.leave(7.0)
    assert (r.role, r.done, r.arrived, r.surplus_since) == (None, False, False, 7.0)
    assert outbox(r) == [Report("undone", {"role": 1, "reason": "regroup"}),
                         Report("role", {"role": None, "reason": "regroup"})]


def test_the_nearest_rule_leaves_a_lower_ids_point_alone() -> None:
    r = roles_of(1, rule="nearest")
    claim(r, 0, 0)
    assert r.assign(1.0, (0.1, 0.0), {}, lambda: None)
    assert r.role == 1                        # point 0 is nearer, and robot 0's
    r2 = roles_of(0, rule="nearest")
    claim(r2, 1, 0)
    r2.assign(1.0, (0.1, 0.0), {}, lambda: None)
    assert r2.role == 0                       # a higher id's claim does not count


def test_a_crossed_pair_trades_when_it_saves_enough() -> None:
    r0, r1 = roles_of(0), roles_of(1)
    pos0, pos1 = (1.0, 0.1), (0.0, 0.1)       # each stands at the other's point
    r0.set_role(0, "hungarian")
    r1.set_role(1, "hungarian")
    claim(r0, 1, 1)
    claim(r1, 0, 0)
    outbox(r0)
    outbox(r1)
    r1.offer_trade(1.0, pos1, {0: peer(*pos0)})
    (offer,) = outbox(r1)
    assert isinstance(offer, m.Swap) and (offer.to, offer.mine, offer.yours) == (0, 1, 0)
    r0.on_swap(offer, 1.1, pos0)
    verdict, said = outbox(r0)
    assert isinstance(verdict, m.Verdict) and verdict.winner == 1 and r0.role == 1
    assert said == Report("role", {"role": 1, "reason": "traded", "to": 1, "gave": 0})
    r1.on_verdict(verdict, 1.2, pos1)
    assert r1.role == 0 and r1.offer is None and r1.traded.keys() == {0}


def test_a_robot_without_a_majority_takes_no_point_in_a_trade() -> None:
    """A robot without a role nearer a point than its holder offers to take it — unless
    it counts no majority (its lines stale: it may be regrouping, and it would drop the
    point again, leaving it empty at the completion)."""
    for cut in (False, True):
        r = roles_of(1)
        claim(r, 0, 1)                                          # robot 0 holds point 1, far from it
        if cut:
            for j in (2, 3):
                claim(r, j, -1)
            r.board.tick(10.0)                                  # robots 0, 2, 3 stale: no majority
            r.board.merge([Entry(0, 2, 0, 0, False, False, 1, False)])
        assert r.board.quorum() is not cut
        r.offer_trade(10.0, (0.95, 0.0), {0: peer(0.0, 0.0)})
        offers = [x for x in outbox(r) if isinstance(x, m.Swap)]
        assert [(o.to, o.mine, o.yours) for o in offers] == ([] if cut else [(0, -1, 1)])


def test_a_robot_the_team_view_leaves_out_takes_no_point_whose_robot_has_not_claimed_yet() -> None:
    """Three robots, two points, the whole team in view: robot 2 is left out.  The points'
    robots have not claimed them on its board yet (their claims are on their way: in a
    large team they take longer than TEAM_GRACE), so it takes neither, however long it
    has waited — until a point's robot claims another, or RESERVE_FOR has passed."""
    r = roles_of(2, view="team")
    where = {0: (-0.1, 0.0), 1: (1.1, 0.0), 2: (0.9, 0.3)}       # 2 is nearer point 1 than 0 is
    for j in (0, 1):
        r.board.merge([Entry(j, 1, 0, 0, True, False, -1, False)])
    assert not r.assign(0.0, where[2], {}, lambda: where)      # the starts: wait a while
    assert r.assign(TEAM_GRACE, where[2], {}, lambda: where) and r.role is None
    outbox(r)
    r.step(TEAM_GRACE + 3.0, where[2], {})
    assert r.role is None and outbox(r) == []                  # both points still on their way
    claim(r, 1, 0, version=2)                                  # robot 1 took point 0 after all
    r.step(TEAM_GRACE + 3.5, where[2], {})
    assert r.role == 1                                         # point 1 is free: nobody is coming
    r2 = roles_of(2, view="team")
    for j in (0, 1):
        r2.board.merge([Entry(j, 1, 0, 0, True, False, -1, False)])
    r2.assign(0.0, where[2], {}, lambda: where)
    r2.assign(TEAM_GRACE, where[2], {}, lambda: where)
    r2.step(TEAM_GRACE + RESERVE_FOR - 1.0, where[2], {})
    assert r2.role is None
    r2.step(TEAM_GRACE + RESERVE_FOR + 1.0, where[2], {})
    assert r2.role == 1                                        # (the nearer of the two)


def test_a_robot_that_comes_to_a_formation_under_way_takes_only_a_point_its_full_board_shows_free() -> None:
    """Robots claim a formation's points only once it is placed, after every robot counted
    has settled its rounds; claims on the board as I begin agreeing on it mean the team
    went on without me (a restart, a stall, a cut).  My own Hungarian over my neighbours
    would claim a point the team holds (campaign case 9326: the point a robot was done
    on, claimed by a robot restarted 0.2 s before the completion, recorded as held
    twice).  I claim nothing, and take a free point only after TEAM_GRACE, once every
    live robot's line is in."""
    board, out = Board(2, stale_after=CFG.stale_after), list[Out]()
    board.merge([Entry(0, 1, 0, 0, False, False, 0, True)])   # robot 0 done on point 0
    other = Board(1, stale_after=CFG.stale_after)
    board.merge_pulse(1, other.pulse())                        # robot 1 is live; its line not in
    board.tick(0.0)
    r = Roles(2, 0, CFG, board, Bodies(2, CFG, board, Peers(), out), out)
    r.place(list(POINTS), (0.5, 0.0))
    assert r.assign(0.0, (0.1, 0.0), {0: peer(0.0, 0.0)}, lambda: None)
    assert r.role is None and [x.data["reason"] for x in outbox(r) if x.kind == "role"] == ["joined"]
    r.step(TEAM_GRACE + 0.5, (0.1, 0.0), {})
    assert r.role is None                                      # robot 1 may hold point 1
    board.merge(other.gossip())                                # robot 1's line: no role
    r.step(TEAM_GRACE + 1.0, (0.1, 0.0), {})
    assert r.role == 1                                         # the free one, not the nearer
    fresh = roles_of(2)                                        # nobody claims yet: the Hungarian
    assert fresh.assign(0.0, (0.1, 0.0), {0: peer(0.9, 0.0)}, lambda: None) and fresh.role == 0


def test_a_claim_just_lapsed_stands_for_what_i_take_and_a_told_body_fills_nothing() -> None:
    """Robot 1 claims point 1, not done, and stops counting on my board (crashed, or cut
    off: a partition's far side lapses robot by robot).  For TOLD_WITHIN s its point is
    neither free for me to take nor filled for the completion — word of its death would
    come by then (agents/deaths.py).  After that, a robot I heard is judged by its body,
    which lies off the point: the point is free; one I never heard keeps its point.  A
    body I was only told of blocks the point but does not fill it."""
    r = roles_of(0)
    board, peers = r.board, r.bodies.peers
    board.tick(0.0)
    claim(r, 1, 1)
    peers.put(1, peer(0.6, 0.0))              # heard directly, last 40 cm short of point 1
    board.merge([Entry(2, 1, 0, 0, False, False, 0, False)])     # robot 2: never heard directly

    def still_there(t: float) -> None:        # robots 3 and 4, heard, without a role: my majority
        for j in (3, 4):
            board.merge([Entry(j, int(10 * t), 0, 0, False, False, -1, False)])
            peers.put(j, Peer(2.0, 2.0, 0.0, 0.0, t, t, 0, 1.0, 0.0, int(10 * t)))

    still_there(0.0)
    board.tick(4.0)                           # robots 1 and 2 lapse
    still_there(4.0)
    assert board.lapsed_within(TOLD_WITHIN) == {1, 2}
    assert r.claims(4.5) == {1: 1, 2: 0}
    assert r.claims(4.5, filled=True) == {}
    board.tick(8.5)
    still_there(8.5)
    assert r.claims(8.5) == {2: 0}            # 1 judged by its body; 2, never heard, stands
    r.told.add(1)                             # a neighbour says a body holds point 1
    assert r.claims(8.5) == {2: 0, BODY - 1: 1}
    assert r.claims(8.5, filled=True) == {2: 0}


def test_a_robot_stuck_short_of_its_point_trades_with_a_robot_done_beside_it() -> None:
    """Robot 0 holds point 0 but stands held off beyond robot 1, done on point 1: it
    offers robot 1 nothing until it has come no nearer for STUCK_AFTER s, then a trade
    marked ``stuck``, which robot 1, done, takes (the pair saves 0.6 m^2); an offer not
    marked so it refuses, as a done robot keeps its role."""
    stuck, done = roles_of(0), roles_of(1)
    for r in (stuck, done):
        claim(r, 2, -1)                       # a third robot: my majority
    stuck.set_role(0, "hungarian")
    claim(stuck, 1, 1, done=True)
    outbox(stuck)
    where = (1.3, 0.0)
    stuck.step(1.0, where, {1: peer(1.0, 0.0)})
    stuck.step(1.0 + STUCK_AFTER - 0.5, where, {1: peer(1.0, 0.0)})
    assert not [x for x in outbox(stuck) if isinstance(x, m.Swap)]
    stuck.step(1.0 + STUCK_AFTER + 0.5, where, {1: peer(1.0, 0.0)})
    (offer,) = [x for x in outbox(stuck) if isinstance(x, m.Swap)]
    assert (offer.to, offer.mine, offer.yours, offer.stuck) == (1, 0, 1, True)

    done.set_role(1, "hungarian")
    claim(done, 0, 0)
    done._check_done(2.0, (1.0, 0.0), {})
    assert done.done
    outbox(done)
    done.on_swap(m.Swap(0, "t", 0, 1, 0, 1, offer.gain, 7), 20.0, (1.0, 0.0))    # not stuck
    (no,) = outbox(done)
    assert isinstance(no, m.Verdict) and no.winner == -1 and done.done and done.role == 1
    done.on_swap(offer, 20.1, (1.0, 0.0))
    got = outbox(done)
    assert isinstance(got[0], m.Verdict) and got[0].winner == 0
    assert done.role == 0 and not done.done


def test_a_robot_told_dead_that_was_done_on_its_point_leaves_its_body_there() -> None:
    """Robot 1, done on point 1, is told dead (I never heard it, and know no body): its
    own last line put its body on the point, which stays held, for what I take and for
    the completion; a robot that claims it loses it."""
    r = roles_of(0)
    claim(r, 1, 1, done=True)
    r.board.forget(1, 0)                      # told dead by its neighbours
    assert r.claims(1.0) == {BODY - 1: 1} and r.claims(1.0, filled=True) == {BODY - 1: 1}
    r.set_role(1, "available")
    r.step(1.1, (0.5, 0.0), {})
    assert r.role == 0
    r.board.readmit(1)                        # (back after all: its new line will say where)
    assert r.claims(1.2) == {0: 0}
