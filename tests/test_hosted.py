"""Many robots on one session, radio subscriptions that follow the topology
(transport/hosted.py): on a recording bus on the virtual clock, then over real zenoh
sessions on loopback — a process receives nothing from a robot out of its robots' range."""

from __future__ import annotations

import asyncio

from livebus import sync, wait_until, zenoh_pair

from formation.agents.config import RobotConfig
from formation.agents.robot import Robot
from formation.transport import messages as m
from formation.transport import vtime
from formation.transport.auth import TAG_LEN, AuthBus
from formation.transport.bus import Counters, Inbox, key
from formation.transport.hosted import Host

TEAM = "t"


class _Sub:
    def __init__(self, net: RecordingNet, pattern: str, inbox) -> None:
        self.net, self.pattern, self.inbox = net, pattern, inbox

    def close(self) -> None:
        self.net.subs.remove(self)
        self.net.log.append(("undeclare", self.pattern))


class RecordingNet:
    """A process bus that records declarations and hands a publication to matching inboxes."""

    def __init__(self) -> None:
        self.counters = Counters()
        self.subs: list[_Sub] = []
        self.log: list[tuple[str, str]] = []

    def subscribe(self, pattern: str, inbox, owner: int | None = None) -> _Sub:
        s = _Sub(self, pattern, inbox)
        self.subs.append(s)
        self.log.append(("declare", pattern))
        return s

    def publish(self, k: str, payload: bytes) -> None:
        for s in list(self.subs):
            if s.pattern == k:
                s.inbox.put(k, payload)

    def radio_keys(self) -> set[str]:
        return {s.pattern for s in self.subs if "/r2r/" in s.pattern}


def _nbrs(rid: int, ids: list[int]) -> bytes:
    return m.encode(m.Neighbours(rid, 0.0, ids))


def test_subscriptions_follow_the_neighbours_with_a_hold() -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        net = RecordingNet()
        host = Host(net, TEAM, [0, 1], hold=2.0, loop=loop)
        boxes = {rid: Inbox() for rid in (0, 1)}
        for rid, box in boxes.items():
            host.bus(rid).subscribe(key(TEAM, "r2r") + "/*", box, owner=rid)
            host.bus(rid).subscribe(key(TEAM, "nbrs", rid), box)
        assert net.radio_keys() == set()              # no neighbours yet: nothing declared
        net.publish(key(TEAM, "nbrs", 0), _nbrs(0, [1, 2, 3]))
        net.publish(key(TEAM, "nbrs", 1), _nbrs(1, [0, 2]))
        assert net.radio_keys() == {key(TEAM, "r2r", i) for i in (0, 1, 2, 3)}
        assert host.declared == 4                     # robot 2 is a neighbour of both: one subscription
        # a sample reaches the hosted robots in its sender's range, never the sender itself
        for box in boxes.values():
            box.drain()
        net.publish(key(TEAM, "r2r", 3), b"from 3")
        net.publish(key(TEAM, "r2r", 0), b"from 0")
        assert [p for _, p in boxes[0].drain()] == [b"from 3"]
        assert [p for _, p in boxes[1].drain()] == [b"from 0"]
        # robot 3 leaves the range: its key stays subscribed for the hold, what comes is filtered
        net.publish(key(TEAM, "nbrs", 0), _nbrs(0, [1, 2]))
        boxes[0].drain()
        net.publish(key(TEAM, "r2r", 3), b"late")
        assert not len(boxes[0]) and not len(boxes[1]) and host.filtered == 1
        assert key(TEAM, "r2r", 3) in net.radio_keys()
        # back within the hold: nothing declared again
        await asyncio.sleep(1.0)
        net.publish(key(TEAM, "nbrs", 0), _nbrs(0, [1, 2, 3]))
        await asyncio.sleep(1.5)
        assert host.declared == 4 and host.undeclared == 0
        # gone for longer than the hold: undeclared, once
        net.publish(key(TEAM, "nbrs", 0), _nbrs(0, [1, 2]))
        await asyncio.sleep(2.5)
        assert key(TEAM, "r2r", 3) not in net.radio_keys() and host.undeclared == 1
        # an unchanged topology (the world's refresh every second) declares nothing
        before = list(net.log)
        net.publish(key(TEAM, "nbrs", 1), _nbrs(1, [0, 2]))
        assert net.log == before
        host.close()
        assert net.radio_keys() == set()

    vtime.run(main())


