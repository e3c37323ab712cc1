"""Stepping aside, for the path follower (agents/path_robot.py): no bus, no clock.

Two robots each in the other's way — one to pass the other, which must back into it —
wait for each other for ever.  After YIELD_AFTER s held still by the guard while wanting
to move, a robot steps aside: two diameters to the left of the way to the nearest robot
and ASIDE_BACK back from straight across (away from it: a robot up against a body is let
through by the guard only going away from it), so that two robots stepping aside at once
part; to the right when the left is taken or the last step aside left it held still
again — then it goes on.
"""

from __future__ import annotations

import math

from formation.agents import control
from formation.agents.config import PathConfig
from formation.agents.team import Outbox, Report

YIELD_AFTER = 2.0       # s held still by the guard, wanting to move: step aside
YIELD_FOR = 3.0         # s the step aside lasts (at most)
STEP_K_C = 2.0          # eq. 10's k_c for the step aside
ASIDE_BACK = math.radians(25.0)   # how far back of straight across a step aside goes
GUARD_TOUCH = 1.2       # diameters within which no motion closes a gap (the core's 1.1 leaves 1 cm:
                        # at 25 Hz a robot at v_max closes 8 mm a frame, and 3 mm noise on both)


class StepAside:
    """Whether the guard holds me still, and the step aside I am taking."""

    __slots__ = ("cfg", "out", "blocked_since", "aside", "asides")

    def __init__(self, cfg: PathConfig, out: Outbox) -> None:
        self.cfg, self.out = cfg, out
        self.blocked_since: float | None = None     # the guard has held me still since
        self.aside: tuple[float, float, float] | None = None    # stepping aside: to (x, y) until t
        self.asides = 0                     # steps aside since I last moved freely

    def clear(self) -> None:
        """Holding my place: nothing to step aside from."""
        self.blocked_since = self.aside = None
        self.asides = 0

    def unblock(self, now: float, pose: tuple[float, float, float], wanted: float, v: float, w: float,
                others: list[tuple[float, float]]) -> tuple[float, float]:
        """The command (v, w), the guard's v for the ``wanted`` one — or the step aside's."""
        cfg = self.cfg
        x, y, th = pose
        if self.aside is not None:
            ax, ay, until = self.aside
            if now < until and math.hypot(ax - x, ay - y) > 0.2 * cfg.diameter:
                va, wa, _ = control.drive(x, y, th, ax, ay, others, cfg.diameter, 0.5 * cfg.v_max, STEP_K_C,
                                          touch=GUARD_TOUCH)          # (at half speed: in a crowd)
                return va, wa
            self.aside = None
            self.blocked_since = now          # (a new wait before the next step aside)
        if abs(wanted) < 0.2 * cfg.speed or abs(v) > 1e-3 or not others:
            self.blocked_since = None
            self.asides = 0
            return v, w
        if self.blocked_since is None:
            self.blocked_since = now
            return v, w
        if now - self.blocked_since < YIELD_AFTER:
            return v, w
        ox, oy = min(others, key=lambda o: math.hypot(o[0] - x, o[1] - y))
        d = max(math.hypot(ox - x, oy - y), 1e-9)
        ux, uy = (ox - x) / d, (oy - y) / d
        # left first; the other side after a step aside that left me held still again
        # (or when the left is taken): a body or a wall of robots there.  A little back
        # too: straight across, the guard holds a robot within its touch of the nearest
        # (a body it came up against) still for ever, at the first sign of closing in
        r = 2.0 * cfg.diameter
        across, back = r * math.cos(ASIDE_BACK), r * math.sin(ASIDE_BACK)
        sides = [(x - across * uy - back * ux, y + across * ux - back * uy),
                 (x + across * uy - back * ux, y - across * ux - back * uy)]
        if self.asides % 2:
            sides.reverse()
        free = [q for q in sides if all(math.hypot(q[0] - a, q[1] - b) >= 1.5 * cfg.diameter for a, b in others)]
        ax, ay = (free or sides)[0]
        self.asides += 1
        self.aside = (ax, ay, now + YIELD_FOR)
        self.out.append(Report("step_aside", {"x": ax, "y": ay}))
        return v, w
