"""The world's per-step geometry for a small team, in plain Python floats.

For a handful of robots a numpy call costs more in its fixed overhead (a few µs each,
a dozen calls a step) than the arithmetic itself, so up to ``STEP_MAX`` robots the
kinematics, and up to ``PAIRS_MAX`` the pair tests, run on floats here.  Each function
does the operations of its numpy twin (world/dynamics.py, world/radio.py) in the same
order on IEEE doubles, so the results are the same bits (tests/test_plain.py checks
them against each other); which path ran never shows in a trace.
"""

from __future__ import annotations

import math

import numpy as np

STEP_MAX = 24          # robots: dynamics.step in floats up to this many
PAIRS_MAX = 10         # robots: the pair tests (n (n - 1) / 2 pairs) in floats up to this many

_sin, _cos, _atan2, _sqrt = math.sin, math.cos, math.atan2, math.sqrt


def step(poses: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float) -> np.ndarray:
    """``dynamics.step`` with one dt for all."""
    out = []
    for (x, y, th), vi, wi in zip(poses.tolist(), v.tolist(), omega.tolist()):
        dth = wi * dt
        chord = vi * dt if abs(dth) < 1e-9 else 2.0 * vi / wi * _sin(0.5 * dth)
        mid = th + 0.5 * dth
        a = th + dth
        out.append((x + chord * _cos(mid), y + chord * _sin(mid), _atan2(_sin(a), _cos(a))))
    return np.array(out, dtype=float).reshape(len(out), 3)


def _points(xy: np.ndarray) -> list[complex]:
    return [complex(x, y) for x, y in xy.tolist()]


def pairs_within(xy: np.ndarray, radius: float) -> np.ndarray:
    """``radio.pairs_within`` (n >= 2)."""
    z = _points(xy)
    r2 = radius * radius
    out = []
    for i, a in enumerate(z):
        for j in range(i + 1, len(z)):
            d = a - z[j]
            if d.real * d.real + d.imag * d.imag < r2:
                out.append((i, j))
    return np.array(out, dtype=int).reshape(len(out), 2)


def nearest_distance(xy: np.ndarray) -> float:
    """``radio.nearest_distance`` (n >= 2)."""
    z = _points(xy)
    best = math.inf
    for i, a in enumerate(z):
        for j in range(i + 1, len(z)):
            d = a - z[j]
            d2 = d.real * d.real + d.imag * d.imag
            if d2 < best:
                best = d2
    return math.sqrt(best)


def swept_close_pairs(xy0: np.ndarray, xy1: np.ndarray, within: float) -> tuple[np.ndarray, np.ndarray]:
    """``radio.swept_close_pairs`` (n >= 2)."""
    z0, z1 = _points(xy0), _points(xy1)
    n = len(z0)
    pairs, dists = [], []
    for i in range(n):
        a0, a1 = z0[i], z1[i]
        for j in range(i + 1, n):
            p = a0 - z0[j]
            q = (a1 - z1[j]) - p
            pr, pi, qr, qi = p.real, p.imag, q.real, q.imag
            qq = qr * qr + qi * qi
            s = -(pr * qr + pi * qi) / (qq if qq > 0.0 else 1.0)
            s = 0.0 if s < 0.0 else (1.0 if s > 1.0 else s)
            wr, wi = pr + s * qr, pi + s * qi
            d = _sqrt(wr * wr + wi * wi)
            if d < within:
                pairs.append((i, j))
                dists.append(d)
    return np.array(pairs, dtype=int).reshape(len(pairs), 2), np.array(dists, dtype=float)
