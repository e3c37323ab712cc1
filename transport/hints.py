"""Liveliness as a hint: a robot's process said to be gone is called gone on the evidence
of its own signed traffic.  The rule is shared by the robots (agents/actor.py,
``liveliness``: evidence is its broadcasts) and the Zenoh world (world/liveness.py:
evidence is its commands).

A liveliness token carries no team key: anybody on the network can declare one on a
robot's key, or declare one and drop it.  So "gone" is only a reason to look: a radio
neighbour is gone once its broadcasts have been silent ``SILENCE`` since the hint; a
robot further away, once its line drops out of the board's pulse (agents/board.py).  A
hint the robot outlives — a neighbour heard ``SILENCE`` after it, or a line still live
past the pulse's stale window — is dropped.
"""

from __future__ import annotations

from collections.abc import Callable

SILENCE = 1.0       # s: a radio neighbour's broadcasts silent this long after its hint


class GoneHints:
    __slots__ = ("at", "stale_after", "outlived")

    def __init__(self, stale_after: float) -> None:
        self.at: dict[int, float] = {}          # robot -> when liveliness last said "gone"
        self.stale_after = stale_after
        self.outlived = 0                       # hints dropped: the robot plainly still there

    def gone(self, robot: int, now: float) -> None:
        self.at[robot] = now

    def due(self, now: float, heard: Callable[[int], float], in_range: Callable[[int], bool],
            live: Callable[[int], bool]) -> list[int]:
        """The hinted robots the evidence now calls gone (their hints dropped, as are
        those the robots outlived): ``heard(r)`` when r's broadcast last reached me,
        ``in_range(r)`` whether r is my radio neighbour, ``live(r)`` whether the pulse
        still counts r's line."""
        out, drop = [], []
        for r, at in self.at.items():
            if in_range(r):
                last = heard(r)
                if now - max(at, last) >= SILENCE:
                    out.append(r)
                elif last - at >= SILENCE:
                    drop.append(r)              # heard well after the hint: not gone
            elif not live(r):
                out.append(r)
            elif now - at > self.stale_after + SILENCE:
                drop.append(r)                  # its line outlived the pulse's window
        for r in out + drop:
            del self.at[r]
        self.outlived += len(drop)
        return out
