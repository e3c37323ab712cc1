"""The Bus contract (transport/bus.py), run against both transports.

One parametrised fixture gives two "sides" A and B: the in-memory bus shared by both
(no network faults), two ZenohBus instances in this process, each with its own
session (peer mode, multicast off, B connecting to A on loopback), or two robots' buses
with their poses and commands on ROS 2 over the in-memory bus (transport/ros2_robot.py).  Every wait below is
a failure bound only (a test that passes never waits for it); nothing asserts on timing.

Zenoh propagates subscriptions asynchronously, so before publishing a test first
``sync``s: the receiving side declares a probe subscription after the ones under test
and the publishing side repeats a probe until it arrives — declarations travel in order
on the one link, so by then the publisher knows every subscription under test.
Negative checks ("X is not delivered") publish X *before* a payload the same
subscription does receive, and look once that one has arrived: one subscriber's
deliveries are FIFO, so a wrongly delivered X would already be there.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
from collections.abc import AsyncIterator
from dataclasses import dataclass

import pytest
from livebus import BOUND, sync, wait_until, zenoh_pair

from formation.scenarios.schema import Ros2
from formation.transport.bus import Bus, Inbox
from formation.transport.memory import MemoryBus
from formation.transport.ros2 import Frames, LocalWire, Node
from formation.transport.ros2_robot import RobotBus, adapt

R2R = "formation/t/r2r/*"

@dataclass
class Pair:
    kind: str          # "memory" | "zenoh"
    a: Bus
    b: Bus




async def wait_len(inbox: Inbox, n: int, what: str = "") -> None:
    await wait_until(lambda: len(inbox) >= n, f"{n} items in inbox {what} (have {len(inbox)})")


def payloads(inbox: Inbox) -> list[bytes]:
    return [p for _, p in inbox.drain()]


def _on_ros2(bus: MemoryBus, rid: int) -> RobotBus:
    """Robot ``rid``'s bus with its pose and commands on ROS 2 (transport/ros2_robot.py):
    everything else is its inner bus's, and keeps the contract."""
    cfg = Ros2()
    wire = LocalWire()
    _, buses = adapt(Node(wire, cfg, "/", "contract"), cfg, "t", 4, Frames("world", [[0, 0, 0]] * 4), 0.0,
                     {rid: bus}, 0.2, 3.0)
    return buses[rid]


@pytest.fixture(params=["memory", "zenoh", "ros2"])
async def pair(request: pytest.FixtureRequest) -> AsyncIterator[Pair]:
    async with contextlib.AsyncExitStack() as stack:
        if request.param in ("memory", "ros2"):
            bus = MemoryBus()
            stack.push_async_callback(bus.close)
            if request.param == "ros2":
                yield Pair("ros2", _on_ros2(bus, 0), _on_ros2(bus, 1))
            else:
                yield Pair("memory", bus, bus)
            return
        a, b = await stack.enter_async_context(zenoh_pair())
        yield Pair("zenoh", a, b)


# --------------------------------------------------------------------------- tests


async def test_order_per_sender(pair: Pair) -> None:
    rx = Inbox()
    pair.b.subscribe(R2R, rx, owner=2)
    await sync(pair.a, pair.b)
    sent = [b"%d" % i for i in range(200)]
    for p in sent:
        pair.a.publish("formation/t/r2r/1", p)
    await wait_len(rx, len(sent))
    items = rx.drain()
    assert [p for _, p in items] == sent
    assert {k for k, _ in items} == {"formation/t/r2r/1"}


async def test_fan_out_to_every_subscribed_inbox(pair: Pair) -> None:
    b1, b2, local = Inbox(), Inbox(), Inbox()
    pair.b.subscribe(R2R, b1, owner=2)
    pair.b.subscribe(R2R, b2, owner=3)
    pair.a.subscribe(R2R, local)                    # on the publishing side itself
    await sync(pair.a, pair.b)
    sent = [b"fan-%d" % i for i in range(100)]
    for p in sent:
        pair.a.publish("formation/t/r2r/1", p)
    for name, inbox in (("b1", b1), ("b2", b2), ("local", local)):
        await wait_len(inbox, len(sent), name)
    assert payloads(b1) == sent
    assert payloads(b2) == sent
    assert payloads(local) == sent


async def test_pattern_subscriptions(pair: Pair) -> None:
    pose, everything = Inbox(), Inbox()
    pair.b.subscribe("formation/t/pose/*", pose)
    pair.b.subscribe("formation/t/**", everything)
    await sync(pair.a, pair.b)
    # non-matching keys first, so the last (matching) one proves they were not delivered
    order = ["formation/other/pose/0", "formation/t/cmd/0", "formation/t/pose/7/x",
             "formation/t/control", "formation/t/pose/0", "formation/t/r2r/3", "formation/t/pose/7"]
    for k in order:
        pair.a.publish(k, k.encode())
    await wait_len(pose, 2, "pose/*")
    await wait_len(everything, 6, "t/**")
    got_pose = pose.drain()
    assert sorted(got_pose) == [("formation/t/pose/0", b"formation/t/pose/0"),
                                ("formation/t/pose/7", b"formation/t/pose/7")]
    got_all = everything.drain()
    assert sorted(k for k, _ in got_all) == sorted(k for k in order if k.startswith("formation/t/"))
    assert all(p == k.encode() for k, p in got_all)


