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


async def test_airtime_while_agreeing_is_counted_apart() -> None:
    """summary.json's ``radio.agreeing`` / ``radio.moving``: what a robot transmits while it
    agrees, over the time it agreed; the rest over the rest of the robots' time."""
    from formation.transport.bus import radio_summary

    bus = MemoryBus()
    box = Inbox()
    bus.subscribe(R2R, box, owner=1)
    c = bus.counters
    c.agreeing(0, 0.0, True)
    bus.publish(r2r(0), b"a" * 300)          # robot 0 agreeing
    c.agreeing(0, 1.0, False)
    bus.publish(r2r(0), b"m" * 100)          # ... then moving
    c.agreeing(1, 0.5, True)
    bus.publish(r2r(1), b"b" * 60)           # robot 1 still agreeing when the run ends
    c.agreeing_until(2.0)
    assert c.agree == {0: [300, 1, 1.0, None], 1: [60, 1, 1.5, None]}
    radio = radio_summary(c.air, c.air_max, robots=2, sim_time=2.0, agree=c.agree)
    # 2.5 of the 4 robot-seconds agreeing, 360 bytes in 2 messages; 100 bytes in the other 1.5
    assert radio["agreeing"] == {"share": 0.625, "bytes_per_robot_s": 144.0, "messages_per_robot_s": 0.8}
    assert radio["moving"] == {"share": 0.375, "bytes_per_robot_s": 66.7, "messages_per_robot_s": 0.67}
    assert radio["bytes_per_robot_s"] == 115.0       # (300 + 100 + 60) / (2 robots x 2 s)


# -- loss per frame --

def test_a_frame_count_is_the_payload_over_the_frame_size_rounded_up() -> None:
    net = NetworkModel(loss=0.1, frame_bytes=100)
    assert net.frame_loss(1) == net.frame_loss(100) == 0.1      # one frame: ``loss`` itself
    assert net.frame_loss(0) == 0.1                              # an empty payload is a frame too
    assert net.frame_loss(101) == pytest.approx(1 - 0.9 ** 2)
    assert net.frame_loss(1000) == pytest.approx(1 - 0.9 ** 10)
    assert NetworkModel(loss=0.1).frame_loss(1500) == 0.1 and NetworkModel(loss=0.1).frame_loss(1501) > 0.1


def test_a_one_frame_message_is_drawn_against_loss_itself() -> None:
    """One draw per delivery, compared with ``loss`` (not 1 - (1 - loss)): the seeded
    generator's draws and the fates they give are those of a plain per-message loss."""
    import random

    got, _ = fates(3, NetworkModel(loss=0.3), n=2000)
    rng = random.Random(3)
    assert got == [i for i in range(2000) if not rng.random() < 0.3]


@pytest.mark.parametrize("size, frames", [(50, 1), (400, 4), (1000, 10)])
def test_a_big_message_is_lost_more_often_than_a_small_one(size: int, frames: int) -> None:
    """At 10 % frame loss and 100-byte frames, a message of f frames is lost with
    1 - 0.9^f: 10 %, 34 %, 65 %, each within four standard deviations over 4000 draws."""
    n, p = 4000, 0.1
    bus = MemoryBus(NetworkModel(loss=p, frame_bytes=100), seed=17)
    inbox = Inbox()
    bus.subscribe(R2R, inbox, owner=1)
    for i in range(n):
        bus.publish(r2r(0), i.to_bytes(4, "big") + bytes(size - 4))
    lost = 1 - (1 - p) ** frames
    tolerance = 4 * (lost * (1 - lost) / n) ** 0.5
    assert bus.counters.dropped / n == pytest.approx(lost, abs=tolerance)
    assert bus.counters.delivered == len(inbox) == n - bus.counters.dropped


# -- a channel of finite capacity --

class Radio:
    """Who hears whom, as a plain ``in_range`` callable or, with ``receivers``, as the
    world's radio model (world/radio.py) answers the bus."""

    def __init__(self, n: int, links: set[tuple[int, int]]) -> None:
        self.n = n
        self.links = links | {(b, a) for a, b in links}

    def __call__(self, a: int, b: int) -> bool:
        return (a, b) in self.links

    def with_receivers(self) -> RadioWithReceivers:
        return RadioWithReceivers(self.n, self.links)


