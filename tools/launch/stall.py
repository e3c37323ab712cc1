"""A stalled robot process, in process: a ``[[faults]]`` stall on the virtual clock.

Over Zenoh a stall is SIGSTOP / SIGCONT of the robot's agent process (tools/launch/spawn.py).
Here it is what that does to the robot's actor, and nothing else:

* its code does not run: its ticker's timer is taken off the loop and put back, still
  due when it was due, at the continue — so it fires at once, long overdue, as a
  stopped process's timers do;
* it reads nothing: its inbox holds what arrives (``Inbox.hold``) — poses, topology,
  its neighbours' broadcasts and requests — in order, as the in-memory bus delivers it
  (the inbox is unbounded, as the bus's always is; range and the network model apply
  when a message goes on the air, as ever), and hands the backlog over at the continue;
* it sends nothing: no command, no broadcast, no report.  Its body, in the world, holds
  the last command for ``command_timeout`` and is then stopped, as the world stops any
  robot it no longer hears (a real robot's motor controller does the same).

The world and every other robot go on.  Continued, the robot finds its loop late
(agents/freshness.py: ``late_loop``, then it halts and listens before it decides again),
with its old incarnation, its old board line and whatever role it held.  The world
records ``fault`` events ``stall`` and ``stall_end``.  All on the virtual clock with no
random draw: a seed gives one trace.
"""

from __future__ import annotations

import asyncio

from formation.agents.actor import Actor


class Stall:
    """One robot's actor, stopped (``begin``) and continued (``end``)."""

    def __init__(self, actor: Actor) -> None:
        self.actor = actor
        self.due: float | None = None      # when the ticker was due as the stall began

    def begin(self) -> None:
        a = self.actor
        a.inbox.hold()
        ticker = a._ticker
        if ticker is not None and not ticker.cancelled():
            self.due = ticker.when()
            ticker.cancel()
            a._ticker = None

    def end(self) -> None:
        a = self.actor
        if a.stopped or a.inbox.closed:
            return
        loop = asyncio.get_running_loop()
        a.inbox.release()
        if self.due is not None:
            a._ticker = loop.call_at(max(self.due, loop.time()), a._tick_step)
            self.due = None
