"""Deaths told hop by hop: what a radio neighbour found, the whole team learns.  No bus,
no clock.

A robot silent for the stale window while the world's topology holds it in my radio
range is not cut off from me: it is dead (agents/robot.py).  Only its radio neighbours
can tell that; a robot farther away sees its line lapse from the pulse as a robot cut
off by a partition does, and cannot tell the two apart.  So the neighbour that finds a
death tells the team: its pulse carries ``(robot, since)`` — the robot has no bit in any
period from ``since`` on, by the finder's pulse — and every robot that learns it passes
it on for ``TELL_FOR`` s (deaths piggybacked on the broadcasts that go out anyway, as
SWIM spreads them: a few bytes, only while there is news).

A told death is refuted by life: a robot whose bit I hold in a period at or after
``since`` was live after the finder last heard of it (a stall that ended, a restart), and
the word is dropped (``Board.told_dead``).  A robot taken for dead whose bit comes later
is taken back as any robot gone is (agents/board.py, ``readmit``).  When a partition
heals, the deaths each side learned are news again, as its lines are.
"""

from __future__ import annotations

from formation.transport.messages import MAX_DEAD

TELL_FOR = 2.0          # s (my clock): a death I learned goes in every broadcast this long
TOLD_WITHIN = 4.0       # s after I stop counting a robot, a death its neighbours found has reached me:
                        # they stop counting it when I do, within a pulse period, find it silent
                        # at their next check (once a second), and the word crosses the team at a
                        # hop per broadcast


class Deaths:
    """The robots known dead, since when (a pulse period), and which I still tell of."""

    __slots__ = ("since", "_telling")

    def __init__(self) -> None:
        self.since: dict[int, int] = {}          # robot -> the period from which it has no bit
        self._telling: dict[int, float] = {}     # robot -> my clock until which I tell of it

    def learn(self, robot: int, since: int, clock: float) -> None:
        """``robot`` is dead (found, or told): passed on for ``TELL_FOR`` s."""
        self.since[robot] = since
        self._telling[robot] = clock + TELL_FOR

    def lives(self, robot: int) -> None:
        """``robot`` is back: not dead, and not told of."""
        self.since.pop(robot, None)
        self._telling.pop(robot, None)

    def retell(self, clock: float) -> None:
        """Every death I know is news again (a partition healed)."""
        for r in self.since:
            self._telling[r] = clock + TELL_FOR

    def told(self, clock: float) -> list[tuple[int, int]]:
        """The deaths my next pulse carries: the ``MAX_DEAD`` learned first (more at once
        wait for a broadcast with room)."""
        t = self._telling
        if not t:
            return []
        for r in [r for r, until in t.items() if until < clock]:
            del t[r]
        return [(r, self.since[r]) for r in list(t)[:MAX_DEAD]]
