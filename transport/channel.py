"""A radio channel of finite capacity, shared within radio range, for the in-memory bus.

The medium is shared the way CSMA shares it, with ideal carrier sense and no collisions.
A transmission of b bytes holds the channel for 8 b / capacity seconds.  A robot with a
message to send waits until the medium around it is free — its own previous
transmission over, and every transmission of a robot in radio range of it (as the radio
model answers now, partitions included) off the air — and then transmits.  Two robots
out of range of each other transmit at the same time (spatial reuse); two that hear each
other take turns.

Whose turn it is: among robots in range of each other, the one that has waited longest.
A robot is *ready* from the moment it has a message and its own last transmission is
over; a ready robot that finds the medium free still lets a robot in its range that has
been ready longer go first (it waits for that one to go on the air, then for the medium
again).  Without this rule a robot between two that do not hear each other would never
find the medium free while they take it in turns; with it nobody starves: the robot
ready the longest is kept waiting only by transmissions already on the air.  Ties (ready
at one instant) go by who became ready first in the loop's order.

What waits, waits in the sender's queue, first in first out, at most ``queue`` messages
(the one on the air is not in it); a message that finds the queue full is dropped and
counted.  A robot that leaves the bus (it stopped) takes its queue with it.

All of it on the event loop's clock (transport/vtime.py in a run), with no random draw:
the bus's seeded network model (loss, delay, duplicates) is drawn when a message goes on
the air, so the same seed gives the same run byte for byte.  Who is in range and what a
transmission delivers to whom is the bus's (transport/memory.py): this module only
decides *when* each message goes on the air.
"""

from __future__ import annotations

import asyncio
import collections
import itertools
from collections.abc import Callable, Collection, Iterable

EPS = 1e-9      # s: the virtual clock's resolution (transport/vtime.py): an end this close is over


