"""The team board (agents/board.py): versioned lines, gossip merge, team-wide questions."""

from __future__ import annotations

import itertools

from hypothesis import given, settings
from hypothesis import strategies as st

from formation.agents.board import Board
from formation.agents.deaths import TELL_FOR
from formation.agents.gossip import GOSSIP_SLICE
from formation.transport.messages import Entry, Pulse


def line(robot: int, version: int, epoch: int = 0, rnd: int = 0, stable: bool = False, more: bool = False,
         role: int = -1, done: bool = False) -> Entry:
    return Entry(robot, version, epoch, rnd, stable, more, role, done)


def board_with(me: int, *lines: Entry) -> Board:
    b = Board(me)
    b.merge(list(lines))
    return b


def test_new_board_knows_only_itself() -> None:
    b = Board(3)
    assert b.known() == [3]
    assert b.own == line(3, 0)
    assert b.changed


def test_set_own_bumps_version_only_on_change() -> None:
    b = Board(1)
    b.set_own(epoch=0, round=1)
    assert b.own.version == 1 and b.own.round == 1
    b.changed = False
    b.set_own(round=1)                      # nothing new
    assert b.own.version == 1
    assert not b.changed
    b.set_own(stable=True, role=2)
    assert b.own.version == 2
    assert (b.own.stable, b.own.role, b.own.round) == (True, 2, 1)
    assert b.changed


def test_higher_version_replaces_lower() -> None:
    b = Board(0)
    b.merge([line(1, 3, role=2)])
    b.changed = False
    b.merge([line(1, 2, role=5)])           # older: ignored
    assert b.entries[1].role == 2
    assert not b.changed
    b.merge([line(1, 3, role=7)])           # same version: not news either
    assert b.entries[1].role == 2
    b.merge([line(1, 4, role=0)])
    assert b.entries[1] == line(1, 4, role=0)
    assert b.changed


def test_own_line_is_never_overwritten_by_others() -> None:
    b = Board(0)
    b.set_own(role=1)
    mine = b.own
    b.merge([line(0, 99, role=4, done=True)])     # a stale or forged copy of my line
    assert b.own == mine


def test_lines_travel_hop_by_hop() -> None:
    a, b, c = Board(0), Board(1), Board(2)
    a.set_own(role=0)
    b.merge(a.lines())
    c.merge(b.lines())
    assert c.known() == [0, 1, 2]
    assert c.entries[0] == a.own


def test_all_settled() -> None:
    b = board_with(0, line(1, 1, epoch=2, rnd=3, stable=True), line(2, 1, epoch=2, rnd=4))
    b.set_own(epoch=2, round=3, stable=True)
    assert b.all_settled(2, 3)              # robot 2 is already past round 3
    assert not b.all_settled(2, 4)          # robot 2 is in round 4 but not stable there
    b.merge([line(2, 2, epoch=2, rnd=4, stable=True)])
    assert not b.all_settled(2, 4)          # 0 and 1 are still in round 3
    b.merge([line(3, 1, epoch=1, rnd=9, stable=True)])
    assert not b.all_settled(2, 3)          # robot 3 is behind, on an earlier formation
    b.merge([line(3, 2, epoch=3)])
    assert b.all_settled(2, 3)              # ... and now ahead on a later one


def test_wants_more() -> None:
    b = board_with(0, line(1, 1, epoch=1, rnd=2, stable=True, more=False))
    b.set_own(epoch=1, round=2, stable=True)
    assert not b.wants_more(1, 2)
    b.merge([line(2, 1, epoch=1, rnd=2, stable=True, more=True)])
    assert not b.wants_more(1, 2)           # one of three: the majority says enough
    b.merge([line(3, 1, epoch=1, rnd=2, stable=True, more=True)])
    assert not b.wants_more(1, 2)           # two of four: not a majority
    b.merge([line(4, 1, epoch=1, rnd=2, stable=True, more=True)])
    assert b.wants_more(1, 2)               # three of five
    assert not b.wants_more(1, 3)
    assert not b.wants_more(0, 2)           # flags of another formation do not count
    c = board_with(0, line(1, 1, epoch=1, rnd=3))
    c.set_own(epoch=1, round=2)
    assert c.wants_more(1, 2)               # somebody already started the next iteration


def test_all_done() -> None:
    b = board_with(0, line(1, 1, epoch=1, done=True), line(2, 1, epoch=2))
    b.set_own(epoch=1, done=False)
    assert not b.all_done(1)
    b.set_own(done=True)
    assert b.all_done(1)                    # robot 2 has moved on: it was done with 1
    b.merge([line(3, 1, epoch=0, done=True)])
    assert not b.all_done(1)                # robot 3 is still on formation 0


def test_claims_and_population() -> None:
    b = board_with(0, line(1, 1, epoch=1, role=2), line(2, 1, epoch=1, role=-1),
                   line(3, 1, epoch=0, role=1), line(4, 1, epoch=2, role=0))
    b.set_own(epoch=1, role=0)
    assert b.claims(1) == {0: 0, 1: 2}
    assert b.claims(0) == {3: 1}
    assert b.population(1) == 4             # 0, 1, 2 and 4 (ahead); not 3
    assert b.population(3) == 0


