"""What a board passes on in one broadcast: no bus, no clock.

What goes in a broadcast (``Gossip.pick``; agents/board.py's ``gossip``), within ``room``
bytes: my line; the lines that changed since my last broadcast (news, oldest first; what
does not fit waits for the next); the lines first heard in the last ``GOSSIP_NEW_FOR``
seconds (a robot new to me is likely new to my neighbours); and a rotating slice of the
rest (a line a neighbour missed, or a new neighbour, is made up within one rotation).
A board of up to ``GOSSIP_FULL`` counted lines goes whole when it fits.  No line is
re-sent because time passed: a team that agrees is quiet, and its airtime per robot
does not grow with its size.
"""

from __future__ import annotations

from formation.transport.messages import Entry

GOSSIP_FULL = 24           # a board of up to this many counted lines goes whole, room permitting
GOSSIP_SLICE = 4           # larger: this many of the other lines per broadcast, in rotation
GOSSIP_NEW_FOR = 2.0       # s (my clock): a line first heard this recently goes in every broadcast
LINE_BYTES = 20            # upper bounds of an encoded line (robot ids < 65536, versions < 2^32)
START_LINE_BYTES = 40      # ... with a start (team view)


def line_bytes(e: Entry) -> int:
    return LINE_BYTES if e.start is None else START_LINE_BYTES


class Gossip:
    """News since my last broadcast, lines first heard lately, and the rotation."""

    __slots__ = ("news", "new", "_ring", "_in_ring", "_cursor")

    def __init__(self) -> None:
        self.news: dict[int, None] = {}              # robots whose line changed since I sent it
        self.new: dict[int, float] = {}              # robot -> my clock when first heard
        self._ring: list[int] = []
        self._in_ring: set[int] = set()
        self._cursor = 0

    def first_heard(self, r: int, clock: float) -> None:
        self.new[r] = clock
        if r not in self._in_ring:
            self._in_ring.add(r)
            self._ring.append(r)

    def drop(self, r: int) -> None:
        """Robot ``r`` is gone: nothing of it is news."""
        self.news.pop(r, None)
        self.new.pop(r, None)

    def pick(self, entries: dict[int, Entry], stale: set[int], me: int, clock: float,
             room: int) -> list[Entry]:
        """What I pass on in one broadcast, within ``room`` bytes (the module's docstring),
        of the counted lines (``entries`` less ``stale``); news that does not fit stays news."""
        news = self.news
        cost = line_bytes(entries[me])
        pick = {me: None}
        if len(entries) - len(stale) <= GOSSIP_FULL:
            whole = [r for r in entries if r != me and r not in stale]
            if cost + sum(line_bytes(entries[r]) for r in whole) <= room:
                news.clear()
                return [entries[me], *(entries[r] for r in whole)]
            # (the whole board does not fit: news first and the rest in rotation, as a
            # large board goes — cut at the room in the board's own order, the same lines
            # would be left out of every broadcast, and their news would never leave)
        new = self.new
        cutoff = clock - GOSSIP_NEW_FOR
        while new:
            r = next(iter(new))
            if new[r] >= cutoff:
                break
            del new[r]
        full = False
        for r in (*news, *new):
            if r in pick or r not in entries or r in stale:
                continue
            c = line_bytes(entries[r])
            if cost + c > room:
                full = True
                break
            cost += c
            pick[r] = None
        for r in pick:
            news.pop(r, None)
        if not full:
            for r in [r for r in news if r not in entries or r in stale]:
                del news[r]
        ring, n = self._ring, len(self._ring)
        i, taken = self._cursor, 0
        for _ in range(n):
            if taken >= GOSSIP_SLICE:
                break
            r = ring[i % n]
            i += 1
            if r not in pick and r in entries and r not in stale:
                c = line_bytes(entries[r])
                if cost + c > room:
                    break
                cost += c
                pick[r] = None
                taken += 1
        self._cursor = i % n if n else 0
        return [entries[r] for r in pick]

    def requeue(self, lines: list[Entry]) -> None:
        """Lines a broadcast had to leave out after all: news again, first in line."""
        again = {e.robot: None for e in lines}
        again.update(self.news)
        self.news = again
