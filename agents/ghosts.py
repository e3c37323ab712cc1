"""The team dead-reckoned, for a path-following robot that has lost neighbours.

A robot that can no longer hear some of the robots it coordinated with (a partition,
a robot left behind by the team) still has to keep its place along the path with them,
or the two parts drift apart — each part's virtual vehicles move at a rate set by its
own robots' tracking errors (eq. 17) — and are found off when they meet again.  It goes
on with where the lost neighbours should be now: each moved on from its last broadcast
as the team moves, at the team's speed along the path (which slows in bends,
agents/bends.py).  A straight line at the last rate is wrong by centimetres in a bend;
and the rate a neighbour last sent is a moment's (a team still speeding up to the path's
speed, robots settling into their places a few per cent off it): a part cut off that
went on at it would drift from the rest for as long as the cut lasts, 2.5 cm a second
for a cut made while the team sped up.  At the team's speed every part moves its lost
neighbours by one rule.

Which lost neighbours: alone, all those heard until I lost the last of them; with
neighbours still heard, those lost while I held my place (the team moving as one, so
where they were says where they go; one lost on the way to our places — a death, mostly
— would pull me back to where it died) that the team has stopped counting too (their
line stale on my board: cut off from us, or dead — nobody can tell) and nobody heard
after I did.  A robot that merely went out of my radio range is still counted, relayed
by the others, and the others coordinate with it; one heard long ago (when the team
gathered, or passed) says nothing of where it is now.  Without a majority, those lost on
the way to our places too: the team completes nothing until its parts meet again (a
column cut in two by a dead robot's body, the part behind it held up while the part
ahead went on out of range: neither part a majority, for ever).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping

from formation.agents.team import PathPeer

GHOST_FOR = 60.0        # s: a robot no longer heard is coordinated with, dead-reckoned, this long
STEP = 0.1              # s: integration step of a ghost's motion


class Ghosts:
    """Lost neighbours (when I lost each, when the team last counted it) and their
    dead-reckoned centres (seq of the broadcast each starts from, s, t)."""

    __slots__ = ("was", "lost", "steady", "counted", "moved")

    def __init__(self) -> None:
        self.was: frozenset[int] = frozenset()
        self.lost: dict[int, float] = {}
        self.steady: set[int] = set()
        self.counted: dict[int, float] = {}
        self.moved: dict[int, tuple[int, float, float]] = {}

    def track(self, live: frozenset[int], now: float, counted: Callable[[int], bool], steady: bool) -> None:
        """One control step: ``live`` the neighbours heard now; ``counted(j)``: is robot
        j's line still counted on my board?  ``steady``: I hold my place in the formation
        (a neighbour lost now moved with the team, at the team's rate)."""
        for j in self.was - live:
            self.lost[j] = now
            if steady:
                self.steady.add(j)
            else:
                self.steady.discard(j)
        for j in live & self.lost.keys():
            del self.lost[j]
        self.was = live
        for j in self.lost:
            if counted(j):
                self.counted[j] = now

    def now(self, peers: Mapping[int, PathPeer], now: float, speed: Callable[[float], float],
            alone: bool, grace: float, regroup: bool = False) -> Iterable[tuple[float, float]]:
        """(s, s') now of every lost neighbour to coordinate with (see the module's
        docstring; ``grace``: how long the team may count a robot nobody hears; ``regroup``:
        I count no majority, so nothing completes until the parts meet again: those lost on
        the way to our places too), moving as ds/dt = speed(s)."""
        last = max(self.lost.values(), default=now) if alone else now      # when I lost the last one
        for j, at in self.lost.items():
            p = peers.get(j)
            if p is None or now - p.heard > GHOST_FOR:
                continue
            if alone:
                if at < last - grace:
                    continue        # gone from my range long before I was cut off
            elif j not in self.steady and not regroup:
                continue            # lost on the way to our places (a death, mostly): where it
                                    # was says nothing of where the team will be
            elif (c := self.counted.get(j)) is not None and (c >= now or c > at + grace):
                continue            # still counted (relayed: the others coordinate with it), or heard after me
            g = self.moved.get(j)
            if g is None or g[0] != p.seq:
                g = (p.seq, p.s, p.t)
            seq, s, t = g
            while t < now:
                h = min(STEP, now - t)
                s += speed(s) * h
                t += h
            self.moved[j] = (seq, s, t)
            yield s, speed(s)