class RadioWithReceivers(Radio):
    def receivers(self, a: int) -> list[int]:
        return [b for b in range(self.n) if (a, b) in self.links]


def radio(kind: str, n: int, links: set[tuple[int, int]]) -> Radio:
    r = Radio(n, links)
    return r.with_receivers() if kind == "receivers" else r


def deliveries(net: NetworkModel, in_range, sends: list[tuple[float, int, bytes]], seed: int = 0,
               receivers: tuple[int, ...] = (2,), until: float = 60.0,
               close_at: dict[int, float] | None = None) -> tuple[list[tuple[float, int, int, bytes]], MemoryBus]:
    """Publish ``sends`` (time, sender, payload) on the virtual clock to robots subscribed as
    the senders and ``receivers`` (each robot's subscription closed at ``close_at[robot]``);
    every (time, receiver, sender, payload) delivered, in delivery order, and the bus."""
    got: list[tuple[float, int, int, bytes]] = []

    async def drain(box: HandlingInbox) -> None:
        async for _ in box:                 # a parked reader: the bus's deliveries are handled
            pass

    async def main() -> MemoryBus:
        loop = asyncio.get_running_loop()
        bus = MemoryBus(net, seed=seed, in_range=in_range)
        subs, readers = {}, []
        for rid in sorted({s for _, s, _ in sends} | set(receivers)):
            def take(k: str, p: bytes, rid: int = rid) -> None:
                got.append((round(loop.time(), 9), rid, robot_of(k), p))
            box = HandlingInbox(take)
            subs[rid] = bus.subscribe(R2R, box, owner=rid)
            readers.append(asyncio.create_task(drain(box)))
        for rid, t in (close_at or {}).items():
            loop.call_at(loop.time() + t, subs[rid].close)
        t0 = loop.time()
        for t, s, p in sorted(sends, key=lambda x: x[0]):
            await asyncio.sleep(max(0.0, t0 + t - loop.time()))
            bus.publish(r2r(s), p)
        await asyncio.sleep(until)
        for task in readers:
            task.cancel()
        return bus

    bus = vtime.run(main())
    return got, bus


KB = bytes(1000)                     # 1000 bytes: 1 s on the air at 8000 bit/s


@pytest.mark.parametrize("kind", ["in_range", "receivers"])
def test_two_senders_in_range_of_each_other_take_turns(kind: str) -> None:
    """0 and 1 hear each other: 1's message waits for 0's to leave the air, and each
    arrives at the end of its airtime plus the delay."""
    net = NetworkModel(capacity=8000.0, delay=0.1)
    got, bus = deliveries(net, radio(kind, 3, {(0, 1), (0, 2), (1, 2)}), [(0.0, 0, KB), (0.0, 1, KB)])
    at_2 = [(t, s) for t, r, s, _ in got if r == 2]
    assert at_2 == [(pytest.approx(1.1), 0), (pytest.approx(2.1), 1)]
    ch = bus.channel_summary()
    assert (ch["transmissions"], ch["deferred"], ch["queue_dropped"]) == (2, 1, 0)
    assert ch["wait_max"] == pytest.approx(1.0) and ch["wait_mean"] == pytest.approx(0.5)


@pytest.mark.parametrize("kind", ["in_range", "receivers"])
def test_two_senders_out_of_range_of_each_other_do_not_wait(kind: str) -> None:
    """0 and 1 do not hear each other (both reach 2): both on the air at once."""
    net = NetworkModel(capacity=8000.0)
    got, bus = deliveries(net, radio(kind, 3, {(0, 2), (1, 2)}), [(0.0, 0, KB), (0.0, 1, KB)])
    assert sorted((t, s) for t, r, s, _ in got) == [(pytest.approx(1.0), 0), (pytest.approx(1.0), 1)]
    assert bus.channel_summary()["deferred"] == 0


