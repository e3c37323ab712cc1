"""The in-memory bus and its network model (transport/memory.py), the Inbox and key
matching (transport/bus.py)."""

from __future__ import annotations

import asyncio

import pytest

from formation.transport import vtime
from formation.transport.bus import HandlingInbox, Inbox, is_r2r, key, matches, robot_of
from formation.transport.memory import MemoryBus, NetworkModel

TEAM = "team"
R2R = key(TEAM, "r2r") + "/*"


def r2r(sender: int) -> str:
    return key(TEAM, "r2r", sender)


def payloads(inbox: Inbox) -> list[bytes]:
    return [p for _, p in inbox.drain()]


@pytest.mark.parametrize("pattern, k, expected", [
    ("formation/team/r2r/*", "formation/team/r2r/3", True),
    ("formation/team/r2r/*", "formation/team/r2r", False),
    ("formation/team/r2r/*", "formation/team/r2r/3/x", False),
    ("formation/team/r2r/*", "formation/other/r2r/3", False),
    ("formation/*/pose/2", "formation/blue/pose/2", True),
    ("formation/*/pose/2", "formation/blue/pose/3", False),
    ("formation/**", "formation", True),
    ("formation/**", "formation/team/r2r/3", True),
    ("formation/**", "other/team", False),
    ("**/r2r/*", "formation/team/r2r/1", True),
    ("**/r2r/*", "formation/team/cmd/1", False),
    ("formation/**/3", "formation/team/r2r/3", True),
    ("formation/**/3", "formation/team/r2r/4", False),
    ("**", "formation/team/control", True),
    ("formation/team/control", "formation/team/control", True),
    ("formation/team/control", "formation/team/controls", False),
])
def test_matches(pattern: str, k: str, expected: bool) -> None:
    assert matches(pattern, k) is expected


def test_key_helpers() -> None:
    assert key(TEAM, "r2r", 4) == "formation/team/r2r/4"
    assert key(TEAM, "control") == "formation/team/control"
    assert robot_of("formation/team/r2r/12") == 12
    assert robot_of("formation/team/control") is None
    assert is_r2r("formation/team/r2r/1")
    assert not is_r2r("formation/team/cmd/1")


async def test_fan_out_to_every_matching_inbox() -> None:
    bus = MemoryBus()
    a, b, world, other = Inbox(), Inbox(), Inbox(), Inbox()
    bus.subscribe(R2R, a, owner=1)
    bus.subscribe(R2R, b, owner=2)
    bus.subscribe("formation/team/**", world)
    bus.subscribe(key(TEAM, "pose", 1), other, owner=1)
    bus.publish(r2r(0), b"hello")
    assert payloads(a) == payloads(b) == payloads(world) == [b"hello"]
    assert len(other) == 0
    assert bus.counters.sent == bus.counters.delivered == 3
    bus.publish(key(TEAM, "pose", 1), b"p")       # local link: exact key
    assert payloads(other) == [b"p"] and payloads(world) == [b"p"]
    await bus.close()


async def test_robot_does_not_hear_its_own_broadcast() -> None:
    bus = MemoryBus()
    me, you = Inbox(), Inbox()
    bus.subscribe(R2R, me, owner=0)
    bus.subscribe(R2R, you, owner=1)
    bus.publish(r2r(0), b"x")
    assert len(me) == 0 and payloads(you) == [b"x"]
    assert bus.counters.sent == 1           # only the intended delivery is counted
    await bus.close()


async def test_per_sender_order_without_faults() -> None:
    bus = MemoryBus()
    inbox = Inbox()
    bus.subscribe(R2R, inbox, owner=9)
    for n in range(50):
        for s in (1, 2, 3):
            bus.publish(r2r(s), f"{s}:{n}".encode())
    got = [p.decode().split(":") for p in payloads(inbox)]
    for s in "123":
        assert [int(n) for who, n in got if who == s] == list(range(50))


async def test_out_of_range_deliveries_are_dropped_and_counted() -> None:
    near = {(0, 1), (1, 0)}
    bus = MemoryBus(in_range=lambda a, b: (a, b) in near)
    one, two = Inbox(), Inbox()
    bus.subscribe(R2R, one, owner=1)
    bus.subscribe(R2R, two, owner=2)
    bus.publish(r2r(0), b"m")
    assert payloads(one) == [b"m"] and len(two) == 0
    c = bus.counters
    assert (c.sent, c.delivered, c.dropped) == (2, 1, 1)


