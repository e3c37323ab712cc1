"""Is my view of myself fresh enough to drive on?  No bus, no clock.

A robot steers on its latest pose observation.  Its view goes old in two ways, and while
it is old the robot is *halted*: its wheels get v = 0, omega = 0 (agents/actor.py,
``_command``).

* **The poses stop coming, or come late** (an overloaded world process, a slow link):
  the latest pose is older than ``timeout`` — by its stamp on arrival, where the world's
  clock is comparable with mine, or by the time since it arrived, checked at every tick.
  A fresh pose ends the halt.
* **My own loop stalls** (an overloaded machine, a process stopped and continued): a tick
  or a message is handled ``timeout`` or more past the tick that was due, or a tick
  itself lasts that long (stopped in its midst), so every pose, broadcast and topology
  I hold is at least that old.  Then I also *listen* — drive
  nowhere, and decide nothing — for as long as the stall lasted, up to ``listen`` (one
  peer timeout: every live neighbour broadcasts at 10-20 Hz and marks itself in the
  board's pulse once a second), so that my neighbour table and my board hold the present before my
  robot's logic reads them again.  Deciding at once, a robot continued after a 12 s stop
  finds every neighbour silent for longer than the board's stale window, takes them all
  for dead, and goes on as a team of one (the strict majority of the only robot it still
  knows) — over Zenoh, seen to complete a formation with a role held twice.  The first
  fresh pose after the listening ends the halt.

The default ``timeout`` is five pose periods, 0.2 s at 25 Hz (scenarios/schema.py,
``Scenario.pose_timeout``): a robot at 0.2 m/s covers 4 cm — a third of its diameter —
on an old pose before it stops.  It stops well inside the world's command timeout (0.5 s:
the world's own stop for a robot it no longer hears, whose process hangs or dies).

Reports: ``stale_pose`` (``age``, s) and ``late_loop`` (``late``, s) when a halt begins
— a stall is reported even while halted for another cause —, and ``resumed`` (``after``,
s halted) when it ends.  None of these happens in a run on the virtual clock whose world
delivers every pose: there each pose is handed over the instant it is taken, and every
tick runs at its due time.
"""

from __future__ import annotations

import math

from formation.agents.team import Outbox, Report


class Freshness:
    """``halted``: the robot must not move; ``listening``: its logic must not decide."""

    __slots__ = ("timeout", "listen", "out", "pose_at", "listen_until", "halted_since")

    def __init__(self, timeout: float, listen: float, out: Outbox) -> None:
        self.timeout, self.listen, self.out = timeout, listen, out
        self.pose_at: float | None = None          # my clock when the latest fresh pose arrived
        self.listen_until = -math.inf
        self.halted_since: float | None = None

    @property
    def halted(self) -> bool:
        return self.halted_since is not None

    def listening(self, now: float) -> bool:
        return now < self.listen_until

    def pose(self, now: float, age: float) -> bool:
        """A pose arrives at ``now``, taken ``age`` s ago (0: not known).  True: it is
        fresh, hand it to the robot; False: drop it, too old to steer on."""
        if age > self.timeout:
            self._halt(now, "stale_pose", age=age)
            return False
        self.pose_at = now
        if self.halted_since is not None and now >= self.listen_until:
            self.out.append(Report("resumed", {"after": round(now - self.halted_since, 6)}))
            self.halted_since = None
        return True

    def tick(self, now: float) -> bool:
        """At a tick: has the latest pose grown too old (none since)?  True: a halt begins."""
        if self.pose_at is not None and now - self.pose_at > self.timeout:
            return self._halt(now, "stale_pose", age=now - self.pose_at)
        return False

    def stalled(self, now: float, late: float) -> bool:
        """My loop runs ``late`` s behind the tick that was due (more than ``timeout``).
        True: halted, listening.  Before the first pose nothing drives and nothing is
        held yet: nothing to do."""
        if self.pose_at is None:
            return False
        self.listen_until = max(self.listen_until, now + min(late, self.listen))
        self._halt(now, "late_loop", late=late)
        return True

    def _halt(self, now: float, kind: str, **data: float) -> bool:
        """Halt (reported when it begins, and a stall always); True when it begins now."""
        begins = self.halted_since is None
        if begins:
            self.halted_since = now
        if begins or kind == "late_loop":
            self.out.append(Report(kind, {k: round(v, 6) for k, v in data.items()}))
        return begins
