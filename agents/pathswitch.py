"""Switching formations while following a path: who goes where, and how the offsets move.  Pure.

A path formation is a list of offsets [along, lateral] in the path frame, one per role.

*Roles.*  The first formation's roles come from where the robots start: the assignment
of least summed squared distance in the path frame from the starts to the places
(``first_role``: Hungarian, over the starts the team board gathers — agents/starts.py;
agents/path_robot.py says how long a robot waits for them and what it does without
them).  At each switch the roles are mapped to the next formation's by the assignment of
least summed squared displacement in the path frame (Hungarian).  Every robot computes
the same map from the formations alone, so no negotiation is needed.  With that
assignment, synchronised straight-line motions between two formations whose points are
at least 2 sqrt(2) radii apart do not collide (Turpin, Michael & Kumar, "CAPT", IJRR
2014) — which is how the offsets move:

*Offsets.*  From the old offset to the new one along a straight line in the path frame,
with the quintic smoothstep 10 t^3 - 15 t^4 + 6 t^5 over ``transition`` seconds, the
same clock for every robot (the switch instant travels with the messages): velocity
and acceleration start and end at zero, so eqs. 15-17 get smooth feed-forward.  The
along offsets change the desired spacings s_dij = a_i - a_j of eq. 17 with them.

*Repulsion* (the paper: "attractive and repulsive forces ... modify the reference
position").  A safety layer on top: a neighbour closer than ``reach`` to the robot's
reference point pushes the reference away, (1 - d/reach)^2 scaled; the push is low-pass
filtered so that its rate is known (and fed forward), and relaxes back to zero — the
attraction to the planned offset — once the neighbour is clear.  With the planned
motions above it stays idle unless tracking goes badly wrong.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from formation.agents.assignment import local_hungarian, min_sq_assignment
from formation.agents.pathfollow import Offset

Offsets = Sequence[Sequence[float]]


def smoothstep(tau: float) -> tuple[float, float, float]:
    """The quintic blend phi(tau) on [0, 1] and its first two derivatives (per unit tau)."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    t2 = tau * tau
    return (t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2),
            30.0 * t2 * (1.0 - tau) ** 2,
            60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau))


def blend(old: Sequence[float], new: Sequence[float], elapsed: float, duration: float) -> Offset:
    """The offset ``elapsed`` seconds into a move from ``old`` to ``new`` taking ``duration``."""
    if duration <= 0.0:
        return Offset(float(new[0]), float(new[1]))
    phi, dphi, ddphi = smoothstep(elapsed / duration)
    da, dl = new[0] - old[0], new[1] - old[1]
    r1, r2 = dphi / duration, ddphi / (duration * duration)
    return Offset(old[0] + phi * da, old[1] + phi * dl, r1 * da, r1 * dl, r2 * da, r2 * dl)


def role_maps(formations: Sequence[Offsets]) -> list[list[int]]:
    """roles[k][i]: the role robot i holds in formation k (identity in formation 0, then
    least squared displacement in the path frame from one formation to the next)."""
    if not formations:
        return []
    n = len(formations[0])
    roles = [list(range(n))]
    for prev, nxt in zip(formations, formations[1:]):
        a = np.asarray(prev, dtype=float)
        b = np.asarray(nxt, dtype=float)
        rows, cols, _ = min_sq_assignment(a, b)
        to = dict(zip(rows.tolist(), cols.tolist()))
        roles.append([int(to[r]) for r in roles[-1]])
    return roles


def first_role(me: int, starts: dict[int, tuple[float, float]], offsets: Offsets,
               held: dict[int, int] | None = None) -> int | None:
    """My role in the first formation: the assignment of least summed squared distance
    from the robots' starts — (along, lateral) in the path frame, by robot id — to the
    formation's places, the roles in ``held`` (robot -> role: robots that already stand
    on their places) left to their holders.  The places sit at the formation centre the
    starts imply (their mean along, less the places' mean along offset: where the
    coordination of eq. 17 takes the team); the Hungarian is memoised on its inputs
    (agents/assignment.py), so robots with one view solve it once, on the same floats.
    None: I am left out (more robots than places free)."""
    held = {r: k for r, k in (held or {}).items() if r != me and r in starts}
    taken = set(held.values())
    free = [k for k in range(len(offsets)) if k not in taken]
    robots = {i: p for i, p in starts.items() if i not in held}
    if not free or me not in robots:
        return None
    shift = sum(p[0] for p in robots.values()) / len(robots) - sum(float(offsets[k][0]) for k in free) / len(free)
    role = local_hungarian(me, robots, [(float(offsets[k][0]) + shift, float(offsets[k][1])) for k in free])
    return None if role is None else free[role]


def min_separation_of_plan(old: Offsets, new: Offsets, steps: int = 200) -> float:
    """Smallest path-frame distance between any two robots during a synchronised move."""
    a = np.asarray(old, dtype=float)
    b = np.asarray(new, dtype=float)
    best = math.inf
    for tau in np.linspace(0.0, 1.0, steps + 1):
        p = a + smoothstep(float(tau))[0] * (b - a)
        d = np.linalg.norm(p[:, None] - p[None], axis=-1)[np.triu_indices(len(p), 1)]
        if len(d):
            best = min(best, float(d.min()))
    return best


class Repulsion:
    """The low-pass filtered push on a robot's reference point, in the path frame."""

    __slots__ = ("along", "lateral", "reach", "tau", "gain")

    def __init__(self, reach: float, tau: float = 0.5, gain: float = 1.0) -> None:
        self.along = 0.0          # m
        self.lateral = 0.0        # m
        self.reach = reach        # m: neighbours farther from the reference point than this do not push
        self.tau = tau            # s: time constant of the filter
        self.gain = gain          # push at zero distance, in units of reach

    def target(self, rx: float, ry: float, tx: float, ty: float,
               others: Sequence[tuple[float, float]]) -> tuple[float, float]:
        """The push (along, lateral) that neighbours at ``others`` exert on the
        reference point (rx, ry), the path's unit tangent there being (tx, ty)."""
        pa = pl = 0.0
        reach = self.reach
        for ox, oy in others:
            dx, dy = rx - ox, ry - oy
            d = math.hypot(dx, dy)
            if d >= reach:
                continue
            if d < 1e-9:
                dx, dy, d = -ty, tx, 1.0          # on top of it: push left
            mag = self.gain * reach * (1.0 - d / reach) ** 2
            ux, uy = dx / d, dy / d
            pa += mag * (ux * tx + uy * ty)
            pl += mag * (-ux * ty + uy * tx)
        return pa, pl

    def step(self, dt: float, target: tuple[float, float]) -> tuple[float, float]:
        """Advance the filter by dt towards ``target``; return the push's rate (m/s)."""
        ra = (target[0] - self.along) / self.tau
        rl = (target[1] - self.lateral) / self.tau
        k = min(1.0, dt / self.tau)
        self.along += k * (target[0] - self.along)
        self.lateral += k * (target[1] - self.lateral)
        return ra, rl

    @property
    def idle(self) -> bool:
        return abs(self.along) < 1e-9 and abs(self.lateral) < 1e-9