async def test_local_links_are_reliable_whatever_the_network() -> None:
    bus = MemoryBus(NetworkModel(loss=0.9, delay=5.0), seed=0, in_range=lambda a, b: False)
    world = Inbox()
    bus.subscribe(key(TEAM, "cmd") + "/*", world)
    for n in range(100):
        bus.publish(key(TEAM, "cmd", 3), bytes([n]))
    assert payloads(world) == [bytes([n]) for n in range(100)]
    assert bus.counters.sent == bus.counters.dropped == 0     # counters are for r2r traffic


def fates(seed: int, net: NetworkModel, n: int = 4000) -> tuple[list[int], MemoryBus]:
    """Which of n broadcasts from robot 0 reached robot 1 (immediate deliveries only)."""
    bus = MemoryBus(net, seed=seed)
    inbox = Inbox()
    bus.subscribe(R2R, inbox, owner=1)
    for i in range(n):
        bus.publish(r2r(0), i.to_bytes(2, "big"))
    return [int.from_bytes(p, "big") for p in payloads(inbox)], bus


def test_loss_rate_is_roughly_the_configured_probability() -> None:
    got, bus = fates(3, NetworkModel(loss=0.3))
    assert bus.counters.sent == 4000
    assert bus.counters.dropped + bus.counters.delivered == 4000
    assert bus.counters.dropped / 4000 == pytest.approx(0.3, abs=0.03)
    assert len(got) == bus.counters.delivered
    assert got == sorted(got)


def test_same_seed_same_decisions() -> None:
    net = NetworkModel(loss=0.3, duplicate=0.2)
    a, _ = fates(11, net)
    b, _ = fates(11, net)
    c, _ = fates(12, net)
    assert a == b
    assert a != c


def test_duplicates_are_delivered_twice() -> None:
    got, bus = fates(5, NetworkModel(duplicate=0.25))
    assert bus.counters.dropped == 0
    assert set(got) == set(range(4000))
    twice = len(got) - 4000
    assert twice / 4000 == pytest.approx(0.25, abs=0.03)
    assert bus.counters.delivered == len(got)


def test_delay_delivers_later_on_the_loop_clock() -> None:
    async def main() -> tuple[int, float, bytes]:
        loop = asyncio.get_running_loop()
        bus = MemoryBus(NetworkModel(delay=0.25), seed=0)
        inbox = Inbox()
        bus.subscribe(R2R, inbox, owner=1)
        await asyncio.sleep(1.0)
        bus.publish(r2r(0), b"late")
        queued_at_once = len(inbox)
        item = await inbox.get()
        assert item is not None
        await bus.close()
        return queued_at_once, loop.time(), item[1]

    queued, t, payload = vtime.run(main())
    assert queued == 0
    assert t == pytest.approx(1.25, abs=1e-9)
    assert payload == b"late"


def test_jitter_reorders_but_loses_nothing() -> None:
    async def main() -> list[int]:
        bus = MemoryBus(NetworkModel(delay=0.05, jitter=0.03), seed=4)
        inbox = Inbox()
        bus.subscribe(R2R, inbox, owner=1)
        for i in range(200):
            bus.publish(r2r(0), i.to_bytes(2, "big"))
            await asyncio.sleep(0.005)
        await asyncio.sleep(1.0)
        return [int.from_bytes(p, "big") for p in payloads(inbox)]

    got = vtime.run(main())
    assert sorted(got) == list(range(200))
    assert got != list(range(200))


def test_delay_with_jitter_is_deterministic_per_seed() -> None:
    async def main(seed: int) -> list[tuple[float, int]]:
        loop = asyncio.get_running_loop()
        bus = MemoryBus(NetworkModel(delay=0.05, jitter=0.03, loss=0.2, duplicate=0.1), seed=seed)
        inbox = Inbox()
        bus.subscribe(R2R, inbox, owner=1)
        out: list[tuple[float, int]] = []

        async def consume() -> None:
            async for _, p in inbox:
                out.append((loop.time(), int.from_bytes(p, "big")))

        task = asyncio.create_task(consume())
        for i in range(100):
            bus.publish(r2r(0), i.to_bytes(2, "big"))
            await asyncio.sleep(0.01)
        await asyncio.sleep(1.0)
        inbox.close()
        await task
        return out

    first = vtime.run(main(8))
    assert first == vtime.run(main(8))
    assert first != vtime.run(main(9))


