"""In-memory bus with a seeded network model on robot-to-robot traffic.

Everything runs on one event loop.  A robot-to-robot payload published on
``formation/<team>/r2r/<sender>`` is, for each subscribed robot, checked against the radio
range when it goes on the air (the ``in_range`` callable, given by the world from the true
poses — never the sender's claims), then lost with probability 1 - (1 - loss)^f for a
payload of f = ceil(bytes / frame_bytes) frames (``loss`` is the probability that one frame
is lost; for one frame the draw is against ``loss`` itself), delayed by
``delay + jitter * N(0, 1)`` (clipped at 0; reordering follows from the spread) and
duplicated with probability ``duplicate``: one draw of each per delivery (the second copy
goes to the inbox's ``put_copy`` where it has one: a team key's replay filter,
transport/auth.py, lets the model's copies through, so a key does not change a run).  Local links
(world <-> robot) are reliable and immediate.  One ``random.Random`` seeded by the run
drives every draw, so a run is reproducible byte for byte.

With ``capacity`` (bit/s) the radio is a shared channel (transport/channel.py): a robot's
message goes on the air when the medium around it is free, holds it for
8 * bytes / capacity seconds, and is delivered at the end of that airtime plus the delay;
what waits for the medium waits in the sender's queue of at most ``queue`` messages.
Without (capacity 0) a message goes on the air as it is published, for no time.

A broadcast should cost its neighbourhood, not the team: when ``in_range`` also has a
``receivers(sender)`` method — every robot in range of the sender now, in increasing
order, the same answer as asking ``in_range`` about each — only their subscriptions are
visited; the others are
counted as sent and dropped (out of range) without a call, and the draws of the network
model (made only for receivers in range, in subscription order) are the same as when
every receiver is asked.

Every delivery calls the inbox's ``put``, except one to an inbox that also has
``deliver(k, payload)`` (transport/bus.py, HandlingInbox): that is called instead, from a
timer of the bus's own at the top of the loop — after the delay, or at once for a local
link — never from inside a publish, so never inside another actor's code, and the
receiver may handle the message there and then rather than wake a task to do it.
"""

from __future__ import annotations

import asyncio
import random
from collections.abc import Callable, Collection, Iterable
from dataclasses import dataclass

from formation.transport.bus import Counters, Inbox, is_r2r, matches, robot_of
from formation.transport.channel import Channel


