"""Regrouping after a lost majority: no bus, no clock.

A crash may cut the radio graph: a robot on the minority side decides nothing (every
decision a partition could split waits for a majority, agents/board.py, quorum) and,
standing still, would never hear the others again.  Without a majority for
REGROUP_AFTER s, it drives towards where the robots it no longer counts were last heard
— cut off, or dead: a dead connector's body lies where the two sides of the cut last
met — leaving its point (agents/roles.py, ``leave``), until the board counts a majority
again.  Where they were last heard may be where I stand, still without them (they moved
on while I was away from them: campaign case 9328, a robot left over 1.75 m from the team
for 900 s): once there, I drive to the nearest point of the formation the team is on
instead (not its centre: a vee's centroid lies in the open, far from every robot).

A robot done on its point waits longer, REGROUP_DONE_AFTER s: a point may lie out of
radio range of every other point (the loader cautions of such formations), and the
team, not hearing me, counts my body on it and completes the formation — with me on it
only if I am still there (campaign cases 9300 and 9326: robots that left 0.1–1.4 s before
the completion, 6-8 s after they lost the majority, and the formation was recorded a
role short).  Not much longer: a robot done on its point when the team switched, out of
its range, learns of the switch only by regrouping (case 9908: waiting 30 s, it came
back after the team had completed the next formation without it).
"""

from __future__ import annotations

import math

from formation.agents.board import Board
from formation.agents.team import Peer, Peers

REGROUP_AFTER = 6.0         # s without a majority before a robot drives to rejoin the others
REGROUP_DONE_AFTER = 15.0   # ... before a robot done on its point does
STILL_THERE = REGROUP_DONE_AFTER - 2.0     # s after the others stop counting such a robot, it is
                                           # still on its point (both sides lapse each other within
                                           # a pulse period or two of the cut)
THERE = 0.2                 # m: at where the others were last heard


class Regroup:
    """``point``: where to drive to rejoin the team (None: not regrouping)."""

    __slots__ = ("since", "point", "been")

    def __init__(self) -> None:
        self.since: float | None = None        # without a majority since
        self.point: tuple[float, float] | None = None
        self.been = False                      # at where the others were last heard, and none there

    def check(self, now: float, active: bool, board: Board, peers: Peers[Peer],
              pos: tuple[float, float] | None = None, targets: list[tuple[float, float]] | None = None,
              done: bool = False) -> bool:
        """Once a second, while agreeing or moving (``active``): True when I am to regroup
        now — leaving my point (``done``: I am done on it) — towards ``point``: where the
        others were last heard, or, once I have been there (``pos``), the nearest of the
        formation's ``targets`` (None: not placed)."""
        if board.quorum() or not active:
            self.since, self.point, self.been = None, None, False
            return False
        if self.since is None:
            self.since = now
            return False
        if now - self.since < (REGROUP_DONE_AFTER if done else REGROUP_AFTER):
            return False
        is_live = board.is_live
        lost = [(p.x, p.y) for j, p in peers.items() if not is_live(j)]
        if not lost:
            return False
        heard = (sum(x for x, _ in lost) / len(lost), sum(y for _, y in lost) / len(lost))
        self.been = self.been or (pos is not None and math.dist(pos, heard) < THERE)
        if self.been and targets and pos is not None:
            self.point = min(targets, key=lambda q: math.dist(q, pos))
        else:
            self.point = heard
        return True
