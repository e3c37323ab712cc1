"""Whether a robot of a run between processes is down or up: on authenticated evidence,
with liveliness as a hint.

A liveliness token carries no team key: anybody on the network can declare one on a
robot's key, or declare and drop one.  So a token's coming and going is only a *hint*.
The evidence is the robot's own commands to the world, which the team key signs
(transport/auth.py): a robot is down when liveliness says so *and* its commands have
been silent for ``SILENCE`` since (a live robot commands at least every
``command_refresh``, 0.2 s, and the world stops one silent for ``command_timeout``); it
is up again when a command of its comes once it was down.  A forged token, declared or
dropped, therefore never makes a ``fault`` event, nor keeps one from being made; a process that is stopped and goes on
(SIGSTOP, SIGCONT) keeps its token and is never called dead either — it stalled.
The silence rule is the robots' own (transport/hints.py, ``SILENCE``).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from formation.transport.hints import SILENCE, GoneHints

__all__ = ["SILENCE", "Liveness"]


class Liveness:
    """Which robots are up (``up``: the world's ``alive``, kept by ``fault(robot, kind,
    **data)``, the world's record of what happened), from hints and commands: the rule of
    transport/hints.py, with the commands for the robot's word and every robot in reach."""

    def __init__(self, up: list[bool], fault: Callable[..., None]) -> None:
        self.n = len(up)
        self.up = up
        self.fault = fault
        self.heard = [-math.inf] * self.n       # its last command (the run's clock)
        self.hints = GoneHints(stale_after=math.inf)

    @property
    def forged(self) -> int:
        """Down hints that its commands contradicted."""
        return self.hints.outlived

    def hint(self, robot: int, up: bool, now: float) -> None:
        """Liveliness said robot ``robot``'s process is gone (or up: that decides nothing,
        its commands do — a forged "up" cannot cancel a robot's real death)."""
        if 0 <= robot < self.n and not up and self.up[robot]:
            self.hints.gone(robot, now)

    def command(self, robot: int, now: float) -> None:
        """An authenticated command of robot ``robot`` reached the world."""
        self.heard[robot] = now
        if not self.up[robot]:
            self.fault(robot, "robot_up", source="commands")

    def check(self, now: float) -> None:
        """Decide the hints that are due: down once the commands have been silent
        ``SILENCE`` since the hint; a hint that commands have outlived is dropped."""
        for robot in self.hints.due(now, self.heard.__getitem__, _always, _always):
            self.fault(robot, "robot_down", source="liveliness, then silence")


def _always(robot: int) -> bool:
    return True
