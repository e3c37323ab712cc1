"""How fast a multi-process run on one machine can go: the CPU it needs at a ``--speed``,
the speed ``formation run --transport zenoh --speed auto`` picks, and the warning when a
speed given needs more CPU than the machine has.

A run over Zenoh is not on a virtual clock: when the processes cannot keep up, the world
falls behind the clock and the robots act on stale poses and silent neighbours (at N = 100
and --speed 1 on 2 cores no formation is agreed).  What a run of N robots in P processes
(the agents and the world) needs, in cores:

    speed x (PER_RUN + PER_ROBOT x N + PER_PROCESS x P)  +  PER_PROCESS_IDLE x P

— the first term is work per sim second (a process's share: every radio message reaches
each process with a robot in range of its sender), the second what a process and its
Zenoh session cost per wall second whatever the speed.  The figures were measured on a
2-core Intel Xeon VM with the gossip protocol of today (docs/zenoh.md, "How fast"): a
protocol that sends less lowers PER_ROBOT, and then ``auto`` is only cautious.  ``auto``
gives the run SHARE of the machine's cores (the rest absorbs bursts and other work) and
never goes faster than real time.
"""

from __future__ import annotations

import math
import os

PER_RUN = 0.2          # core-s per sim s: the world's own work, beside the robots
PER_ROBOT = 0.033      # core-s per sim s per robot (its logic, its messages, its share of the world)
PER_PROCESS = 0.02     # core-s per sim s per process
PER_PROCESS_IDLE = 0.02    # cores per process at any speed (a zenoh session and its links)
SHARE = 0.6            # of the machine's cores, for ``auto``
SLOWEST = 0.05


def cores_needed(n: int, processes: int, speed: float) -> float:
    """For ``n`` robots in ``processes`` processes (the world's included)."""
    return speed * _per_sim_s(n, processes) + PER_PROCESS_IDLE * processes


def _per_sim_s(n: int, processes: int) -> float:
    return PER_RUN + PER_ROBOT * n + PER_PROCESS * processes


def cores() -> int:
    """The cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _round_down(x: float) -> float:
    """Two significant digits, rounded down."""
    scale = 10 ** (math.floor(math.log10(x)) - 1)
    return math.floor(x / scale + 1e-9) * scale


def auto_speed(n: int, processes: int, ncores: int) -> tuple[float, str]:
    """The speed ``auto`` picks for ``n`` robots in ``processes`` agent processes (and the
    world) on ``ncores`` cores, and why, in one line."""
    per_sim_s = _per_sim_s(n, processes + 1)
    sessions = PER_PROCESS_IDLE * (processes + 1)
    budget = SHARE * ncores - sessions
    if budget <= SLOWEST * per_sim_s:
        return SLOWEST, (f"the sessions of {processes + 1} processes alone take about {sessions:.2f} of "
                         f"this machine's {ncores} cores: give fewer --procs")
    speed = min(1.0, _round_down(budget / per_sim_s))
    why = (f"{n} robots in {processes} agent processes need about {per_sim_s:.2f} core-seconds per sim second "
           f"and {sessions:.2f} cores for their sessions (measured on a 2-core Xeon VM, "
           f"docs/zenoh.md); at --speed {speed:g} that is {cores_needed(n, processes + 1, speed):.2f} "
           f"of this machine's {ncores} cores (at most {SHARE:.0%} of them, never faster than real time)")
    return speed, why


def overload(n: int, processes: int, speed: float, ncores: int) -> str | None:
    """A one-line warning when ``speed`` needs more than the machine's cores, else None."""
    need = cores_needed(n, processes + 1, speed)
    if need <= ncores:
        return None
    return (f"at --speed {speed:g}, {n} robots in {processes} agent processes need about {need:.1f} cores and "
            f"this machine has {ncores}: the world and the robots will fall behind the clock "
            f"(--speed auto picks {auto_speed(n, processes, ncores)[0]:g})")