def test_each_robot_counts_its_own_and_the_lowest_reports_the_process() -> None:
    async def main() -> None:
        net = RecordingNet()
        host = Host(net, TEAM, [4, 2, 7], tag_bytes=TAG_LEN, loop=asyncio.get_running_loop())
        host.bus(2).publish(key(TEAM, "r2r", 2), b"x" * 10)
        host.bus(7).publish(key(TEAM, "r2r", 7), b"y" * 20)
        host.bus(7).publish(key(TEAM, "cmd", 7), b"not radio")
        host.filtered = 5
        net.counters.reject("bad-mac")
        c2, c4, c7 = (host.bus(i).counters for i in (2, 4, 7))
        assert c2.air == {2: [10 + TAG_LEN, 1]} and c7.air == {7: [20 + TAG_LEN, 1]} and c4.air == {}
        assert (c2.sent, c4.sent, c7.sent) == (1, 0, 1)
        assert c2.as_dict()["radio_filtered"] == 5 and c2.as_dict()["rejected"] == 1
        assert c2.as_dict()["radio_declared"] == host.declared and c4.as_dict()["radio_declared"] == 0
        assert c4.as_dict()["radio_filtered"] == 0 and c7.as_dict()["rejected"] == 0

    vtime.run(main())


async def test_a_process_receives_nothing_from_a_robot_out_of_range() -> None:
    """Robots 0 and 1 hosted on session B, robots 2 and 3 publishing on session A: only
    what the topology puts in range crosses the network, and through the team key."""
    async with zenoh_pair() as (a, b):
        key_ = b"k" * 32
        net_a, net_b = AuthBus(a, key_), AuthBus(b, key_)
        host = Host(net_b, TEAM, [0, 1], tag_bytes=TAG_LEN, hold=0.2)
        boxes = {rid: Inbox() for rid in (0, 1)}
        for rid, box in boxes.items():
            host.bus(rid).subscribe(key(TEAM, "r2r") + "/*", box, owner=rid)
            host.bus(rid).subscribe(key(TEAM, "nbrs", rid), box)
        try:
            await sync(a, b)
            pub2, pub3 = (a.session.declare_publisher(key(TEAM, "r2r", i)) for i in (2, 3))
            assert not pub2.matching_status.matching and not pub3.matching_status.matching
            net_a.publish(key(TEAM, "nbrs", 0), _nbrs(0, [2]))
            net_a.publish(key(TEAM, "nbrs", 1), _nbrs(1, []))
            await wait_until(lambda: host.senders == {2}, "session B subscribed to robot 2's key")
            await wait_until(lambda: pub2.matching_status.matching, "session A sees B's subscription to robot 2")
            assert not pub3.matching_status.matching        # robot 3 is in nobody's range: not carried
            for box in boxes.values():
                box.drain()
            for i in range(5):
                net_a.publish(key(TEAM, "r2r", 2), b"2:%d" % i)
                net_a.publish(key(TEAM, "r2r", 3), b"3:%d" % i)
            await wait_until(lambda: len(boxes[0]) == 5, "robot 0 hears robot 2's five messages")
            assert [p for _, p in boxes[0].drain()] == [b"2:%d" % i for i in range(5)]
            net_a.publish(key(TEAM, "nbrs", 1), _nbrs(1, []))        # a marker: all before it arrived
            await wait_until(lambda: len(boxes[1]) == 1, "the marker reaches robot 1")
            assert [k for k, _ in boxes[1].drain()] == [key(TEAM, "nbrs", 1)]
            assert host.filtered == 0 and b.counters.rejected == 0
            # robot 2 leaves the range: after the hold, the network stops carrying it
            net_a.publish(key(TEAM, "nbrs", 0), _nbrs(0, []))
            await wait_until(lambda: host.senders == set(), "session B undeclared robot 2's key")
            await wait_until(lambda: not pub2.matching_status.matching, "session A sees the undeclaration")
            pub2.undeclare()
            pub3.undeclare()
        finally:
            host.close()


def test_hosted_robots_are_actors_of_their_own() -> None:
    """Two robots on one host: each its own inbox and counters; a robot hears a robot of
    its own process (through the session) when the topology says so."""
    cfg = RobotConfig(team=TEAM, formations=(("pair", ((0.0, 0.0), (1.0, 0.0))),))

    async def main() -> None:
        loop = asyncio.get_running_loop()
        net = RecordingNet()
        host = Host(net, TEAM, [0, 1], loop=loop)
        robots = [Robot(i, cfg, host.bus(i)) for i in (0, 1)]
        assert robots[0].inbox is not robots[1].inbox and robots[0].filter_range
        tasks = [asyncio.create_task(r.run()) for r in robots]
        try:
            for i in (0, 1):
                net.publish(key(TEAM, "nbrs", i), _nbrs(i, [1 - i]))
            for _ in range(50):                       # a world: poses at 25 Hz for 2 s
                for i in (0, 1):
                    net.publish(key(TEAM, "pose", i), m.encode(m.Pose(i, loop.time(), float(i), 0.0, 0.0, [])))
                await asyncio.sleep(0.04)
        finally:
            for r in robots:
                r.stop()
            await asyncio.gather(*tasks)
        c0, c1 = robots[0].bus.counters, robots[1].bus.counters
        assert c0.sent > 0 and c1.sent > 0 and c0.delivered > 0 and c1.delivered > 0
        assert c0 is not c1 and c0.dropped == c1.dropped == 0 and host.filtered == 0
        assert c0.air.keys() == {0} and c1.air.keys() == {1}

    vtime.run(main())
