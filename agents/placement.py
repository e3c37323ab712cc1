"""Where the formation goes: translation (centroid) and rotation (first PCA axis).

The robots agree on the centroid of their positions and on the first principal axis q1
of their covariance by the decentralised power method of eqs. 7-8: with y_i = x_i - xbar,

    q(n+1) = avg_i y_i (y_i . q(n)) / || avg_i y_i (y_i . q(n)) ||

where each average is one run of average consensus (agents/consensus.py).  The template
is then rotated so that its own principal axis lies along q1 and translated so that its
centroid lies on the robots' centroid (Section IV-A).

A principal axis is a line, not a direction: q and -q both answer.  Every robot must
break the tie the same way, so axes are brought to a canonical sign.  A template whose
second moments are isotropic (a circle, an X; within 0.1 %) has no axis; its reference direction is
then the direction of its first point that is not at the centroid — any fixed rule will
do, as long as every robot applies the same one.
"""

from __future__ import annotations

import math

import numpy as np

from formation.agents.assignment import min_sq_assignment
from formation.agents.memo import remember

Q0 = (1.0, 0.0)     # every robot starts the power method from the same vector


def canonical(qx: float, qy: float) -> tuple[float, float]:
    """Unit vector with the sign fixed: x-component positive (y if x is ~0)."""
    n = math.hypot(qx, qy)
    if n == 0.0:
        return Q0
    qx, qy = qx / n, qy / n
    if qx < -1e-12 or (abs(qx) <= 1e-12 and qy < 0):
        qx, qy = -qx, -qy
    return qx, qy


def power_input(x: float, y: float, cx: float, cy: float, q: tuple[float, float]) -> list[float]:
    """Robot i's term of eq. 8: y_i (y_i . q) with y_i = x_i - xbar."""
    yx, yy = x - cx, y - cy
    p = yx * q[0] + yy * q[1]
    return [yx * p, yy * p]


def power_step(avg: list[float], q: tuple[float, float]) -> tuple[float, float]:
    """Eq. 7 from the agreed average of eq. 8's terms; keeps q if the average vanishes."""
    n = math.hypot(avg[0], avg[1])
    if n < 1e-15:
        return q
    return avg[0] / n, avg[1] / n


