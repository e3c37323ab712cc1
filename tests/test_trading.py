"""Neighbours trading roles (agents/negotiation.py, offer_trade / on_swap; agents/assignment.py):
a trade is offered when it lowers the pair's summed squared distance by the margin, made
by the asked robot from where it stands, and completed by the asker on the answer; done
robots keep their roles (but for a stuck robot: tests/test_roles.py)."""

from __future__ import annotations

import asyncio

import pytest

from formation.agents.assignment import SWAP_MARGIN, swap_gain
from formation.agents.config import RobotConfig
from formation.agents.robot import MOVE, Robot
from formation.agents.roles import Roles
from formation.transport import messages as m
from formation.transport.bus import Inbox, key
from formation.transport.memory import MemoryBus
from formation.transport.vtime import VirtualClockLoop

TEAM = "team"
CFG = RobotConfig(team=TEAM, formations=(("pair", ((0.0, 0.0), (1.0, 0.0))),))
PLACEMENT = (0.5, 0.0, 1.0, 0.0)          # the template where it stands: role 0 at (0, 0), role 1 at (1, 0)


def test_swap_gain() -> None:
    assert swap_gain((0.0, 0.0), (1.0, 0.0), (0.5, 0.0)) == pytest.approx(0.75)
    assert swap_gain((0.0, 0.0), None, (0.5, 0.0)) == pytest.approx(-0.25)     # taking a point costs
    assert swap_gain((0.0, 0.0), (0.0, 2.0), None) == pytest.approx(4.0)       # giving one up saves


class Pair:
    """Robots 0 and 1 in formation, each knowing the other's position and line, and the
    radio traffic between them in ``air``."""

    def __init__(self, pos: dict[int, tuple[float, float]], roles: dict[int, int]) -> None:
        self.loop = VirtualClockLoop(5.0)
        self.bus = MemoryBus()
        self.air = Inbox()
        self.bus.subscribe(key(TEAM, "r2r", None) + "/*", self.air)
        self.r = {i: Robot(i, CFG, self.bus) for i in (0, 1)}
        self.run(self._setup(pos, roles))

    def run(self, coro):
        return self.loop.run_until_complete(coro)

    async def _setup(self, pos: dict[int, tuple[float, float]], roles: dict[int, int]) -> None:
        for i, r in self.r.items():
            r._dispatch(key(TEAM, "nbrs", i), m.encode(m.Neighbours(i, 0.0, [1 - i])))
            for k in range(4):
                r._dispatch(key(TEAM, "pose", i), m.encode(m.Pose(i, 0.1 * k, *pos[i], 0.0)))
            r._tick(self.loop.time())
            r._set_placement(PLACEMENT, 0)
            r._form().roles.set_role(roles[i], "test")
            assert r.phase == MOVE
        await self.exchange()               # each hears the other's state and board line

    async def exchange(self) -> list[m.Message]:
        """Broadcast both states, then hand every radio message to the other robot."""
        for r in self.r.values():
            r._broadcast(self.loop.time())
        return await self.deliver()

    async def deliver(self) -> list[m.Message]:
        await asyncio.sleep(0.1)
        got = []
        for k, payload in self.air.drain():
            msg = m.decode(payload)
            got.append(msg)
            self.r[1 - msg.sender]._dispatch(k, payload)
        return got

    def offer(self, i: int) -> list[m.Message]:
        async def go() -> list[m.Message]:
            r = self.r[i]
            now = self.loop.time()
            r._form().roles.offer_trade(now, r._pos(), r._same_epoch_peers(now))
            return await self.deliver()
        return self.run(go())

    def roles(self, i: int) -> Roles:
        return self.r[i]._form().roles

    def close(self) -> None:
        for r in self.r.values():
            for s in r._subs:
                s.close()
        self.loop.close()


@pytest.fixture
def pair_factory():
    made: list[Pair] = []

    def make(pos, roles) -> Pair:
        made.append(Pair(pos, roles))
        return made[-1]

    yield make
    for p in made:
        p.close()