def test_a_sender_waits_for_a_transmission_it_hears_that_began_while_it_waited() -> None:
    """A chain 0 - 1 - 2: 1 hears both, 0 and 2 do not hear each other.  0 and 2 transmit at
    once; 1, with a message from t = 0.5, waits for both to end."""
    net = NetworkModel(capacity=8000.0)
    got, _ = deliveries(net, radio("receivers", 3, {(0, 1), (1, 2)}),
                        [(0.0, 0, KB), (0.0, 2, bytes(1500)), (0.5, 1, KB)], receivers=(0, 1, 2))
    from_1 = sorted(t for t, r, s, _ in got if s == 1)
    assert from_1 == [pytest.approx(2.5), pytest.approx(2.5)]      # on the air 1.5 -> 2.5, heard by 0 and 2


def test_one_sender_s_messages_go_out_one_after_another_in_order() -> None:
    net = NetworkModel(capacity=8000.0)
    got, _ = deliveries(net, None, [(0.0, 0, bytes([i]) * 500) for i in range(4)], receivers=(1,))
    assert [(t, p[0]) for t, _, _, p in got] == [(pytest.approx(0.5 * (i + 1)), i) for i in range(4)]


def test_a_full_queue_drops_and_counts() -> None:
    """Queue of 2: the first of five goes on the air, two wait, two are dropped."""
    net = NetworkModel(capacity=8000.0, queue=2)
    got, bus = deliveries(net, None, [(0.0, 0, bytes([i]) * 1000) for i in range(5)], receivers=(1,))
    assert [(t, p[0]) for t, _, _, p in got] == [(pytest.approx(1.0), 0), (pytest.approx(2.0), 1),
                                                 (pytest.approx(3.0), 2)]
    ch = bus.channel_summary()
    assert ch == {"capacity": 8000.0, "queue": 2, "frame_bytes": 1500, "transmissions": 3, "deferred": 2,
                  "queue_dropped": 2, "wait_mean": pytest.approx(1.0), "wait_max": pytest.approx(2.0),
                  "queue_max": 2}
    assert bus.counters.air == {0: [3000, 3]}          # what was dropped never went on the air


def test_a_queue_of_none_drops_what_finds_the_medium_busy() -> None:
    net = NetworkModel(capacity=8000.0, queue=0)
    got, bus = deliveries(net, None, [(0.0, 0, KB), (0.5, 0, KB), (1.0, 0, KB)], receivers=(1,))
    assert [t for t, *_ in got] == [pytest.approx(1.0), pytest.approx(2.0)]
    assert bus.channel_summary()["queue_dropped"] == 1


def test_a_robot_that_leaves_the_bus_takes_its_queue_with_it() -> None:
    net = NetworkModel(capacity=8000.0)
    got, _ = deliveries(net, None, [(0.0, 0, KB)] * 3, receivers=(1,), close_at={0: 0.5})
    assert [t for t, *_ in got] == [pytest.approx(1.0)]


def test_capacity_zero_keeps_the_timing_of_an_unlimited_channel() -> None:
    """No channel: a message is on the air for no time — delivered at once without delay,
    after the delay with one — and the summary's channel figures are zeros."""
    net = NetworkModel(capacity=0.0, delay=0.25)
    got, bus = deliveries(net, None, [(0.0, 0, KB), (0.0, 0, KB), (0.1, 1, KB)])
    assert bus.channel is None
    assert [(t, s) for t, r, s, _ in got if r == 2] == [(pytest.approx(0.25), 0), (pytest.approx(0.25), 0),
                                                        (pytest.approx(0.35), 1)]
    assert bus.channel_summary() == {"capacity": 0.0, "queue": 32, "frame_bytes": 1500, "transmissions": 3,
                                     "deferred": 0, "queue_dropped": 0, "wait_mean": 0.0, "wait_max": 0.0,
                                     "queue_max": 0}
    box = Inbox()
    plain = MemoryBus(NetworkModel(capacity=0.0))
    plain.subscribe(R2R, box, owner=1)
    plain.publish(r2r(0), b"now")
    assert payloads(box) == [b"now"]                   # no delay, no capacity: in the inbox at once


