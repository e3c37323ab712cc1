"""Unicycle kinematics (eq. 6), every robot at once.  Pure functions on numpy arrays.

With constant inputs the motion is exact for any step (a straight segment or a circular
arc), so the world may integrate lazily, from one event to the next.

The sines, cosines and angles are the C library's (``math``), element by element, not
numpy's: numpy picks SIMD versions of them by processor (on AVX-512 its own, which round
some last bits differently), and a run must give the same floats on any machine."""

from __future__ import annotations

import math

import numpy as np

from formation.world import plain


def _each(f, a: np.ndarray) -> np.ndarray:
    """``f`` (a float function of ``math``) of every element of the 1-D array ``a``."""
    return np.fromiter(map(f, a.tolist()), dtype=float, count=len(a))


def wrap_angles(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi], element by element: atan2(sin a, cos a)."""
    sin, cos, atan2 = math.sin, math.cos, math.atan2
    return np.fromiter((atan2(sin(t), cos(t)) for t in a.tolist()), dtype=float, count=len(a))


def clamp_commands(v: np.ndarray, omega: np.ndarray, v_max: float, omega_max: float):
    return np.clip(v, -v_max, v_max), np.clip(omega, -omega_max, omega_max)


def step(poses: np.ndarray, v: np.ndarray, omega: np.ndarray, dt: float | np.ndarray) -> np.ndarray:
    """Advance N x 3 poses [x, y, theta] by dt (one step for all, or one per robot) with
    constant v, omega (eq. 6).

    Exact for constant inputs: a straight segment when omega = 0, a circular arc otherwise.
    Heading is wrapped to (-pi, pi]."""
    if len(poses) <= plain.STEP_MAX and not isinstance(dt, np.ndarray):
        return plain.step(poses, v, omega, dt)
    x, y, th = poses[:, 0], poses[:, 1], poses[:, 2]
    dth = omega * dt
    straight = np.abs(dth) < 1e-9
    safe = np.where(straight, 1.0, omega)
    # arc: x' = x + v/w (sin(th + w dt) - sin th); straight: midpoint heading (same limit)
    mid = th + 0.5 * dth
    chord = np.where(straight, v * dt, 2.0 * v / safe * _each(math.sin, 0.5 * dth))
    out = np.empty_like(poses)
    out[:, 0] = x + chord * _each(math.cos, mid)
    out[:, 1] = y + chord * _each(math.sin, mid)
    out[:, 2] = wrap_angles(th + dth)
    return out


def position_at(x: float, y: float, th: float, v: float, omega: float, dt: float) -> tuple[float, float]:
    """Where one robot is after dt with constant v, omega: ``step`` for one robot, in
    plain floats (the position only)."""
    dth = omega * dt
    chord = v * dt if abs(dth) < 1e-9 else 2.0 * v / omega * math.sin(0.5 * dth)
    mid = th + 0.5 * dth
    return x + chord * math.cos(mid), y + chord * math.sin(mid)


def held_until(t: float, now: float, v: np.ndarray, omega: np.ndarray, cmd_at: np.ndarray,
               timeout: float) -> tuple[float, np.ndarray | None]:
    """A command holds ``timeout`` s, then the robot stops (the physics process, the ROS 2
    emulator): from ``t``, how far towards ``now`` every robot goes on its command — to
    ``now``, or to the first moment a moving robot's command lapses — and, in that case,
    which robots stop there (None: none before ``now``)."""
    moving = (v != 0.0) | (omega != 0.0)
    expiry = np.where(moving, cmd_at + timeout, math.inf)
    first = float(expiry.min()) if len(v) else math.inf
    if first >= now:
        return now, None
    end = max(first, t)
    return end, expiry <= end
