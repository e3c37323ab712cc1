"""Regrouping after a lost majority: no bus, no clock.

A crash may cut the radio graph: a robot on the minority side decides nothing (every
decision a partition could split waits for a majority, agents/board.py, quorum) and,
standing still, would never hear the others again.  Without a majority for
REGROUP_AFTER s, it drives towards where the robots it no longer counts were last heard
— cut off, or dead: a dead connector's body lies where the two sides of the cut last
met — leaving its point (agents/roles.py, ``leave``), until the board counts a majority
again.
"""

from __future__ import annotations

from formation.agents.board import Board
from formation.agents.team import Peer, Peers

REGROUP_AFTER = 6.0         # s without a majority before a robot drives to rejoin the others


class Regroup:
    """``point``: where to drive to rejoin the team (None: not regrouping)."""

    __slots__ = ("since", "point")

    def __init__(self) -> None:
        self.since: float | None = None        # without a majority since
        self.point: tuple[float, float] | None = None

    def check(self, now: float, active: bool, board: Board, peers: Peers[Peer]) -> bool:
        """Once a second, while agreeing or moving (``active``): True when I am to regroup
        now — leaving my point — towards ``point``."""
        if board.quorum() or not active:
            self.since, self.point = None, None
            return False
        if self.since is None:
            self.since = now
            return False
        if now - self.since < REGROUP_AFTER:
            return False
        is_live = board.is_live
        lost = [(p.x, p.y) for j, p in peers.items() if not is_live(j)]
        if not lost:
            return False
        self.point = (sum(x for x, _ in lost) / len(lost), sum(y for _, y in lost) / len(lost))
        return True