def angle_between_lines(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Angle between the lines along a and b, in [0, pi/2]."""
    c = abs(a[0] * b[0] + a[1] * b[1]) / max(math.hypot(*a) * math.hypot(*b), 1e-300)
    return math.acos(min(1.0, c))


def moments_input(x: float, y: float) -> list[float]:
    """Robot i's values for direct consensus on first and second moments."""
    return [x, y, x * x, x * y, y * y]


def axis_from_moments(avg: list[float]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Centroid and first principal axis from averaged [x, y, xx, xy, yy]."""
    cx, cy = avg[0], avg[1]
    cov = np.array([[avg[2] - cx * cx, avg[3] - cx * cy], [avg[3] - cx * cy, avg[4] - cy * cy]])
    return (cx, cy), principal_axis_of(cov)


def moments_axis(avg: list[float]) -> tuple[float, float]:
    """The first principal axis of averaged [x, y, xx, xy, yy], in plain floats (the same
    bits on every processor: no LAPACK): half the angle of (xx - yy, 2 xy) about the mean."""
    cx, cy = avg[0], avg[1]
    sxx, sxy, syy = avg[2] - cx * cx, avg[3] - cx * cy, avg[4] - cy * cy
    half = 0.5 * math.atan2(2.0 * sxy, sxx - syy)
    return canonical(math.cos(half), math.sin(half))


def principal_axis_of(cov: np.ndarray) -> tuple[float, float]:
    w, v = np.linalg.eigh(cov)
    return canonical(float(v[0, 1]), float(v[1, 1]))


def principal_axis(points: np.ndarray) -> tuple[float, float]:
    """First PCA axis of a point set, computed directly (for tests and templates)."""
    p = np.asarray(points, dtype=float)
    y = p - p.mean(0)
    return principal_axis_of(y.T @ y / len(p))


def template_frame(points: list[list[float]]) -> tuple[tuple[float, float], tuple[float, float]]:
    """Centroid and reference direction of a template (see the module docstring)."""
    p = np.asarray(points, dtype=float)
    c = p.mean(0)
    y = p - c
    cov = y.T @ y / len(p)
    w = np.linalg.eigvalsh(cov)
    if len(p) >= 2 and w[1] - w[0] > 1e-3 * max(w[1], 1e-12):
        return (float(c[0]), float(c[1])), principal_axis_of(cov)
    for d in y:
        if math.hypot(d[0], d[1]) > 1e-9:
            return (float(c[0]), float(c[1])), (float(d[0] / math.hypot(*d)), float(d[1] / math.hypot(*d)))
    return (float(c[0]), float(c[1])), Q0


def place(points: list[list[float]], centre: tuple[float, float],
          axis: tuple[float, float]) -> list[tuple[float, float]]:
    """The template's points in the world: template reference direction turned onto
    ``axis`` (as given: q and -q give the two mirror-turned placements; the paper's
    placement passes a canonical axis), template centroid on ``centre``."""
    (tcx, tcy), (tax, tay) = template_frame(points)
    th = math.atan2(axis[1], axis[0]) - math.atan2(tay, tax)
    c, s = math.cos(th), math.sin(th)
    return [(centre[0] + c * (px - tcx) - s * (py - tcy), centre[1] + s * (px - tcx) + c * (py - tcy))
            for px, py in points]


def rotation_of(points: list[list[float]], axis: tuple[float, float]) -> float:
    """theta_f of eq. 2 for this template and placement axis, rad."""
    (_, _), (tax, tay) = template_frame(points)
    return math.atan2(axis[1], axis[0]) - math.atan2(tay, tax)


# ---------------------------------------------------------------------- candidates
# The paper's placement (centroid of all robots, first PCA axis) is cheap but can be far
# from the best: the axis is a line, so half the time the template is turned the costly
# way round; a template with no axis of its own (circle, X) gets an arbitrary turn; with
# surplus robots the centroid of all of them is the wrong centre.  The team can do
# better with one more consensus round: K candidate turns of the agreed axis, and for
# each, every robot's share of its cost — its squared distance to the point its local
# Hungarian gives it, whether it got one, and its displacement from that point.  The
# averages give each candidate's cost per robot, and the mean displacement of the
# robots that hold a point, which is the translation that makes that cost least (one
# step of the alternation in the centralised optimum).  Every robot then picks the
# cheapest candidate, shifted.

def candidate_axis(axis: tuple[float, float], k: int, count: int) -> tuple[float, float]:
    """The k-th of ``count`` candidate turns of ``axis`` (k = 0 is the axis itself)."""
    a = math.atan2(axis[1], axis[0]) + 2.0 * math.pi * k / count
    return math.cos(a), math.sin(a)


SHARE = 8           # values per candidate in a robot's share


def candidate_shares(me: int, positions: dict[int, tuple[float, float]], points: list[list[float]],
                     centre: tuple[float, float], axis: tuple[float, float], count: int) -> list[float]:
    """Robot ``me``'s share of each candidate's cost, ``SHARE`` values per candidate:
    [d^2, holds, tx, ty, x, y, t.x, t x x] with t its point and x its position, both
    relative to ``centre`` (all 0 when its local Hungarian leaves it without a point)."""
    ids = sorted(positions)
    mine = ids.index(me)
    p = np.array([positions[i] for i in ids], dtype=float)
    x, y = p[mine, 0] - centre[0], p[mine, 1] - centre[1]
    out: list[float] = []
    for k in range(count):
        t = np.array(place(points, centre, candidate_axis(axis, k, count)), dtype=float)
        rows, cols, _ = min_sq_assignment(p, t)
        hit = np.flatnonzero(rows == mine)
        if hit.size:
            c = int(cols[hit[0]])
            tx, ty = float(t[c, 0] - centre[0]), float(t[c, 1] - centre[1])
            out.extend([(x - tx) ** 2 + (y - ty) ** 2, 1.0, tx, ty, x, y, tx * x + ty * y, tx * y - ty * x])
        else:
            out.extend([0.0] * SHARE)
    return out


_FIT_MEMO: dict[tuple, tuple[int, tuple[float, float], tuple[float, float], float]] = {}
_MEMO_MAX = 64


def fit_candidates(positions: dict[int, tuple[float, float]], points: list[list[float]],
                   centre: tuple[float, float], axis: tuple[float, float], count: int,
                   rounds: int = 10) -> tuple[int, tuple[float, float], tuple[float, float], float]:
    """With the whole team in view (``view = "team"``), a robot chooses alone: for each of
    ``count`` turns of ``axis``, alternate the optimal assignment of the robots to the
    placed points and the best rigid fit of those points onto the robots holding them
    (Kabsch: turn by atan2(cross, dot) of the centred pairs, then centroid onto centroid),
    until the assignment stops changing — each step lowers the cost, as in the centralised
    optimum (tools/study/optimum.py) — and take the cheapest: (k, centre, axis, cost in m^2).
    With surplus robots the fit moves the template off the centroid of all of them onto
    the robots that hold a point.  A pure function of its arguments, memoised: robots of
    one process with the same view compute it once."""
    memo_key = (tuple(sorted(positions.items())), tuple(map(tuple, points)), centre, axis, count, rounds)
    got = _FIT_MEMO.get(memo_key)
    if got is not None:
        return got
    x = np.array([positions[i] for i in sorted(positions)], dtype=float)

    def assign(c: tuple[float, float], a: tuple[float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The points placed at (c, a), the optimal assignment to them and its cost."""
        t = np.array(place(points, c, a), dtype=float)
        return (t, *min_sq_assignment(x, t))

    best: tuple[int, tuple[float, float], tuple[float, float], float] | None = None
    for k in range(count):
        c = (float(centre[0]), float(centre[1]))
        a = candidate_axis(axis, k, count)
        prev = None
        for _ in range(rounds):
            t, rows, cols, _ = assign(c, a)
            step = (rows.tobytes(), cols.tobytes())
            if step == prev:
                break
            prev = step
            xs, ts = x[rows], t[cols]
            xm, tm = xs.mean(0), ts.mean(0)
            dx, dt = xs - xm, ts - tm
            dot = float((dt * dx).sum())
            cross = float((dt[:, 0] * dx[:, 1] - dt[:, 1] * dx[:, 0]).sum())
            turn = math.atan2(cross, dot) if abs(cross) + abs(dot) > 1e-15 else 0.0
            # (turned in plain floats: numpy's 2 x 2 products go through the BLAS, whose
            # kernels, chosen per processor, round differently)
            cs, sn = math.cos(turn), math.sin(turn)
            ux, uy = c[0] - float(tm[0]), c[1] - float(tm[1])
            c = (cs * ux - sn * uy + float(xm[0]), sn * ux + cs * uy + float(xm[1]))
            a = (cs * a[0] - sn * a[1], sn * a[0] + cs * a[1])
        cost = assign(c, a)[3]
        if best is None or cost < best[3] - 1e-12:
            best = (k, c, a, cost)
    assert best is not None
    return remember(_FIT_MEMO, memo_key, best, _MEMO_MAX)


def choose_candidate(avg: list[float], centre: tuple[float, float], axis: tuple[float, float],
                     count: int, surplus: bool = True) -> tuple[int, tuple[float, float], tuple[float, float], float]:
    """From the team's averaged shares: (k, centre, axis, cost per robot) of the cheapest
    candidate after the best rigid fit of its points onto the robots that hold them —
    Kabsch from the averaged sums: turn by atan2(cross, dot) of the centred pairs, then
    shift the points' centroid onto the robots'.  Every average is a sum over the robots
    divided by N, so ratios and the comparison between candidates need no N.

    ``surplus``: more robots than points.  Without, every robot holds a point and the
    agreed centroid is already the best translation for any turn: the held pairs'
    centroids are taken as exactly the centre (the shares' own, from local Hungarians
    that see only neighbours, may pick a point twice and miss another)."""
    best: tuple[float, int, float, tuple[float, float]] | None = None
    for k in range(count):
        d2, h, tx, ty, x, y, dot, cross = avg[SHARE * k: SHARE * k + SHARE]
        if h <= 1e-9:
            continue
        if not surplus:
            tx = ty = x = y = 0.0
        # centred on the held pairs' own centroids (per robot: sums / N)
        dot_c = dot - (tx * x + ty * y) / h
        cross_c = cross - (tx * y - ty * x) / h
        turn = math.atan2(cross_c, dot_c) if abs(cross_c) + abs(dot_c) > 1e-15 else 0.0
        # the cost falls by 2 (|H| - dot_c) for the turn and by |mean(x) - mean(t)|^2 h for the shift
        mx, my = (x - tx) / h, (y - ty) / h
        score = d2 - 2.0 * (math.hypot(cross_c, dot_c) - dot_c) - h * (mx * mx + my * my)
        if best is None or score < best[0] - 1e-12:
            c, s = math.cos(turn), math.sin(turn)
            # points p -> R (p - tbar) + xbar, tbar = mean of held t: the template centroid
            # (at centre + 0) goes to centre + xbar - R tbar
            tbx, tby = tx / h, ty / h
            shift = (x / h - (c * tbx - s * tby), y / h - (s * tbx + c * tby))
            best = (score, k, turn, shift)
    if best is None:
        return 0, centre, axis, math.inf
    score, k, turn, (sx, sy) = best
    ax = candidate_axis(axis, k, count)
    a = math.atan2(ax[1], ax[0]) + turn
    return k, (centre[0] + sx, centre[1] + sy), (math.cos(a), math.sin(a)), score
