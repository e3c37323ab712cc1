"""C² reference paths parametrised by arc length (the paper's Section V).

A path is built from any regular parametric curve r(u) — a natural cubic spline through
waypoints (chord-length parameter), a sine, a figure-eight — and then *resampled by arc
length*: the curve's arc length is integrated exactly (5-point Gauss-Legendre on a fine
grid of u), points are taken every ``knot`` metres of arc length, and a clamped cubic
spline in s is put through them.  The result is C² in s (a cubic spline), its parameter
is arc length to ~1e-7 relative, and one evaluation is a segment index and a Horner
step in plain floats — cheap enough for every control step.

Everything a controller needs comes from one evaluation: point, unit tangent, heading
psi, signed curvature kappa (left turn positive) and its derivative dkappa/ds.  The
normal n = (-sin psi, cos psi) points to the left of the direction of travel.

Pure: no I/O, no clock, imports nothing from the project.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np

KNOT = 0.02           # m of arc length between the resampled spline's knots
_GL_X, _GL_W = np.polynomial.legendre.leggauss(5)


class Frame(NamedTuple):
    """The path at one arc length: point, unit tangent, curvature and its rate."""

    x: float              # m
    y: float              # m
    tx: float             # unit tangent (direction of travel)
    ty: float
    kappa: float          # 1/m, signed, left turn positive
    dkappa: float         # 1/m², d kappa / d s

    @property
    def psi(self) -> float:
        return math.atan2(self.ty, self.tx)


Curve = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]   # u -> (r(u) (K x 2), r'(u) (K x 2))


class Path:
    """A C² planar path s -> (x, y), s in [0, length] metres of arc length.

    Before its start it runs on as its tangent line there (s < 0: a run-up, curvature
    0), so that a robot starting behind the path, or one whose place is behind the
    formation's centre at the start, has a reference that moves with its s; past the
    end it stays at the end point."""

    def __init__(self, curve: Curve, u0: float, u1: float, knot: float = KNOT) -> None:
        if not (math.isfinite(u0) and math.isfinite(u1) and u1 > u0):
            raise ValueError("path: empty parameter range")
        # arc length of the base curve on a fine grid of u, exact to rounding
        n = 4096
        u = np.linspace(u0, u1, n + 1)
        s_nodes = np.concatenate([[0.0], np.cumsum(_arc(curve, u[:-1], u[1:]))])
        total = float(s_nodes[-1])
        if not total > 1e-6:
            raise ValueError("path: zero length")
        speed = np.linalg.norm(curve(u)[1], axis=1)
        if speed.min() < 1e-9 * max(1.0, speed.max()):
            raise ValueError("path: the curve stops (zero tangent): not a regular curve")
        k = max(2, math.ceil(total / knot))
        s_knots = np.linspace(0.0, total, k + 1)
        # invert s(u): linear guess in the table, then Newton on the exact integral
        idx = np.clip(np.searchsorted(s_nodes, s_knots, side="right") - 1, 0, n - 1)
        ua, sa = u[idx], s_nodes[idx]
        uk = ua + (s_knots - sa) / np.maximum(speed[idx], 1e-12)
        for _ in range(4):
            err = sa + _arc(curve, ua, uk) - s_knots
            uk = uk - err / np.linalg.norm(curve(uk)[1], axis=1)
        uk[0], uk[-1] = u0, u1
        pts, d = curve(uk)
        t0 = d[0] / np.linalg.norm(d[0])
        t1 = d[-1] / np.linalg.norm(d[-1])
        from scipy.interpolate import CubicSpline  # only where a path is built

        spline = CubicSpline(s_knots, pts, bc_type=((1, t0), (1, t1)))
        self.length = total
        self.h = total / k
        self.n_seg = k
        self._c = spline.c                      # (4, k, 2): cubic coefficients per segment
        # plain-float copies for scalar evaluation: per segment (x3, x2, x1, x0, y3, y2, y1, y0)
        self._seg = [tuple(float(v) for v in (*self._c[:, i, 0], *self._c[:, i, 1])) for i in range(k)]
        self._knots_xy = pts
        self._start = self.frame(0.0)

    # ---------------------------------------------------------------- construction
    @classmethod
    def through(cls, waypoints: Sequence[Sequence[float]], knot: float = KNOT) -> Path:
        """A natural cubic spline through the waypoints (chord-length parameter)."""
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 2 or len(w) < 2:
            raise ValueError("path: waypoints must be at least two [x, y] points")
        chord = np.linalg.norm(np.diff(w, axis=0), axis=1)
        if (chord < 1e-6).any():
            raise ValueError("path: two consecutive waypoints coincide")
        u = np.concatenate([[0.0], np.cumsum(chord)])
        from scipy.interpolate import CubicSpline  # only where a path is built

        base = CubicSpline(u, w, bc_type="natural")
        d1 = base.derivative()

        def curve(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            q = np.asarray(q, dtype=float)
            return base(q), d1(q)

        return cls(curve, 0.0, float(u[-1]), knot)

    @classmethod
    def sine(cls, amplitude: float, wavelength: float, length: float, origin: Sequence[float] = (0.0, 0.0),
             heading: float = 0.0, knot: float = KNOT) -> Path:
        """y = A sin(2 pi x / lambda) for x in [0, length], then rotated by ``heading`` and
        moved to ``origin``."""
        if not wavelength > 0 or not length > 0:
            raise ValueError("path: a sine needs wavelength > 0 and length > 0")
        k = 2.0 * math.pi / wavelength

        def local(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            q = np.asarray(q, dtype=float)
            r = np.column_stack([q, amplitude * np.sin(k * q)])
            d = np.column_stack([np.ones_like(q), amplitude * k * np.cos(k * q)])
            return r, d

        return cls(_placed(local, origin, heading), 0.0, float(length), knot)

    @classmethod
    def figure8(cls, size: float, laps: float = 1.0, origin: Sequence[float] = (0.0, 0.0),
                heading: float = 0.0, knot: float = KNOT) -> Path:
        """The lemniscate of Gerono x = a sin u, y = a sin u cos u, u from 0 over ``laps``
        turns: a figure-eight of half-width ``size`` through ``origin``, where it crosses
        itself (so a closest-point projection without a hint is ambiguous there)."""
        if not size > 0 or not laps > 0:
            raise ValueError("path: a figure-eight needs size > 0 and laps > 0")
        a = float(size)

        def local(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            q = np.asarray(q, dtype=float)
            r = np.column_stack([a * np.sin(q), a * np.sin(q) * np.cos(q)])
            d = np.column_stack([a * np.cos(q), a * np.cos(2.0 * q)])
            return r, d

        return cls(_placed(local, origin, heading), 0.0, 2.0 * math.pi * laps, knot)

    # ---------------------------------------------------------------- evaluation
    def _local(self, s: float) -> tuple[tuple[float, ...], float]:
        if s <= 0.0:
            return self._seg[0], 0.0
        i = int(s / self.h)
        if i >= self.n_seg:
            i = self.n_seg - 1
            return self._seg[i], min(s, self.length) - i * self.h
        return self._seg[i], s - i * self.h

    def frame(self, s: float) -> Frame:
        """Point, tangent, curvature and its rate at arc length s (before the start: on
        the tangent line there; past the end: the end)."""
        if s < 0.0:
            f = self._start
            return Frame(f.x + s * f.tx, f.y + s * f.ty, f.tx, f.ty, 0.0, 0.0)
        (x3, x2, x1, x0, y3, y2, y1, y0), d = self._local(s)
        x = ((x3 * d + x2) * d + x1) * d + x0
        y = ((y3 * d + y2) * d + y1) * d + y0
        dx = (3.0 * x3 * d + 2.0 * x2) * d + x1
        dy = (3.0 * y3 * d + 2.0 * y2) * d + y1
        ddx, ddy = 6.0 * x3 * d + 2.0 * x2, 6.0 * y3 * d + 2.0 * y2
        dddx, dddy = 6.0 * x3, 6.0 * y3
        sp2 = dx * dx + dy * dy
        sp = math.sqrt(sp2)
        cross = dx * ddy - dy * ddx
        kappa = cross / (sp2 * sp)
        dkappa = (dx * dddy - dy * dddx) / (sp2 * sp) - 3.0 * cross * (dx * ddx + dy * ddy) / (sp2 * sp2 * sp)
        # d/ds along the spline parameter; the parameter is arc length to ~1e-7
        return Frame(x, y, dx / sp, dy / sp, kappa, dkappa)

    def point(self, s: float) -> tuple[float, float]:
        f = self.frame(s)
        return f.x, f.y

    def tangent(self, s: float) -> tuple[float, float]:
        f = self.frame(s)
        return f.tx, f.ty

    def heading(self, s: float) -> float:
        return self.frame(s).psi

    def curvature(self, s: float) -> float:
        return self.frame(s).kappa

    def points(self, s: np.ndarray) -> np.ndarray:
        """Points at many arc lengths at once (K x 2)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        i = np.minimum((s / self.h).astype(int), self.n_seg - 1)
        d = (s - i * self.h)[:, None]
        c = self._c[:, i, :]
        return ((c[0] * d + c[1]) * d + c[2]) * d + c[3]

    def sample(self, step: float = 0.01) -> list[list[float]]:
        """The path as a polyline from s = 0 to its end, points at most ``step`` apart
        (the trace header's ``path.points``)."""
        if not 0.0 < step <= 0.01:
            raise ValueError("path: sample step must be in (0, 0.01] m")
        k = math.ceil(self.length / step)
        return self.points(np.linspace(0.0, self.length, k + 1)).tolist()

    def curvature_range(self) -> tuple[float, float]:
        """The smallest and largest signed curvature (right turns negative), 1/m."""
        k = [self.frame(float(v)).kappa for v in np.linspace(0.0, self.length, 4 * self.n_seg + 1)]
        return min(k), max(k)

    def max_curvature(self) -> float:
        return max(abs(k) for k in self.curvature_range())

    # ---------------------------------------------------------------- projection
    def enter(self, xy: Sequence[float], margin: float = 0.5) -> tuple[float, float]:
        """Where a robot at ``xy`` joins the path: the closest point of the earliest
        stretch — the run-up before the start first — that comes within ``margin`` m of
        the closest distance.  A path that passes a place more than once (a
        figure-eight's crossing, a second lap, a closed path's end at its start) is
        joined on its first pass, so that robots starting together start together."""
        qx, qy = float(xy[0]), float(xy[1])
        k = self._knots_xy
        d2 = (k[:, 0] - qx) ** 2 + (k[:, 1] - qy) ** 2
        reach = math.sqrt(float(d2.min())) + margin
        f = self._start                     # the run-up (s < 0) comes first of all
        along = (qx - f.x) * f.tx + (qy - f.y) * f.ty
        lateral = -(qx - f.x) * f.ty + (qy - f.y) * f.tx
        if along < 0.0 and abs(lateral) <= reach:
            return along, lateral
        near = d2 <= reach * reach
        first = int(np.argmax(near))
        end = first + int(np.argmin(near[first:])) if not near[first:].all() else len(near)
        best = first + int(np.argmin(d2[first:end]))          # the closest knot of that stretch
        return self.project(xy, hint=best * self.h, window=2.0 * self.h)

    def project(self, xy: Sequence[float], hint: float | None = None, window: float = 0.5) -> tuple[float, float]:
        """Closest point of the path to ``xy``: its arc length and the signed lateral
        offset of ``xy`` (left of the direction of travel positive).  Behind the start
        (on the run-up) the arc length is negative; past the end, it is the end.

        With ``hint`` the search is local (knots within ``window`` m of it), which is what
        a robot wants near a self-crossing; without, global.  Newton's method on
        (P(s) - q) . T(s) = 0 then refines the best knot."""
        qx, qy = float(xy[0]), float(xy[1])
        k = self._knots_xy
        if hint is None:
            lo, hi = 0, len(k)
        else:
            lo = max(0, int((hint - window) / self.h))
            hi = min(len(k), int((hint + window) / self.h) + 2)
        seg = k[lo:hi]
        j = int(np.argmin((seg[:, 0] - qx) ** 2 + (seg[:, 1] - qy) ** 2)) + lo
        s = j * self.h
        for _ in range(8):
            f = self.frame(s)
            rx, ry = qx - f.x, qy - f.y
            along = rx * f.tx + ry * f.ty
            lat = -rx * f.ty + ry * f.tx
            denom = max(1.0 - f.kappa * lat, 0.1)
            step = along / denom
            s_new = min(s + step, self.length)
            if abs(s_new - s) < 1e-12:
                s = s_new
                break
            s = s_new
        f = self.frame(s)
        return s, -(qx - f.x) * f.ty + (qy - f.y) * f.tx


def _arc(curve: Curve, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Arc length of the curve over [a_k, b_k] for each k (5-point Gauss-Legendre)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    half, mid = 0.5 * (b - a), 0.5 * (b + a)
    total = np.zeros_like(a)
    for x, w in zip(_GL_X, _GL_W):
        total += w * np.linalg.norm(curve(mid + half * x)[1], axis=1)
    return total * half


def _placed(local: Curve, origin: Sequence[float], heading: float) -> Curve:
    c, s = math.cos(heading), math.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    o = np.asarray(origin, dtype=float)

    def curve(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r, d = local(q)
        return r @ rot.T + o, d @ rot.T

    return curve