def test_a_channel_with_loss_jitter_and_duplicates_is_deterministic_per_seed() -> None:
    net = NetworkModel(capacity=20_000.0, queue=4, delay=0.02, jitter=0.01, loss=0.2, duplicate=0.1,
                       frame_bytes=200)
    links = {(a, b) for a in range(5) for b in range(5) if a != b and abs(a - b) <= 2}
    sends = [(0.013 * i, i % 5, bytes([i % 256]) * (50 + 37 * i % 400)) for i in range(300)]

    def once(seed: int):
        got, bus = deliveries(net, radio("receivers", 5, links), sends, seed=seed, receivers=tuple(range(5)))
        return got, bus.channel_summary(), bus.counters.as_dict()

    first = once(5)
    assert first == once(5)
    assert first[0] != once(6)[0]
    ch = first[1]
    assert ch["deferred"] > 0 and ch["queue_dropped"] > 0 and ch["transmissions"] + ch["queue_dropped"] == 300


@pytest.mark.parametrize("field, value", [("frame_bytes", 0), ("frame_bytes", 1.5), ("capacity", -1.0),
                                          ("capacity", float("nan")), ("queue", -1)])
def test_a_network_model_refuses_nonsense(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        NetworkModel(**{field: value})


def test_a_run_on_a_narrow_channel_is_reproducible_and_reports_its_channel(tmp_path) -> None:
    """The paper's six robots on a 32 kbit/s channel: messages wait for the medium, the
    summary says so, and a seed still gives the same trace byte for byte."""
    import json
    import tomllib

    from formation.scenarios.load import from_dict
    from formation.scenarios.shipped import shipped
    from formation.tools.launch.run import run

    data = tomllib.loads(shipped()["paper_switching"].read_text())
    data["duration"] = 20.0
    data["network"].update(capacity=32_000.0, queue=4, loss=0.1, frame_bytes=64)
    traces = []
    for i in range(2):
        run(from_dict(data, "narrow"), seed=1, out=tmp_path / f"r{i}")
        traces.append((tmp_path / f"r{i}" / "trace.jsonl").read_bytes())
    assert traces[0] == traces[1]
    ch = json.loads((tmp_path / "r0" / "summary.json").read_text())["channel"]
    assert ch["capacity"] == 32_000.0 and ch["queue"] == 4 and ch["frame_bytes"] == 64
    assert ch["deferred"] > 0 and ch["wait_max"] > 0 and ch["queue_max"] <= 4


def test_without_a_radio_model_everyone_hears_everyone_and_takes_turns() -> None:
    """No ``in_range`` at all: one medium for the team, the robot ready first goes first."""
    net = NetworkModel(capacity=8000.0)
    got, bus = deliveries(net, None, [(0.0, 0, KB), (0.0, 1, KB), (0.2, 3, KB)], receivers=(2,))
    assert [(t, s) for t, r, s, _ in got if r == 2] == [(pytest.approx(1.0), 0), (pytest.approx(2.0), 1),
                                                        (pytest.approx(3.0), 3)]
    assert bus.channel_summary()["wait_max"] == pytest.approx(1.8)


def test_a_robot_between_two_busy_ones_gets_its_turn() -> None:
    """A chain 0 - 1 - 2 with 0 and 2 sending back to back (they do not hear each other):
    1, ready since t = 0.5, goes as soon as both are off the air, before their next."""
    net = NetworkModel(capacity=8000.0)
    sends = [(0.0, 0, KB)] * 5 + [(0.0, 2, KB)] * 5 + [(0.5, 1, KB)]
    got, bus = deliveries(net, radio("receivers", 3, {(0, 1), (1, 2)}), sends, receivers=(0, 1, 2))
    assert sorted(t for t, r, s, _ in got if s == 1) == [pytest.approx(2.0)] * 2
    assert [t for t, r, s, _ in got if s == 0] == [pytest.approx(t) for t in (1.0, 3.0, 4.0, 5.0, 6.0)]
    assert bus.channel_summary()["transmissions"] == 11