# -- merge order independence --

fields = st.tuples(st.integers(0, 3), st.integers(0, 4), st.booleans(), st.booleans(),
                   st.integers(-1, 5), st.booleans())


@st.composite
def histories(draw):
    """Every version each robot ever wrote (only the owner writes its line, so one robot
    and version always carry the same content), and the robot whose board it is."""
    robots = draw(st.integers(2, 6))
    out: list[Entry] = []
    for r in range(robots):
        for v in range(1, draw(st.integers(1, 5)) + 1):
            out.append(Entry(r, v, *draw(fields)))
    return draw(st.integers(0, robots - 1)), out


@settings(max_examples=150, deadline=None)
@given(histories(), st.data())
def test_merge_order_does_not_matter(case, data) -> None:
    me, lines = case
    boards = []
    for _ in range(3):
        # any interleaving, with repeats, in batches of any size, as gossip delivers them
        order = data.draw(st.permutations(lines + data.draw(st.lists(st.sampled_from(lines), max_size=8))))
        cuts = sorted(data.draw(st.lists(st.integers(0, len(order)), max_size=4)))
        b = Board(me)
        for lo, hi in itertools.pairwise([0, *cuts, len(order)]):
            b.merge(order[lo:hi])
        boards.append(b)
    latest = {}
    for e in lines:
        if e.robot != me and (e.robot not in latest or e.version > latest[e.robot].version):
            latest[e.robot] = e
    for b in boards:
        assert b.own == line(me, 0)
        assert {r: e for r, e in b.entries.items() if r != me} == latest
        assert b.known() == boards[0].known()


# -- the pulse: who is live, in N/8 bytes a period --

def exchange(boards: list[Board], links: list[tuple[int, int]], now: float, rounds: int = 1) -> None:
    """``rounds`` of broadcasts at ``now``: every board hears its linked neighbours."""
    for b in boards:
        b.tick(now)
    for _ in range(rounds):
        sent = {b.me: (b.gossip(), b.pulse()) for b in boards}
        for a, c in links:
            for x, y in ((a, c), (c, a)):
                lines, pulse = sent[x]
                boards[y].merge(lines)
                boards[y].merge_pulse(x, pulse)


def chain(n: int, stale_after: float = 4.0) -> tuple[list[Board], list[tuple[int, int]]]:
    return [Board(i, stale_after=stale_after) for i in range(n)], [(i, i + 1) for i in range(n - 1)]


def test_the_pulse_makes_every_robot_of_a_chain_a_member_of_every_board() -> None:
    boards, links = chain(6)
    exchange(boards, links, 0.0, rounds=6)
    for b in boards:
        assert b.known() == list(range(6)) and b.quorum()


def test_a_robot_silent_for_the_stale_window_stops_counting_and_counts_again_when_heard() -> None:
    boards, links = chain(4)
    exchange(boards, links, 0.0, rounds=4)
    # robot 3 falls silent (crash or partition): its neighbours hear nothing of it
    t = 0.0
    while t < 5.0:
        t += 0.1
        exchange(boards[:3], links[:2], t)
    assert boards[0].known() == [0, 1, 2] and boards[0].stale_robots() == {3}
    assert boards[0].quorum()                      # 3 of the 4 ever known
    assert not boards[0].all_done(0) or boards[0].all_done(0) == boards[1].all_done(0)
    exchange(boards, links, t + 0.1, rounds=4)    # 3 is back
    assert boards[0].known() == [0, 1, 2, 3] and not boards[0].stale_robots()


def test_a_live_robot_whose_line_has_not_arrived_answers_no() -> None:
    a, b = Board(0, stale_after=4.0), Board(1, stale_after=4.0)
    a.set_own(done=True)
    b.set_own(done=True)
    assert a.all_done(0)
    a.merge_pulse(1, b.pulse())                  # I know 1 is live, not yet what it says
    assert a.stale_robots() == frozenset() and not a.all_done(0) and not a.all_settled(0, 0)
    a.merge(b.gossip())
    assert a.all_done(0)


def test_neighbours_that_agree_on_the_pulse_send_no_sets() -> None:
    boards, links = chain(5)
    exchange(boards, links, 0.0, rounds=6)
    sizes = [sum(len(raw) for _, raw in b.pulse().sets) for b in boards]
    assert sizes == [0] * 5                        # digests alone: every neighbour has it all
    exchange(boards, links, 1.0)                   # a new period: my own bit is news
    assert all(b.pulse().sets for b in boards)


