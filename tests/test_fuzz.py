"""Hostile input at a robot's inbox: rejected and counted, the robot unharmed and unmoved."""

from __future__ import annotations

import math

import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from formation.agents.config import RobotConfig
from formation.agents.robot import MOVE, Robot
from formation.transport import messages as m
from formation.transport.bus import key
from formation.transport.memory import MemoryBus
from formation.transport.vtime import VirtualClockLoop

TEAM = "red"
CFG = RobotConfig(team=TEAM, formations=(("tri", ((0.0, 0.0), (0.4, 0.0), (0.2, 0.35))),
                                          ("pair", ((0.0, 0.0), (0.35, 0.0)))))
R2R = [key(TEAM, "r2r", i) for i in range(4)]


def _state(sender: int, epoch: int, seq: int, **kw) -> m.State:
    base = dict(sender=sender, team=TEAM, epoch=epoch, seq=seq, t=1.0, x=0.4, y=0.1, theta=0.0, v=0.0, round=0,
                mass=None, placement=[], placement_origin=-1, z=1.0, eta=0.0, board=[])
    base.update(kw)
    return m.State(**base)


@pytest.fixture(scope="module")
def robot():
    """Robot 1 on formation 1, moving to role 2, after hearing robots 0 and 2."""
    loop = VirtualClockLoop(10.0)
    bus = MemoryBus()
    r = Robot(1, CFG, bus)

    async def setup() -> None:
        r._dispatch(key(TEAM, "nbrs", 1), m.encode(m.Neighbours(1, 0.0, [0, 2])))
        for i in range(4):
            r._dispatch(key(TEAM, "pose", 1), m.encode(m.Pose(1, 0.1 * i, 0.5, 0.5, 0.3)))
        r._tick(loop.time())
        r._switch(1, loop.time(), by="test")
        r._set_placement((0.3, 0.3, 1.0, 0.0), 0)
        r._form().roles.set_role(1, "test")
        r._dispatch(R2R[0], m.encode(_state(0, 1, 50, placement=[0.3, 0.3, 1.0, 0.0], placement_origin=0)))
        r._dispatch(R2R[2], m.encode(_state(2, 1, 70)))

    loop.run_until_complete(setup())
    assert r.phase == MOVE and r.epoch == 1
    yield r, loop
    for s in r._subs:
        s.close()
    loop.close()


def decisions(r: Robot) -> tuple:
    e, form = r.board.own, r._form()
    roles = form.roles
    return (r.phase, r.epoch, form.agreement.round, roles.role, form.placement, form.origin, tuple(roles.targets),
            roles.done, e.version, sorted((x.robot, x.version) for x in r.board.entries.values()),
            {j: p.seq for j, p in r.peers.items()}, r.nbrs)


def valid_bytes() -> st.SearchStrategy[bytes]:
    return st.builds(lambda s, i: m.encode(_state(s % 4, 1, 10_000 + i)), st.integers(0, 3), st.integers(0, 100))


hostile = st.one_of(
    st.binary(max_size=300),                                                       # random bytes
    valid_bytes().flatmap(lambda b: st.integers(0, len(b) - 1).map(lambda k: b[:k])),   # truncated MessagePack
    st.builds(lambda v: msgspec.msgpack.encode(["state", v, TEAM, 1]), st.one_of(st.text(), st.none())),  # wrong types
    st.builds(lambda tag: msgspec.msgpack.encode([tag, 1, 2, 3]), st.text(max_size=10).filter(
        lambda t: t not in {"state", "negotiate", "verdict", "pose", "nbrs", "cmd", "report", "hello", "control"})),
    st.builds(lambda x: m.encode(_state(0, 1, 99_999, x=x)), st.sampled_from([math.nan, math.inf, -math.inf])),
    st.builds(lambda x: m.encode(_state(2, 1, 99_999, z=x, eta=x)), st.sampled_from([1e308, -1e308])),   # huge
    st.builds(lambda x: m.encode(m.Negotiate(0, TEAM, 1, 1, 1, x, False, 1)), st.sampled_from([math.nan, math.inf])),
)


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(payload=hostile, on=st.sampled_from(R2R[:3]))
def test_hostile_payloads_are_rejected_and_change_nothing(robot, payload: bytes, on: str) -> None:
    r, loop = robot
    before, rejected = decisions(r), r.bus.counters.rejected

    async def feed() -> None:
        r._dispatch(on, payload)

    loop.run_until_complete(feed())
    assert r.bus.counters.rejected == rejected + 1
    assert decisions(r) == before


@settings(max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(sender=st.sampled_from([0, 2]), seq=st.integers(0, 49), epoch=st.integers(0, 1), x=st.floats(-5, 5))
def test_replayed_old_messages_are_counted_and_ignored(robot, sender: int, seq: int, epoch: int, x: float) -> None:
    """Replays: an older sequence number from a known sender, on an old or the current epoch."""
    r, loop = robot
    before, stale = decisions(r), r.counts.get("stale", 0)

    async def feed() -> None:
        r._dispatch(R2R[sender], m.encode(_state(sender, epoch, seq, x=x, placement=[9.0, 9.0, 0.0, 1.0],
                                                 placement_origin=0)))

    loop.run_until_complete(feed())
    assert r.counts.get("stale", 0) == stale + 1
    assert decisions(r) == before


def test_forged_sender_wrong_team_and_impossible_epoch_are_rejected(robot) -> None:
    r, loop = robot
    before = decisions(r)
    forged = [(R2R[2], m.encode(_state(0, 1, 10**6))),            # sender 0 on robot 2's key
              (R2R[0], m.encode(_state(0, 1, 10**6, team="blue"))),
              (R2R[0], m.encode(_state(0, 7, 10**6))),            # no formation 7
              (R2R[1], m.encode(_state(1, 1, 10**6))),            # my own id
              (key(TEAM, "pose", 1), m.encode(m.Pose(3, 0.0, 9.0, 9.0, 0.0))),  # someone else's pose
              (R2R[0], m.encode(m.Control("stop", 0.0))),          # a "stop" on a radio key
              (R2R[2], m.encode(m.Pose(1, 0.0, 9.0, 9.0, 0.0)))]   # a pose on a radio key
    reasons = dict(r.bus.counters.reasons)

    async def feed() -> None:
        for k, p in forged:
            r._dispatch(k, p)

    loop.run_until_complete(feed())
    got = {k: v - reasons.get(k, 0) for k, v in r.bus.counters.reasons.items() if v != reasons.get(k, 0)}
    assert got == {"wrong-sender": 3, "wrong-team": 1, "bad-epoch": 1, "wrong-key": 2}
    assert decisions(r) == before and not r.stopped