class Channel:
    """``offer(sender, key, payload)`` a message; ``transmit(key, payload, airtime)`` is
    called when it goes on the air.  ``near(sender, candidates)``: the robots in range of
    the sender now among ``candidates`` (it may give more: the channel looks up each one)."""

    __slots__ = ("capacity", "limit", "_transmit", "_near", "_busy", "_on_air", "_queues", "_ready", "_yield",
                 "_ticket", "_tickets", "_order", "transmissions", "deferred", "queue_dropped", "wait_sum",
                 "wait_max", "queue_max")

    def __init__(self, capacity: float, queue: int, transmit: Callable[[str, bytes, float], None],
                 near: Callable[[int, Iterable[int]], Collection[int]]) -> None:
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
        self._ready: dict[int, tuple[float, int]] = {}    # robot waiting for the medium -> (since, order)
        self._yield: dict[int, list[tuple[int, int]]] = {}  # robot -> (robot, ticket) letting it go first
        self._ticket: dict[int, int] = {}          # robot -> its one live wake-up (older ones are void)
        self._tickets = itertools.count(1)
        self._order = itertools.count()
        self.transmissions = 0                     # messages put on the air
        self.deferred = 0                          # of them, those that had to wait
        self.queue_dropped = 0                     # messages dropped at a full queue
        self.wait_sum = 0.0                        # s, over the transmissions
        self.wait_max = 0.0
        self.queue_max = 0                         # the longest queue seen

    def airtime(self, size: int) -> float:
        """Seconds a payload of ``size`` bytes holds the channel."""
        return 8.0 * size / self.capacity

    def offer(self, sender: int, k: str, payload: bytes) -> None:
        """A message to send: on the air now if the medium is the sender's, else into its
        queue (dropped and counted if the queue is full)."""
        now = asyncio.get_running_loop().time()
        q = self._queues.get(sender)
        if q is None:
            q = self._queues[sender] = collections.deque()
        if q:                                      # others wait before it
            self._enqueue(q, k, payload, now)
            return
        own = self._busy.get(sender)
        if own is not None and own > now + EPS:    # its own transmission is on the air
            if self._enqueue(q, k, payload, now):
                self._post(own, self._contend, sender, self._new_ticket(sender))
            return
        end, first = self._blocked(sender, now, None)
        if end <= now + EPS and first is None:
            self._start(sender, k, payload, now, now)
            return
        if self._enqueue(q, k, payload, now):
            self._ready[sender] = (now, next(self._order))
            self._hold(sender, now, end, first)

    def backlog(self, sender: int) -> int:
        """Messages of ``sender`` waiting for the medium (the one on the air aside)."""
        q = self._queues.get(sender)
        return len(q) if q else 0

    def forget(self, sender: int) -> None:
        """The robot left the bus (it stopped): what it had queued goes with it."""
        q = self._queues.get(sender)
        if q:
            q.clear()
        self._ready.pop(sender, None)
        self._ticket.pop(sender, None)             # its wake-ups are void
        self._release(sender)

    def close(self) -> None:
        self._queues.clear()
        self._ready.clear()
        self._yield.clear()
        self._ticket.clear()

    def summary(self) -> dict[str, float]:
        """summary.json's ``channel`` figures (docs/design.md, "Running")."""
        n = self.transmissions
        return {"transmissions": n, "deferred": self.deferred, "queue_dropped": self.queue_dropped,
                "wait_mean": round(self.wait_sum / n, 6) if n else 0.0, "wait_max": round(self.wait_max, 6),
                "queue_max": self.queue_max}

    # ------------------------------------------------------------------ inside
    def _enqueue(self, q: collections.deque, k: str, payload: bytes, now: float) -> bool:
        if len(q) >= self.limit:
            self.queue_dropped += 1
            return False
        q.append((k, payload, now))
        if len(q) > self.queue_max:
            self.queue_max = len(q)
        return True

    def _blocked(self, sender: int, now: float, mine: tuple[float, int] | None) -> tuple[float, int | None]:
        """When the medium around ``sender`` is free as far as is known now (the end of the
        transmissions on the air that it hears), and a robot in its range ready before it
        (``mine``: its own (since, order); None: it is not ready yet), or None."""
        end = now
        on_air, ready = self._on_air, self._ready
        if on_air:
            over = [j for j, e in on_air.items() if e <= now + EPS]
            for j in over:
                del on_air[j]
        if not on_air and len(ready) <= (mine is not None):
            return end, None
        heard = self._near(sender, itertools.chain(on_air, ready))
        if on_air:
            for j in on_air.keys() & heard:
                e = on_air[j]
                if e > end and j != sender:
                    end = e
        rivals = ready.keys() & heard
        rivals.discard(sender)
        if not rivals:
            return end, None
        first = min(rivals, key=ready.__getitem__)
        return end, (first if mine is None or ready[first] < mine else None)

    def _hold(self, sender: int, now: float, end: float, first: int | None) -> None:
        """The ready sender waits: for the medium to free (a wake-up at ``end``), or, with the
        medium free, for ``first`` to go on the air."""
        ticket = self._new_ticket(sender)
        if end > now + EPS:
            self._post(end, self._wake, sender, ticket)
        else:
            assert first is not None
            self._yield.setdefault(first, []).append((sender, ticket))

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
        self._release(sender)
        self._transmit(k, payload, air)

    def _release(self, sender: int) -> None:
        """Those that let ``sender`` go first look at the medium again."""
        waiting = self._yield.pop(sender, None)
        if waiting:
            now = asyncio.get_running_loop().time()
            for j, ticket in waiting:
                if self._ticket.get(j) == ticket:
                    self._post(now, self._wake, j, ticket)

    def _wake(self, sender: int, ticket: int) -> None:
        if self._ticket.get(sender) == ticket:
            self._try(sender)

    def _contend(self, sender: int, ticket: int) -> None:
        """The sender's own transmission is over and more waits in its queue: it is ready."""
        if self._ticket.get(sender) == ticket and self._queues.get(sender):
            self._ready[sender] = (asyncio.get_running_loop().time(), next(self._order))
            self._try(sender)

    def _try(self, sender: int) -> None:
        """A ready sender looks at the medium: on the air if it is its turn, else it waits."""
        q = self._queues.get(sender)
        mine = self._ready.get(sender)
        if not q or mine is None:
            return
        now = asyncio.get_running_loop().time()
        end, first = self._blocked(sender, now, mine)
        if end > now + EPS or first is not None:
            self._hold(sender, now, end, first)
            return
        del self._ready[sender]
        del self._ticket[sender]
        k, payload, since = q.popleft()
        self._start(sender, k, payload, now, since)
        if q:
            self._post(self._busy[sender], self._contend, sender, self._new_ticket(sender))

    def _new_ticket(self, sender: int) -> int:
        t = self._ticket[sender] = next(self._tickets)
        return t

    @staticmethod
    def _post(when: float, callback: Callable[[int, int], None], sender: int, ticket: int) -> None:
        loop = asyncio.get_running_loop()
        post = getattr(loop, "post_at", None)       # transport/vtime.py: a timer without a handle
        if post is not None:
            post(when, callback, sender, ticket)
        else:
            loop.call_at(when, callback, sender, ticket)