def test_gossip_fits_its_room_and_what_does_not_fit_stays_news() -> None:
    b = Board(0, stale_after=4.0)
    b.merge([line(r, 1, role=r) for r in range(1, 60)])      # a big board: not sent whole
    first = b.gossip(room=10 * 20)
    assert len(first) == 10 and first[0].robot == 0
    second = b.gossip(room=10 * 20)
    assert {e.robot for e in second[1:]}.isdisjoint(e.robot for e in first[1:])
    sent = {e.robot for e in first + second}
    while len(sent) < 60:
        batch = b.gossip(room=10 * 20)
        assert batch
        sent |= {e.robot for e in batch}
    assert sent == set(range(60))


def test_a_small_board_that_does_not_fit_its_room_still_sends_every_line() -> None:
    """A board small enough to go whole, whose lines do not all fit (start lines, a
    broadcast full of consensus sums): every line still goes out, and a line that
    changes goes out as news — not always the same first few lines of the board."""
    b = Board(0, stale_after=4.0)
    b.merge([line(r, 1, role=r) for r in range(1, 20)])
    sent: set[int] = set()
    for _ in range(10):
        sent |= {e.robot for e in b.gossip(room=10 * 20)}
    assert sent == set(range(20))
    b.merge([line(19, 2, role=5)])                 # the board's last line changes
    assert 19 in {e.robot for e in b.gossip(room=10 * 20)}


def test_a_line_is_not_sent_again_because_time_passed() -> None:
    """No heartbeat floods: a team that agrees is quiet."""
    b = Board(0, stale_after=4.0)
    b.merge([line(r, 1) for r in range(1, 60)])
    for t in range(30):                            # drain the news and the new
        b.tick(0.1 * t)
        b.gossip()
    b.tick(3.0)                                    # (all still live: heard within the window)
    assert len(b.known()) == 60
    assert len(b.gossip()) == 1 + GOSSIP_SLICE     # my line and the rotation's slice


def test_a_robot_taken_for_gone_whose_bit_is_in_a_later_period_is_back() -> None:
    """Robot 0 took robot 2 for dead (silent through a cut); after the heal robot 2 is
    not its radio neighbour, but robot 1's pulse carries 2's bit of a period after it
    went: robot 2 lives.  Bits of the periods before it went are no evidence."""
    a, b, c = Board(0, stale_after=4.0), Board(1, stale_after=4.0), Board(2, stale_after=4.0)
    for board in (a, b, c):
        board.tick(0.0)
    b.merge_pulse(2, c.pulse())                  # 1 heard 2 in period 0
    a.forget(2)                                  # 0 takes 2 for gone in period 0
    assert a.merge_pulse(1, b.pulse()) == []
    for board in (a, b, c):
        board.tick(3.0)
    b.merge_pulse(2, c.pulse())                  # 2 is live in period 3, and 1 passes it on
    assert a.merge_pulse(1, b.pulse()) == [2]
    a.readmit(2)
    assert a.merge_pulse(1, b.pulse()) == []
    assert 2 not in a.gone


def test_a_death_found_in_radio_range_is_told_hop_by_hop_and_refuted_by_life() -> None:
    """Robot 1 finds robot 2 dead (silent in its radio range); robot 0, which never heard
    2 — its own pulse stops counting 2 as it would a robot cut off — learns it from 1's
    pulse, forgets 2, and passes the word on.  A robot whose sets hold 2's bit of a period at or after the death's
    ``since`` takes the word for stale: 2 was live after its finder last heard of it."""
    a, b, c = Board(0, stale_after=4.0), Board(1, stale_after=4.0), Board(2, stale_after=4.0)
    for board in (a, b, c):
        board.tick(0.0)
    b.merge([c.own])
    b.merge_pulse(2, c.pulse())
    a.merge([c.own])
    a.merge_pulse(1, b.pulse())                  # 0 knows 2 by 1's word only
    for board in (a, b):
        board.tick(4.0)                          # (2 is silent from period 0 on)
    assert not b.is_live(2)
    b.forget(2, b.found_since(2))                # found dead by its radio neighbour
    told = b.pulse().dead
    assert told and told[0][0] == 2
    assert a.told_dead(b.pulse()) == told
    a.forget(*told[0])
    assert 2 in a.gone and 2 not in a.ever and a.pulse().dead == told   # passed on
    assert a.told_dead(b.pulse()) == []          # (news once)
    d = Board(3, stale_after=4.0)                # a robot that heard 2 live after it "died"
    d.tick(4.0)
    d.merge_pulse(2, Pulse(4, [0] * 5, [(4, (1 << 2).to_bytes(1, "little"))]))
    assert d.told_dead(b.pulse()) == []
    for board in (a, b):
        board.tick(4.0 + TELL_FOR + 0.5)
    assert b.pulse().dead == [] and a.pulse().dead == []     # told for TELL_FOR s


def test_a_robot_taken_for_dead_that_comes_back_is_no_longer_told_of() -> None:
    b = Board(1, stale_after=4.0)
    b.tick(0.0)
    b.merge([Entry(2, 1, 0, 0, False, False, -1, False)])
    b.tick(5.0)
    b.forget(2, b.found_since(2))
    assert b.pulse().dead
    b.readmit(2)
    assert b.pulse().dead == [] and 2 not in b.deaths.since
