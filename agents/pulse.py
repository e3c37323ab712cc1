"""The pulse: which robots are live, from sets of robot ids that travel hop by hop.

Time is cut into periods of ``PULSE`` seconds of the robots' clocks (one clock: the
virtual one in process, the epoch-aligned wall clock over Zenoh).  In each period every
robot sets its own bit in that period's set; sets merge by OR and travel in broadcasts.
A robot is *live* while it was live in one of the last ``k`` periods (agents/board.py
sets k from ``stale_after``): a crashed robot, or one cut off by a partition, stops
counting after about ``stale_after``, whoever is heard directly.

Each broadcast carries a 16-bit digest of every period's set kept, and the sets
themselves only when they changed since last sent, or where a neighbour's last digest
differed from mine (anti-entropy with digests: a lost set is made up): once the
neighbourhood agrees on a period, nobody sends it again.  A set is N/8 bytes.

Who is live is kept as sets of ids too (Python ints as bit sets): which robots were last
live in each period, and their union.  Merging a neighbour's set is a few operations on
N-bit integers, whatever the team's size, and only the robots that become live or lapse
are visited one by one (agents/board.py counts or stops counting their lines).
"""

from __future__ import annotations

import math

from formation.transport.messages import Pulse

PULSE = 1.0                # s: a period of the pulse (each robot marks itself live once a period)
DIGEST = 65521             # the largest prime under 2^16: a period's digest is its set modulo it
                           # (a team of up to 16 robots sends its sets as they are).  Two sets
                           # with one digest leave a neighbour short of a bit of that period
                           # only: liveness needs one of the last k periods
NEIGHBOUR_FOR = 1.5        # s: what a neighbour lacked, heard longer ago than this, is forgotten


def bits(x: int):
    """The robot ids of a set, lowest first."""
    while x:
        low = x & -x
        yield low.bit_length() - 1
        x ^= low


class Liveness:
    """My sets of the last periods, who is live by them, and what my next pulse sends."""

    __slots__ = ("me", "k", "period", "sets", "at", "live", "lack", "fresh", "_digests")

    def __init__(self, me: int, clock: float) -> None:
        self.me = me
        self.k: int | None = None                # periods a robot counts without a pulse
        self.period = math.floor(clock / PULSE)
        self.sets: dict[int, int] = {self.period: 1 << me}   # period -> robots live in it
        self.at: dict[int, int] = {}             # period -> robots whose latest live period it is
        self.live = 0                            # their union: the robots live (me aside)
        self.lack: dict[int, tuple[float, list[int]]] = {}   # neighbour -> (heard, periods it lacks)
        self.fresh: set[int] = {self.period}     # periods whose set changed since I sent it
        self._digests: list[int] | None = None   # mine, until a set changes

    def _kept(self) -> int:
        """The oldest period whose set I keep."""
        return self.period - (self.k if self.k is not None else 1) - 1

    def advance(self, p: int) -> int:
        """A new period ``p`` (later than mine): I am live in it.  The robots not live in
        the last k periods lapse: returned."""
        self.period = p
        sets = self.sets
        sets[p] = sets.get(p, 0) | (1 << self.me)
        self.fresh.add(p)
        self._digests = None
        lo = self._kept()
        for q in [q for q in sets if q < lo]:
            del sets[q]
        if self.k is None:
            return 0
        cut = p - self.k
        lapsed = 0
        for q in [q for q in self.at if q < cut]:
            lapsed |= self.at.pop(q)
        self.live &= ~lapsed
        return lapsed

    def mark(self, robots: int, q: int) -> int:
        """``robots`` (a set; not me, not gone) were live in period ``q`` (not later than
        mine).  Returns those that were not live: live again, or for the first time."""
        if self.k is not None and q < self.period - self.k:
            return 0                            # too old to count
        at = self.at
        if not robots & ~at.get(q, 0):
            return 0                            # (the common case: a neighbour heard again)
        later = 0
        for q2, s in at.items():
            if q2 >= q:
                later |= s
        move = robots & ~later
        if not move:
            return 0
        self._unset(move)                       # (from the older periods they were last live in)
        at[q] = at.get(q, 0) | move
        new = move & ~self.live
        self.live |= move
        return new

    def drop(self, robot: int) -> None:
        """``robot`` is gone: not live, whatever its bits say."""
        b = 1 << robot
        if self.live & b:
            self.live &= ~b
            self._unset(b)

    def _unset(self, robots: int) -> None:
        """``robots`` out of every period's set of the robots last live in it."""
        at = self.at
        for q in [q for q, s in at.items() if s & robots]:
            s = at[q] & ~robots
            if s:
                at[q] = s
            else:
                del at[q]

    def merge(self, pulse: Pulse, exclude: int):
        """A neighbour's sets merged into mine: yields, set by set, the robots (a set, not
        in ``exclude``) that became live by it."""
        p, sets = self.period, self.sets
        lo = self._kept()
        for q, raw in pulse.sets:
            if not lo <= q <= p + 1:
                continue
            cur = sets.get(q, 0)
            new = int.from_bytes(raw, "little") & ~cur
            if not new:
                continue
            sets[q] = cur | new
            self.fresh.add(q)
            self._digests = None
            came = self.mark(new & ~exclude, min(q, p))
            if came:
                yield came

    def compare(self, sender: int, pulse: Pulse, clock: float) -> None:
        """The periods of mine that ``sender``'s digests show it lacks, noted for my next
        pulse."""
        p = self.period
        theirs, q0, mine = pulse.digests, pulse.period, self.digests()
        if q0 == p and theirs == mine:          # (the common case: we agree on every period)
            self.lack.pop(sender, None)
            return
        lack = [p - i for i, d in enumerate(mine)
                if (theirs[k] if 0 <= (k := q0 - p + i) < len(theirs) else 0) != d]
        if lack:
            self.lack[sender] = (clock, lack)
        else:
            self.lack.pop(sender, None)

    def digests(self) -> list[int]:
        """Digests of my sets, newest period first (``Pulse.digests``)."""
        d = self._digests
        if d is None:
            p, sets = self.period, self.sets
            n = (self.k if self.k is not None else 1) + 2
            d = self._digests = [sets.get(p - i, 0) % DIGEST for i in range(n)]
        return d

    def latest(self, robot: int) -> int | None:
        """The latest period ``robot`` was live in, by my sets (None: not live)."""
        b = 1 << robot
        return next((q for q, s in self.at.items() if s & b), None)

    def pulse(self, clock: float, dead: list[tuple[int, int]]) -> Pulse:
        """The pulse my broadcast carries: my digests, the sets that changed since I last
        sent them or that a neighbour heard lately lacks, and the deaths ``dead``."""
        sets = self.sets
        send = self.fresh
        self.fresh = set()
        if self.lack:
            cutoff = clock - NEIGHBOUR_FOR
            for j, (heard, qs) in list(self.lack.items()):
                if heard < cutoff:
                    del self.lack[j]
                else:
                    send.update(qs)
        out = [(q, sets[q].to_bytes((sets[q].bit_length() + 7) // 8, "little"))
               for q in sorted(send, reverse=True) if sets.get(q)]
        return Pulse(self.period, self.digests(), out, dead)
