"""A radio channel of finite capacity, shared within radio range, for the in-memory bus.

The medium is shared the way CSMA shares it, with ideal carrier sense and no collisions:
a transmission of b bytes holds the channel for 8 b / capacity seconds; a robot that has
something to send waits until the medium around it is free — its own previous
transmission over, and every transmission of a robot in radio range of it (as the radio
model answers now, partitions included) over — and then transmits.  What waits, waits in
the sender's queue, first in first out, at most ``queue`` messages (the one on the air
is not in it); a message that finds the queue full is dropped and counted.  Two robots
out of range of each other transmit at the same time (spatial reuse); two that hear each
other take turns.  A robot woken when the medium frees finds it busy again if another
robot in its range took it first (timers due at one instant fire in the order they were
set: the one that began to wait first goes first) and waits again.

All of it on the event loop's clock (transport/vtime.py in a run), with no random draw:
the bus's seeded network model (loss, delay, duplicates) is drawn when a message goes on
the air, so the same seed gives the same run byte for byte.  Where the radio range
comes from, what a transmission delivers and to whom is the bus's (transport/memory.py):
this module only decides *when* each message goes on the air.
"""

from __future__ import annotations

import asyncio
import collections
from collections.abc import Callable, Collection

EPS = 1e-9      # s: the virtual clock's resolution (transport/vtime.py): an end this close is over


class Channel:
    """``offer(sender, key, payload)`` a message; ``transmit(key, payload, airtime)`` is
    called when it goes on the air.  ``near(sender, others)``: which of the robots
    ``others`` (on the air now) the sender hears — a collection to test membership in."""

    __slots__ = ("capacity", "limit", "_transmit", "_near", "_busy", "_on_air", "_queues", "_waiting",
                 "transmissions", "deferred", "queue_dropped", "wait_sum", "wait_max", "queue_max")

    def __init__(self, capacity: float, queue: int, transmit: Callable[[str, bytes, float], None],
                 near: Callable[[int, list[int]], Collection[int]]) -> None:
        if not capacity > 0:
            raise ValueError(f"channel capacity: expected bit/s > 0, got {capacity}")
        if queue < 0:
            raise ValueError(f"channel queue: expected a number of messages >= 0, got {queue}")
        self.capacity = float(capacity)
        self.limit = int(queue)
        self._transmit = transmit
        self._near = near
        self._busy: dict[int, float] = {}          # robot -> end of its latest transmission
        self._on_air: dict[int, float] = {}        # robot -> end of its transmission still on the air
        self._queues: dict[int, collections.deque[tuple[str, bytes, float]]] = {}
        self._waiting: set[int] = set()            # robots with a wake-up pending
        self.transmissions = 0                     # messages put on the air
        self.deferred = 0                          # of them, those that had to wait
        self.queue_dropped = 0                     # messages dropped at a full queue
        self.wait_sum = 0.0                        # s, over the transmissions
        self.wait_max = 0.0
        self.queue_max = 0                         # the longest queue seen

    def airtime(self, size: int) -> float:
        """Seconds a payload of ``size`` bytes holds the channel."""
        return 8.0 * size / self.capacity

    def free_at(self, sender: int, now: float) -> float:
        """When the medium around ``sender`` is free, as far as is known now: the end of its
        own transmission and of those on the air that it hears."""
        end = self._busy.get(sender, now)
        on_air = self._on_air
        if not on_air:
            return end
        others = []
        over = []
        for j, e in on_air.items():
            if e <= now + EPS:
                over.append(j)
            elif j != sender:
                others.append(j)
        for j in over:
            del on_air[j]
        if others:
            heard = self._near(sender, others)
            for j in others:
                if j in heard and on_air[j] > end:
                    end = on_air[j]
        return end

    def offer(self, sender: int, k: str, payload: bytes) -> None:
        """A message to send: on the air now if the medium is free and nothing waits before
        it, else into the sender's queue (dropped and counted if the queue is full)."""
        now = asyncio.get_running_loop().time()
        q = self._queues.get(sender)
        if q is None:
            q = self._queues[sender] = collections.deque()
        if not q and sender not in self._waiting:
            free = self.free_at(sender, now)
            if free <= now + EPS:
                self._start(sender, k, payload, now, now)
                return
        else:
            free = None
        if len(q) >= self.limit:
            self.queue_dropped += 1
            return
        q.append((k, payload, now))
        if len(q) > self.queue_max:
            self.queue_max = len(q)
        if sender not in self._waiting:
            self._wait(sender, self.free_at(sender, now) if free is None else free)

    def forget(self, sender: int) -> None:
        """The robot left the bus (it stopped): what it had queued goes with it."""
        q = self._queues.get(sender)
        if q:
            q.clear()

    def close(self) -> None:
        self._queues.clear()

    # ------------------------------------------------------------------ inside
    def _start(self, sender: int, k: str, payload: bytes, now: float, since: float) -> None:
        air = self.airtime(len(payload))
        end = now + air
        self._busy[sender] = end
        self._on_air[sender] = end
        self.transmissions += 1
        wait = now - since
        if wait > 0.0:
            self.deferred += 1
            self.wait_sum += wait
            if wait > self.wait_max:
                self.wait_max = wait
        self._transmit(k, payload, air)

    def _wait(self, sender: int, when: float) -> None:
        self._waiting.add(sender)
        loop = asyncio.get_running_loop()
        post = getattr(loop, "post_at", None)       # transport/vtime.py: a timer without a handle
        if post is not None:
            post(when, self._wake, sender)
        else:
            loop.call_at(when, self._wake, sender)

    def _wake(self, sender: int) -> None:
        self._waiting.discard(sender)
        q = self._queues.get(sender)
        if not q:
            return
        now = asyncio.get_running_loop().time()
        free = self.free_at(sender, now)
        if free > now + EPS:
            self._wait(sender, free)
            return
        k, payload, since = q.popleft()
        self._start(sender, k, payload, now, since)
        if q:
            self._wait(sender, self._busy[sender])

    def summary(self) -> dict[str, float]:
        """summary.json's ``channel`` figures (docs/design.md, "Running")."""
        n = self.transmissions
        return {"transmissions": n, "deferred": self.deferred, "queue_dropped": self.queue_dropped,
                "wait_mean": round(self.wait_sum / n, 6) if n else 0.0, "wait_max": round(self.wait_max, 6),
                "queue_max": self.queue_max}
