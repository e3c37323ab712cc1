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
    """The template's points in the world: template axis turned onto ``axis`` (canonical
    sign), template centroid on ``centre``."""
    (tcx, tcy), (tax, tay) = template_frame(points)
    ax, ay = canonical(*axis)
    th = math.atan2(ay, ax) - math.atan2(tay, tax)
    c, s = math.cos(th), math.sin(th)
    return [(centre[0] + c * (px - tcx) - s * (py - tcy), centre[1] + s * (px - tcx) + c * (py - tcy))
            for px, py in points]


def rotation_of(points: list[list[float]], axis: tuple[float, float]) -> float:
    """theta_f of eq. 2 for this template and agreed axis, rad."""
    (_, _), (tax, tay) = template_frame(points)
    ax, ay = canonical(*axis)
    return math.atan2(ay, ax) - math.atan2(tay, tax)