@dataclass(frozen=True)
class NetworkModel:
    delay: float = 0.0       # s, mean one-way delay
    jitter: float = 0.0      # s, std of the delay
    loss: float = 0.0        # probability one frame of a delivery is lost
    duplicate: float = 0.0   # probability a delivery happens twice
    frame_bytes: int = 1500  # bytes a frame carries: a payload of f frames survives with (1 - loss)^f
    capacity: float = 0.0    # bit/s of the channel shared within radio range; 0: unlimited
    queue: int = 32          # messages a sender's queue holds waiting for the channel (capacity > 0)

    def __post_init__(self) -> None:
        if not (isinstance(self.frame_bytes, int) and self.frame_bytes >= 1):
            raise ValueError(f"frame_bytes: expected a whole number of bytes >= 1, got {self.frame_bytes!r}")
        if not self.capacity >= 0 or self.capacity == float("inf"):
            raise ValueError(f"capacity: expected bit/s >= 0 (0: unlimited), got {self.capacity!r}")
        if not (isinstance(self.queue, int) and self.queue >= 0):
            raise ValueError(f"queue: expected a number of messages >= 0, got {self.queue!r}")

    @property
    def ideal(self) -> bool:
        return (self.delay == 0 and self.jitter == 0 and self.loss == 0 and self.duplicate == 0
                and self.capacity == 0)

    def frame_loss(self, size: int) -> float:
        """The probability that a payload of ``size`` bytes is lost: one of its frames is."""
        f = max(1, -(-size // self.frame_bytes))
        return self.loss if f == 1 else 1.0 - (1.0 - self.loss) ** f


class _Sub:
    __slots__ = ("pattern", "inbox", "owner", "bus", "exact", "deliver", "handles", "copy_put", "copy_deliver")

    def __init__(self, bus: MemoryBus, pattern: str, inbox: Inbox, owner: int | None) -> None:
        self.bus, self.pattern, self.inbox, self.owner = bus, pattern, inbox, owner
        self.exact = "*" not in pattern
        # a delivery from a timer of the bus's own comes never from inside a publish: an
        # inbox with ``deliver`` may then take the message at once
        handles = getattr(inbox, "deliver", None)
        self.handles = handles is not None
        self.deliver: Callable[[str, bytes], None] = handles or inbox.put
        # the network model's second copy of a delivery: to ``put_copy`` / ``deliver_copy``
        # where the inbox has them (transport/auth.py: a copy the model made is no replay)
        self.copy_put: Callable[[str, bytes], None] | None = getattr(inbox, "put_copy", None)
        self.copy_deliver: Callable[[str, bytes], None] | None = (
            getattr(inbox, "deliver_copy", None) if handles else self.copy_put)

    def close(self) -> None:
        self.bus._remove(self)


class _Route:
    """Who receives on one key: the subscriptions in order, and for a radio key the
    sender and the subscriptions by owner (to pick a neighbourhood out of the team)."""

    __slots__ = ("subs", "r2r", "sender", "owned", "unowned", "own_count", "sub_of")

    def __init__(self, k: str, subs: list[_Sub]) -> None:
        self.subs = subs
        self.r2r = is_r2r(k)
        self.sender = robot_of(k) if self.r2r else None
        self.owned: dict[int, list[tuple[int, _Sub]]] = {}
        self.unowned: list[tuple[int, _Sub]] = []
        for i, s in enumerate(subs):
            if s.owner is None:
                self.unowned.append((i, s))
            else:
                self.owned.setdefault(s.owner, []).append((i, s))
        self.own_count = len(self.owned.get(self.sender, ())) if self.sender is not None else 0
        # the usual case: one subscription per robot, in the order of the robots' ids — then
        # the receivers, in increasing order, are their subscriptions in subscription order
        order = [lst[0][0] for _, lst in sorted(self.owned.items())]
        simple = not self.unowned and all(len(lst) == 1 for lst in self.owned.values()) and order == sorted(order)
        self.sub_of = {j: lst[0][1] for j, lst in self.owned.items()} if simple else None


class MemoryBus:
    def __init__(self, network: NetworkModel | None = None, seed: int = 0,
                 in_range: Callable[[int, int], bool] | None = None) -> None:
        self.network = network or NetworkModel()
        self.rng = random.Random(seed)
        self.in_range = in_range
        self.counters = Counters()
        self._subs: list[_Sub] = []
        self._route_cache: dict[str, _Route] = {}
        self._closed = False
        self._link_due: dict[tuple[int | None, int], float] = {}   # (sender, subscription) -> last deadline
        net = self.network
        self.channel = (Channel(net.capacity, net.queue, self._on_air, self._near) if net.capacity > 0
                        else None)

    @property
    def in_range(self) -> Callable[[int, int], bool] | None:
        return self._in_range

    @in_range.setter
    def in_range(self, fn: Callable[[int, int], bool] | None) -> None:
        self._in_range = fn
        self._receivers: Callable[[int], list[int]] | None = getattr(fn, "receivers", None)

    def subscribe(self, pattern: str, inbox: Inbox, owner: int | None = None) -> _Sub:
        sub = _Sub(self, pattern, inbox, owner)
        self._subs.append(sub)
        self._route_cache.clear()
        return sub

    def _remove(self, sub: _Sub) -> None:
        if sub in self._subs:
            self._subs.remove(sub)
            self._route_cache.clear()
            if self.channel is not None and sub.owner is not None:
                self.channel.forget(sub.owner)      # a robot that leaves takes its queue with it

    def _route(self, k: str) -> _Route:
        route = self._route_cache.get(k)
        if route is None:
            subs = [s for s in self._subs if (s.pattern == k if s.exact else matches(s.pattern, k))]
            route = self._route_cache[k] = _Route(k, subs)
        return route

    def publish(self, k: str, payload: bytes) -> None:
        if self._closed:
            return
        route = self._route(k)
        subs: list[_Sub] = route.subs
        if not route.r2r:
            post = None
            for s in subs:
                if not s.handles:
                    s.inbox.put(k, payload)
                    continue
                if post is None:
                    loop = asyncio.get_running_loop()
                    now, post = loop.time(), getattr(loop, "post_at", loop.call_at)
                post(now, s.deliver, k, payload)      # now, from the bus's own timer
            return
        sender = route.sender
        if sender is not None and self.channel is not None:
            self.channel.offer(sender, k, payload)      # on the air when the medium is free
            return
        self._radiate(route, k, payload, 0.0)

    def _on_air(self, k: str, payload: bytes, air: float) -> None:
        """The channel put a message on the air for ``air`` seconds."""
        if not self._closed:
            self._radiate(self._route(k), k, payload, air)

    def _near(self, sender: int, candidates: Iterable[int]) -> Collection[int]:
        """The robots in range of the sender now, among ``candidates`` or more (for the
        channel's carrier sense)."""
        if self._receivers is not None:
            return self._receivers(sender)
        fn = self._in_range
        return list(candidates) if fn is None else [j for j in candidates if fn(j, sender)]

    def _radiate(self, route: _Route, k: str, payload: bytes, air: float) -> None:
        """One transmission on a radio key, on the air for ``air`` seconds from now: to each
        receiver in range now, the network model's draws, a delivery at the end of the
        airtime plus the delay."""
        subs: list[_Sub] = route.subs
        sender = route.sender
        net, rng, c = self.network, self.rng, self.counters
        if sender is not None:
            c.transmit(sender, len(payload))
        in_range = self._in_range if sender is not None else None
        if self._receivers is not None and sender is not None:
            heard = self._receivers(sender)
            n_subs = len(subs)
            sub_of = route.sub_of
            if sub_of is not None:
                subs = [s for j in heard if (s := sub_of.get(j)) is not None and j != sender]
            else:
                owned = route.owned
                picked = [*route.unowned, *[x for j in heard if j != sender for x in owned.get(j, ())]]
                picked.sort()                 # subscription order (ids are unique: no ties)
                subs = [s for _, s in picked]
            # the receivers left out are out of range: sent, and dropped there
            skipped = n_subs - route.own_count - len(subs)
            c.sent += skipped
            c.dropped += skipped
            in_range = None
        ideal = net.ideal
        loss, duplicate, delay, jitter = net.loss, net.duplicate, net.delay, net.jitter
        if loss:
            f = -(-len(payload) // net.frame_bytes)
            if f > 1:                           # one frame: ``loss`` itself (net.frame_loss)
                loss = 1.0 - (1.0 - loss) ** f
        dly = delay + air                       # delivered at the end of the airtime plus the delay
        sent = dropped = delivered = 0
        now = post = None
        try:
            for s in subs:
                owner = s.owner
                if owner == sender:
                    continue
                sent += 1
                if owner is not None and in_range is not None and not in_range(sender, owner):
                    dropped += 1
                    continue
                if ideal:
                    delivered += 1
                    s.inbox.put(k, payload)
                    continue
                if loss and rng.random() < loss:
                    dropped += 1
                    continue
                copies = 2 if (duplicate and rng.random() < duplicate) else 1
                for i in range(copies):
                    if jitter:
                        d = dly + jitter * rng.gauss(0.0, 1.0)
                        if d < air:             # the delay is clipped at 0
                            d = air
                    else:
                        d = dly
                    delivered += 1
                    if d <= 0.0:
                        ((i and s.copy_put) or s.inbox.put)(k, payload)
                        continue
                    if post is None:
                        loop = asyncio.get_running_loop()
                        now = loop.time()
                        post = getattr(loop, "post_at", loop.call_at)     # transport/vtime.py: no handle
                    due = now + d
                    if not jitter:
                        # a constant delay keeps each link FIFO: equal deadlines would fire in
                        # heap order, so nudge each one just past the link's previous one
                        link = (sender, id(s))
                        last = self._link_due.get(link)
                        if last is not None and due <= last:
                            due = last + 1e-9
                        self._link_due[link] = due
                    post(due, (i and s.copy_deliver) or s.deliver, k, payload)
        finally:
            c.sent += sent
            c.dropped += dropped
            c.delivered += delivered

    def backlog(self, sender: int) -> int:
        """Messages of robot ``sender`` waiting for a shared channel (0: none, or no channel)."""
        return self.channel.backlog(sender) if self.channel is not None else 0

    def channel_summary(self) -> dict[str, float]:
        """summary.json's ``channel`` (docs/design.md, "Running"): the channel's capacity and
        queue, and what waiting for it did (all 0 for an unlimited channel)."""
        net = self.network
        if self.channel is not None:
            figures = self.channel.summary()
        else:
            figures = {"transmissions": sum(a[1] for a in self.counters.air.values()), "deferred": 0,
                       "queue_dropped": 0, "wait_mean": 0.0, "wait_max": 0.0, "queue_max": 0}
        return {"capacity": net.capacity, "queue": net.queue, "frame_bytes": net.frame_bytes, **figures}

    async def close(self) -> None:
        self._closed = True
        if self.channel is not None:
            self.channel.close()
        self._subs.clear()
        self._route_cache.clear()