async def test_robot_does_not_hear_its_own_broadcast(pair: Pair) -> None:
    me_a, me_b, other = Inbox(), Inbox(), Inbox()
    pair.a.subscribe(R2R, me_a, owner=1)            # robot 1 on its own side
    pair.b.subscribe(R2R, me_b, owner=1)            # and a subscription owned by 1 elsewhere
    pair.b.subscribe(R2R, other, owner=2)
    await sync(pair.a, pair.b)
    pair.a.publish("formation/t/r2r/1", b"mine")
    pair.a.publish("formation/t/r2r/3", b"yours")   # robot 1 does hear others
    await wait_len(other, 2, "robot 2")
    await wait_len(me_a, 1, "robot 1 (A)")
    await wait_len(me_b, 1, "robot 1 (B)")
    assert payloads(other) == [b"mine", b"yours"]
    assert me_a.drain() == [("formation/t/r2r/3", b"yours")]
    assert me_b.drain() == [("formation/t/r2r/3", b"yours")]


async def test_closing_a_subscription_stops_delivery(pair: Pair) -> None:
    closed, witness = Inbox(), Inbox()
    sub = pair.b.subscribe(R2R, closed, owner=2)
    pair.b.subscribe(R2R, witness, owner=3)
    await sync(pair.a, pair.b)
    for i in range(10):
        pair.a.publish("formation/t/r2r/1", b"before-%d" % i)
    await wait_len(closed, 10, "before close")
    await wait_len(witness, 10, "witness before close")
    sub.close()
    sub.close()                                     # closing twice is harmless
    for i in range(10):
        pair.a.publish("formation/t/r2r/1", b"after-%d" % i)
    await wait_len(witness, 20, "witness after close")
    await asyncio.sleep(0.05)                       # grace for any straggler (none expected)
    assert payloads(closed) == [b"before-%d" % i for i in range(10)]
    assert payloads(witness)[10:] == [b"after-%d" % i for i in range(10)]


async def test_close_is_idempotent_and_later_publishes_are_ignored(pair: Pair) -> None:
    rx = Inbox()
    pair.a.subscribe("formation/t/cmd/*", rx)
    await sync(pair.b, pair.a)
    pair.b.publish("formation/t/cmd/2", b"before")
    await wait_len(rx, 1, "before close")
    assert payloads(rx) == [b"before"]
    await pair.b.close()
    await pair.b.close()                            # idempotent
    pair.b.publish("formation/t/cmd/2", b"after")   # ignored, no error
    pair.b.publish("formation/t/r2r/2", b"after")
    await asyncio.sleep(0.1)                        # grace for any straggler (none expected)
    assert len(rx) == 0


async def test_inbox_iteration_ends_after_close(pair: Pair) -> None:
    rx = Inbox()
    pair.b.subscribe(R2R, rx, owner=2)
    await sync(pair.a, pair.b)
    seen: list[bytes] = []

    async def consume() -> None:
        async for _, p in rx:
            seen.append(p)

    task = asyncio.create_task(consume())
    try:
        for i in range(3):
            pair.a.publish("formation/t/r2r/1", b"%d" % i)
        await wait_until(lambda: len(seen) == 3, "the consumer got 3 items")
        assert not task.done()                      # waiting for more while open
        rx.close()
        await asyncio.wait_for(task, BOUND)         # the iteration ends
    finally:
        task.cancel()
    assert seen == [b"0", b"1", b"2"]
    assert rx.closed
    rx.put("formation/t/r2r/1", b"late")            # a closed inbox takes nothing
    assert len(rx) == 0
    assert await rx.get() is None


@pytest.mark.parametrize("pair", ["zenoh"], indirect=True)
async def test_zenoh_payload_bytes_arrive_unchanged(pair: Pair) -> None:
    rng = random.Random(20240601)
    sizes = [0, 1, 2, 15, 16, 17, 255, 256, 1000, 1023, 1024, 4096, 8191, 8192, 16384,
             32768, 65535, 65536] + [rng.randrange(0, 65537) for _ in range(10)]
    blobs = [rng.randbytes(n) for n in sizes]
    rx = Inbox()
    pair.b.subscribe(R2R, rx, owner=2)
    await sync(pair.a, pair.b)
    for i, blob in enumerate(blobs):                # one at a time: no burst to congest
        pair.a.publish("formation/t/r2r/1", blob)
        await wait_len(rx, 1, f"blob {i} ({len(blob)} B)")
        ((k, got),) = rx.drain()
        assert k == "formation/t/r2r/1"
        assert type(got) is bytes
        assert got == blob, f"blob {i} ({len(blob)} B) altered"