def test_constant_delay_keeps_per_sender_order() -> None:
    async def main() -> list[int]:
        bus = MemoryBus(NetworkModel(delay=0.05), seed=1)
        inbox = Inbox()
        bus.subscribe(R2R, inbox, owner=9)
        for i in range(40):                 # e.g. a State, then Negotiates, in one tick
            bus.publish(r2r(1), i.to_bytes(1, "big"))
        await asyncio.sleep(0.1)
        return [p[0] for p in payloads(inbox)]

    assert vtime.run(main()) == list(range(40))


async def test_closed_subscription_gets_nothing_more() -> None:
    bus = MemoryBus()
    a = Inbox()
    sub = bus.subscribe(R2R, a, owner=1)
    bus.publish(r2r(0), b"1")
    sub.close()
    sub.close()                             # closing twice is harmless
    bus.publish(r2r(0), b"2")
    assert payloads(a) == [b"1"]


async def test_closed_bus_publishes_nothing() -> None:
    bus = MemoryBus()
    a = Inbox()
    bus.subscribe(R2R, a, owner=1)
    await bus.close()
    bus.publish(r2r(0), b"x")
    assert len(a) == 0


# -- Inbox --

async def test_inbox_get_waits_for_a_put() -> None:
    inbox = Inbox()
    task = asyncio.create_task(inbox.get())
    await asyncio.sleep(0)
    assert not task.done()
    inbox.put("k", b"v")
    assert await task == ("k", b"v")


async def test_inbox_close_drains_then_ends_iteration() -> None:
    inbox = Inbox()
    for i in range(3):
        inbox.put("k", bytes([i]))
    inbox.close()
    inbox.put("k", b"after close")          # ignored
    assert inbox.closed
    assert [p async for _, p in inbox] == [b"\x00", b"\x01", b"\x02"]
    assert await inbox.get() is None


async def test_inbox_close_wakes_a_waiting_consumer() -> None:
    inbox = Inbox()
    task = asyncio.create_task(inbox.get())
    await asyncio.sleep(0)
    inbox.close()
    assert await task is None


def test_local_link_to_a_handling_inbox_is_handled_from_a_timer_in_order() -> None:
    """A local link (world <-> robot) to an inbox that can handle a message as it arrives
    (transport/bus.HandlingInbox): handled with the reader parked, in publication order —
    and never inside the publisher's code (publish returns first)."""
    handled: list[bytes] = []
    read: list[bytes] = []

    async def main() -> None:
        bus = MemoryBus(NetworkModel(delay=0.05, jitter=0.01, loss=0.5), seed=0)
        inbox = HandlingInbox(lambda k, p: handled.append(p))
        bus.subscribe(key(TEAM, "cmd") + "/*", inbox)

        async def reader() -> None:
            async for _, p in inbox:
                read.append(p)
        task = asyncio.create_task(reader())
        await asyncio.sleep(0)                   # the reader parks
        for n in range(20):
            bus.publish(key(TEAM, "cmd", 3), bytes([n]))
        assert handled == [] and read == []      # nothing ran inside publish
        t0 = asyncio.get_running_loop().time()
        await asyncio.sleep(0)
        await asyncio.sleep(0)
        assert asyncio.get_running_loop().time() == t0      # at once: no delay on a local link
        inbox.close()
        await task

    vtime.run(main())
    assert handled == [bytes([n]) for n in range(20)] and read == []


async def test_airtime_counts_one_transmission_per_broadcast() -> None:
    """summary.json's ``radio``: a broadcast is one transmission whoever hears it, and local
    links (world <-> robot) are no airtime."""
    from formation.transport.bus import radio_summary

    bus = MemoryBus(network=NetworkModel(loss=0.5), seed=3)
    inboxes = [Inbox() for _ in range(4)]
    for i, box in enumerate(inboxes):
        bus.subscribe(R2R, box, owner=i)
    bus.publish(r2r(0), b"x" * 100)
    bus.publish(r2r(0), b"y" * 40)
    bus.publish(r2r(2), b"z" * 10)
    bus.publish(key(TEAM, "pose", 1), b"p" * 500)
    assert bus.counters.air == {0: [140, 2], 2: [10, 1]}
    assert bus.counters.air_max == 100
    radio = radio_summary(bus.counters.air, bus.counters.air_max, robots=4, sim_time=2.0)
    assert radio == {"bytes_per_robot_s": 18.8, "bytes_per_robot_s_max": 70.0,
                     "messages_per_robot_s": 0.38, "max_message_bytes": 100}