def test_crossed_robots_trade(pair_factory) -> None:
    # robot 1 stands at role 0's point, robot 0 at role 1's: each holds the far one
    p = pair_factory({0: (1.0, 0.1), 1: (0.0, 0.1)}, {0: 0, 1: 1})
    out = p.offer(1)                                        # the higher id asks
    swaps = [x for x in out if isinstance(x, m.Swap)]
    assert len(swaps) == 1 and swaps[0].to == 0 and (swaps[0].mine, swaps[0].yours) == (1, 0)
    assert p.roles(0).role == 1                                 # the asked robot traded at once ...
    reply = p.run(p.deliver())                              # ... and its answer completes it
    assert any(isinstance(x, m.Verdict) and x.winner == 1 for x in out + reply)
    assert p.roles(1).role == 0 and p.roles(1).offer is None
    assert p.roles(0).traded.keys() == {1} and p.roles(1).traded.keys() == {0}


def test_no_offer_when_a_trade_saves_less_than_the_margin(pair_factory) -> None:
    p = pair_factory({0: (0.0, 0.1), 1: (1.0, 0.1)}, {0: 0, 1: 1})       # already the best
    assert not [x for x in p.offer(1) if isinstance(x, m.Swap)]
    assert (p.roles(0).role, p.roles(1).role) == (0, 1)


def test_the_lower_id_does_not_ask(pair_factory) -> None:
    p = pair_factory({0: (1.0, 0.1), 1: (0.0, 0.1)}, {0: 0, 1: 1})
    assert not [x for x in p.offer(0) if isinstance(x, m.Swap)]


def test_a_done_robot_keeps_its_role(pair_factory) -> None:
    p = pair_factory({0: (1.0, 0.1), 1: (0.0, 0.1)}, {0: 0, 1: 1})
    p.roles(0).done = True                                      # (its line says so only later)
    out = p.offer(1)
    assert any(isinstance(x, m.Swap) for x in out)          # robot 1 does not know yet ...
    reply = p.run(p.deliver())
    assert any(isinstance(x, m.Verdict) and x.winner == -1 for x in out + reply)   # ... robot 0 says no
    assert (p.roles(0).role, p.roles(1).role) == (0, 1)


def test_the_asked_robot_judges_from_where_it_stands(pair_factory) -> None:
    """An offer computed from a stale position: the asked robot has since reached its
    point, and its own share makes the trade not worth it."""
    p = pair_factory({0: (1.0, 0.1), 1: (0.0, 0.1)}, {0: 0, 1: 1})

    async def moved() -> None:
        r0 = p.r[0]
        r0._dispatch(key(TEAM, "pose", 0), m.encode(m.Pose(0, 1.0, 0.0, 0.0, 0.0)))   # at role 0's point
    p.run(moved())
    share = swap_gain((0.0, 0.1), (1.0, 0.0), (0.0, 0.0))
    assert share + swap_gain((0.0, 0.0), (0.0, 0.0), (1.0, 0.0)) < SWAP_MARGIN
    out = p.offer(1)
    reply = p.run(p.deliver())
    assert any(isinstance(x, m.Verdict) and x.winner == -1 for x in out + reply)
    assert (p.roles(0).role, p.roles(1).role) == (0, 1)


def test_a_robot_without_a_role_asks_a_holder_whatever_their_ids(pair_factory) -> None:
    """With more robots than points, the robot left without one takes the point of a
    holder that is farther from it — the lower id asking the higher (between two holders
    only the higher id asks); the holder never asks it, so two offers never cross."""
    p = pair_factory({0: (1.0, 0.1), 1: (-1.0, 0.1)}, {0: None, 1: 1})
    assert not [x for x in p.offer(1) if isinstance(x, m.Swap)]          # the holder does not ask
    out = p.offer(0)
    swaps = [x for x in out if isinstance(x, m.Swap)]
    assert len(swaps) == 1 and swaps[0].to == 1 and (swaps[0].mine, swaps[0].yours) == (-1, 1)
    assert p.roles(1).role is None                              # robot 1 gave its point up ...
    reply = p.run(p.deliver())
    assert any(isinstance(x, m.Verdict) and x.winner == 0 for x in out + reply)
    assert p.roles(0).role == 1                                 # ... and robot 0 holds it


def test_a_robot_without_a_role_does_not_take_a_nearer_holders_point(pair_factory) -> None:
    p = pair_factory({0: (2.0, 0.1), 1: (1.1, 0.1)}, {0: None, 1: 1})
    assert not [x for x in p.offer(0) if isinstance(x, m.Swap)]
    assert (p.roles(0).role, p.roles(1).role) == (None, 1)
