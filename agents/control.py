"""Driving a unicycle to a point: eqs. 9-10 with potential-field collision avoidance.

Eq. 10 (Carelli, Secchi & Mut): with e the distance to the target and alpha the angle
between the robot's axis and the direction to the target,

    v = gamma tanh(e) cos(alpha),     omega = k_c alpha + gamma tanh(e) sin(alpha) cos(alpha) / e

with gamma = v_max and k_c > 0; e and alpha go to zero (eq. 9's Lyapunov argument).
``length_scale`` L generalises tanh(e) to tanh(e / L) (L = 1 m is the paper's law).

Collision avoidance modifies the *target*, as in Section IV-B: robots that lie in the
way, nearer than the goal, repel it (attractive/repulsive potentials, Velagic et al.),
evaluated over a few candidate headings so that the robot finds the free side instead
of stalling in the potential's local minimum between two robots.  A last safety layer
stops forward motion when another robot is right in front.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

TWO_PI = 2.0 * math.pi
GUARD_STOP = 1.25     # diameters: no forward motion towards a robot this close in front
GUARD_SLOW = 2.2      # diameters: slow down from here
GUARD_TOUCH = 1.1     # diameters: no forward motion that brings a robot this close any closer,
                      # wherever it is ahead (two robots converging side by side, outside the cone)


def wrap(a: float) -> float:
    return (a + math.pi) % TWO_PI - math.pi


def navigate(x: float, y: float, th: float, gx: float, gy: float, gamma: float, k_c: float,
             length_scale: float = 1.0) -> tuple[float, float]:
    """Eq. 10: (v, omega) that drive the robot at (x, y, th) to (gx, gy)."""
    ex, ey = gx - x, gy - y
    e = math.hypot(ex, ey)
    if e < 1e-9:
        return 0.0, 0.0
    alpha = wrap(math.atan2(ey, ex) - th)
    te = gamma * math.tanh(e / length_scale)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return te * ca, k_c * alpha + te * sa * ca / e


def _seg_dist(px: float, py: float, dx: float, dy: float, length: float, ox: float, oy: float) -> float:
    """Distance from (ox, oy) to the segment from (px, py) along unit (dx, dy)."""
    t = (ox - px) * dx + (oy - py) * dy
    t = 0.0 if t < 0.0 else (length if t > length else t)
    return math.hypot(px + t * dx - ox, py + t * dy - oy)


_OFFSETS = [0.0] + [s * k * math.pi / 12 for k in range(1, 13) for s in (-1.0, 1.0)][:-1]
_HEADINGS = [(off, math.cos(off)) for off in _OFFSETS]      # (turn, its progress score)
_TURNS = frozenset(_OFFSETS)
assert all(a[1] >= b[1] for a, b in zip(_HEADINGS, _HEADINGS[1:]))    # detour() relies on the order


STICK = 0.1           # score: the turn chosen last time stays unless another beats it by this


def detour(x: float, y: float, gx: float, gy: float, others: list[tuple[float, float]],
           diameter: float, influence: float, prefer: float | None = None) -> tuple[float, float, float | None]:
    """The modified target: attraction to the goal plus repulsion from robots in the way,
    and the turn off the goal direction it took (None: the way is clear).

    Only robots nearer than the goal count (a neighbour standing beside the goal must not
    push the robot off it).  If one of them comes within ``influence`` of the straight
    look-ahead segment, candidate headings around the goal direction are scored by
    progress (cos of the turn) minus the repulsive potential (1/d - 1/rho0)^2 summed along
    each heading's segment, and the target is moved onto the best heading at the goal's
    distance.  Candidates are tried right-first, so two robots meeting head-on both turn
    to their right and pass.  ``prefer``, the turn taken last time, scores STICK more:
    without it a robot facing a wall of robots with two ways round, nearly as good, took
    one and then the other at every camera frame, and stood there for ever.  (The
    segment distance of ``_seg_dist`` is written out in the loop over headings: this runs
    for every robot in the way at the camera rate.)"""
    ex, ey = gx - x, gy - y
    e = math.hypot(ex, ey)
    if e < 1e-9:
        return gx, gy, None
    ux, uy = ex / e, ey / e
    look = min(e, 2.0 * influence)
    hypot = math.hypot
    reach = min(e + 0.5 * diameter, look + influence)
    near = [(ox, oy, ox - x, oy - y) for ox, oy in others if hypot(ox - x, oy - y) < reach]
    if not near or all(_seg_dist(x, y, ux, uy, look, ox, oy) >= influence for ox, oy, _, _ in near):
        return gx, gy, None
    theta_g = math.atan2(uy, ux)
    best, best_score, best_off = (ux, uy), -math.inf, None
    floor = 0.5 * diameter
    cos, sin = math.cos, math.sin
    # the turn taken last time first, with its bonus; then the others in order of |turn|
    first = ((prefer, cos(prefer) + STICK),) if prefer is not None and prefer in _TURNS else ()
    for off, score in (*first, *_HEADINGS):
        # after the first, the headings come in order of |turn|, so their progress
        # cos(turn) never grows, and repulsion only lowers a score: once progress alone
        # cannot beat the best score, no later heading can (the same choice as scoring them all)
        if score <= best_score + 1e-12:
            break
        if off == prefer and best_off is not None:
            continue                        # scored first
        dx, dy = cos(theta_g + off), sin(theta_g + off)
        for ox, oy, rx, ry in near:
            t = rx * dx + ry * dy
            t = 0.0 if t < 0.0 else (look if t > look else t)
            d = hypot(x + t * dx - ox, y + t * dy - oy)
            if d < influence:
                d = max(d - floor, 1e-3)
                rep = 1.0 / d - 1.0 / (influence - floor)
                score -= 0.02 * rep * rep
                if score <= best_score + 1e-12:
                    break                   # this heading has lost already
        if score > best_score + 1e-12:
            best, best_score, best_off = (dx, dy), score, off
    return x + e * best[0], y + e * best[1], best_off


def guard(v: float, x: float, y: float, th: float, others: list[tuple[float, float]],
          diameter: float, touch: float = GUARD_TOUCH, cone: bool = True) -> float:
    """Scale v down to zero as another robot gets close in the direction of travel
    (``touch``: diameters within which no motion may close a gap, wherever ahead;
    without ``cone``, only that: no slowing for robots in the front cone)."""
    if v == 0.0:
        return v
    hx, hy = math.cos(th), math.sin(th)
    if v < 0:
        hx, hy = -hx, -hy
    scale = 1.0
    stop, slow, touch = GUARD_STOP * diameter, GUARD_SLOW * diameter, touch * diameter
    for ox, oy in others:
        dx, dy = ox - x, oy - y
        d = math.hypot(dx, dy)
        if d >= slow or d < 1e-9:
            continue
        ahead = (dx * hx + dy * hy) / d
        if d < touch and ahead > 0.0:           # moving forward would close the gap
            return 0.0
        if ahead < 0.6 or not cone:             # not in the front cone (about +-53 deg)
            continue
        scale = min(scale, max(0.0, (d - stop) / (slow - stop)))
    return v * scale


def drive(x: float, y: float, th: float, gx: float, gy: float, others: list[tuple[float, float]],
          diameter: float, gamma: float, k_c: float, length_scale: float = 1.0, turn: float | None = None,
          touch: float = GUARD_TOUCH) -> tuple[float, float, float | None]:
    """One frame of driving the robot at (x, y, th) to (gx, gy) past the robots in
    ``others``: the goal moved round them (``detour``, influence 3 diameters; ``turn``, the
    turn it took last frame), eq. 10 to it (``navigate``), and the ``guard``.  Returns
    (v, omega, the turn taken)."""
    tx, ty, turn = detour(x, y, gx, gy, others, diameter, 3.0 * diameter, turn)
    v, w = navigate(x, y, th, tx, ty, gamma, k_c, length_scale)
    return guard(v, x, y, th, others, diameter, touch), w, turn


def toward(pos: tuple[float, float], at: tuple[float, float], keep: float) -> tuple[float, float]:
    """Where to stand to be ``keep`` from ``at``, coming from ``pos`` (``pos`` itself if
    already that near)."""
    dx, dy = pos[0] - at[0], pos[1] - at[1]
    d = math.hypot(dx, dy)
    if d <= keep:
        return pos
    return at[0] + dx * keep / d, at[1] + dy * keep / d


def surplus_goal(x: float, y: float, targets: list[tuple[float, float]], centre: tuple[float, float],
                 clearance: float, keep: float, iterations: int = 60,
                 standing: Sequence[tuple[float, float]] = (), room: float = 0.0) -> tuple[float, float]:
    """Where a robot without a role should stand (Section III, N > M): at least
    ``clearance`` from every target point (repulsion) and no farther than ``keep`` from
    the formation's centre (attraction, so that it stays connected).

    The forces are followed downhill from the robot's position; where they cancel short
    of the clearance (a robot inside a ring of targets), or where the spot is taken —
    less than ``room`` from a robot ``standing`` still there (another robot without a
    role that came first: waiting for it to leave would wait for ever) —, the nearest
    clear and free point on the circles of radius ``clearance`` around the targets is
    taken instead."""
    px, py = x, y
    step = 0.25 * clearance
    for _ in range(iterations):
        fx = fy = 0.0
        for tx, ty in targets:
            dx, dy = px - tx, py - ty
            d = math.hypot(dx, dy)
            if d < clearance:
                if d < 1e-9:          # on the point itself: push away from the centre
                    dx, dy = tx - centre[0], ty - centre[1]
                    n = math.hypot(dx, dy)
                    dx, dy, d = (dx / n, dy / n, 0.0) if n > 1e-9 else (1.0, 0.0, 0.0)
                    fx += dx
                    fy += dy
                    continue
                fx += (clearance - d) / clearance * dx / d
                fy += (clearance - d) / clearance * dy / d
        cx, cy = centre[0] - px, centre[1] - py
        dc = math.hypot(cx, cy)
        if dc > keep:
            fx += (dc - keep) / keep * cx / dc
            fy += (dc - keep) / keep * cy / dc
        n = math.hypot(fx, fy)
        if n < 1e-4:
            break
        s = min(step, n * clearance)
        px += s * fx / n
        py += s * fy / n
    if _clear(px, py, targets, clearance * 0.999) and _clear(px, py, standing, room):
        return px, py
    best, best_d = (px, py), math.inf
    for free in (True, False):            # a free spot; none (a crowd): a clear one
        for tx, ty in targets:
            for k in range(24):
                a = k * TWO_PI / 24
                qx, qy = tx + 1.02 * clearance * math.cos(a), ty + 1.02 * clearance * math.sin(a)
                if not _clear(qx, qy, targets, clearance) or (free and not _clear(qx, qy, standing, room)) \
                        or math.hypot(qx - centre[0], qy - centre[1]) > keep + clearance:
                    continue
                d = math.hypot(qx - x, qy - y)
                if d < best_d:
                    best, best_d = (qx, qy), d
        if best_d < math.inf:
            break
    return best


def _clear(px: float, py: float, targets: Sequence[tuple[float, float]], clearance: float) -> bool:
    return all(math.hypot(px - tx, py - ty) >= clearance for tx, ty in targets)
