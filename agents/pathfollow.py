"""Coordinated path following: the controller of the paper's eqs. 12-18.  Pure.

Robot i follows a *virtual vehicle* that moves along the reference path with arc length
sigma_i (the paper's s_i).  The robot's reference point is the path point at sigma_i
moved sideways by its lateral offset l_i (left positive),

    R_i = P(sigma_i) + l_i n(sigma_i),

so the virtual vehicle runs on the offset curve, parametrised by the reference path's
own arc length.  The robot's along-path offset a_i enters through coordination: the team
agrees on the formation centre s^_i = sigma_i - a_i, i.e. the desired spacing of eq. 17
is s_dij = a_i - a_j, exactly the coordination error of docs/design.md ("Path following").

Error state (eq. 12), in the robot frame: (x_e, y_e) = R(-theta) (R_i - p),
theta_e = psi(sigma_i) - theta.  With g = 1 - kappa l (the offset curve's speed per unit
sigma) and the offsets possibly moving (a switch, see agents/pathswitch.py),

    x_e' = y_e w - v + g sigma' cos theta_e - l' sin theta_e
    y_e' = -x_e w + g sigma' sin theta_e + l' cos theta_e                 (12)
    theta_e' = kappa sigma' - w

For fixed offsets on the path itself (l = 0) this is the paper's eq. 12 verbatim.  The
reference point's desired velocity in the path frame is (g v*, l') with v* = v_d + a'
(the along offset moving shifts the virtual vehicle's desired speed); call its size U
and its angle beta = atan2(l', g v*).  The paper's design carries over with v_d -> U and
the approach angle delta -> delta' = delta - beta, delta = -sign(v_d) theta_a tanh(y_e):

    v     = k4 x_e + U cos(theta_e + beta)                                 (15)
    w     = k5 (theta_e - delta') + kappa v* - delta'' + k1 y_e U
            (sin(theta_e + beta) - sin delta) / (theta_e - delta')        (16)
    sigma''= v*' - k6 s~' - g (x_e cos theta_e + y_e sin theta_e) - kappa (theta_e - delta') / k1
            - 2 k2 sum_j (s^_i - s^_j) - k3 sum_j (s^_i' - s^_j')         (17)

with s~' = sigma' - v*.  With beta = 0, g = 1 these are the paper's (15)-(17) (omega_d =
kappa v_d).  delta' enters w through its own derivative, which depends on w (through
y_e'); (16) is solved for w exactly rather than lagged one step.  Along the closed loop,

    V = sum_i [ (x_e^2 + y_e^2)/2 + (theta_e - delta')^2 / (2 k1) + s~'^2 / 2 ]
        + (k2 / 2) sum_i sum_{j in N_i} (s^_i - s^_j)^2                    (13)

(each edge counted from both ends: its gradient is eq. 17's 2 k2 s_bar_i) has

    V' = sum_i [ -k4 x_e^2 - (k5/k1)(theta_e - delta')^2 - k6 s~'^2 + U y_e sin delta ]
         - k3 s^'^T L s^'  <= 0                                            (18)

since y_e sin delta <= 0 for v_d > 0 (robots travel forward along the path).
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import NamedTuple

from formation.agents.control import wrap
from formation.scenarios.path import Frame

THETA_A = math.pi / 4      # the paper's theta_a


@dataclass(frozen=True)
class Gains:
    """k1..k6 of eqs. 13-17 (all > 0) and delta's theta_a."""

    k1: float = 200.0          # weight 1/k1 of the heading error in V; couples y_e into w (the
                               # lateral error's rate: large k1/k5 turns the robot towards the path)
    k2: float = 0.5            # coordination: position consensus
    k3: float = 1.0            # coordination: velocity consensus
    k4: float = 2.0            # along-track error -> v
    k5: float = 3.0            # heading error -> w
    k6: float = 1.0            # virtual vehicle speed -> v_d
    theta_a: float = THETA_A


class Offset(NamedTuple):
    """A robot's place in the path frame at one instant, with its time derivatives."""

    along: float = 0.0          # a, m along the path (ahead positive)
    lateral: float = 0.0        # l, m (left positive)
    d_along: float = 0.0        # a', m/s
    d_lateral: float = 0.0      # l', m/s
    dd_along: float = 0.0       # a'', m/s²
    dd_lateral: float = 0.0     # l'', m/s²


class Errors(NamedTuple):
    """Eq. 12's error state of one robot, in its own frame."""

    xe: float                   # m, along the robot's axis
    ye: float                   # m, to its left
    the: float                  # rad, psi - theta, wrapped to (-pi, pi]


class Law(NamedTuple):
    v: float                    # m/s, eq. 15
    omega: float                # rad/s, eq. 16
    s_ddot: float               # m/s², eq. 17 (the virtual vehicle's acceleration)
    err: Errors
    delta: float                # delta' = delta - beta, the heading the error is steered to, rad
    u: float                    # U, the reference point's desired speed, m/s


def delta(ye: float, v_d: float, theta_a: float = THETA_A) -> float:
    """The approach angle of [19]: delta(y_e, v) = -sign(v_d) theta_a tanh(y_e)."""
    return -math.copysign(theta_a, v_d) * math.tanh(ye) if v_d != 0.0 else 0.0


def errors(f: Frame, lateral: float, x: float, y: float, theta: float) -> Errors:
    """Eq. 12's state: the reference point P + l n seen from the robot at (x, y, theta)."""
    rx = f.x - lateral * f.ty - x
    ry = f.y + lateral * f.tx - y
    c, s = math.cos(theta), math.sin(theta)
    return Errors(c * rx + s * ry, -s * rx + c * ry, wrap(math.atan2(f.ty, f.tx) - theta))


def _sin_diff_over(a: float, b: float) -> float:
    """(sin a - sin b) / (a - b), well defined as a -> b (it tends to cos b)."""
    h = 0.5 * (a - b)
    sinc = 1.0 - h * h / 6.0 if abs(h) < 1e-4 else math.sin(h) / h
    return math.cos(0.5 * (a + b)) * sinc


def law(f: Frame, gains: Gains, v_d: float, sigma_dot: float, off: Offset,
        x: float, y: float, theta: float, coord: float = 0.0, coord_rate: float = 0.0) -> Law:
    """Eqs. 15-17 for one robot.

    ``f`` is the path at the virtual vehicle's arc length sigma_i, ``sigma_dot`` its rate;
    ``coord`` = sum over neighbours of (s^_i - s^_j) and ``coord_rate`` = sum of
    (s^_i' - s^_j'), with s^ = sigma - along (the formation centre each robot implies)."""
    k1, k5 = gains.k1, gains.k5
    l, dl = off.lateral, off.d_lateral
    err = errors(f, l, x, y, theta)
    xe, ye, the = err
    kappa = f.kappa
    g = 1.0 - kappa * l
    v_star = v_d + off.d_along
    a_ref = g * v_star
    u = math.hypot(a_ref, dl)
    beta = math.atan2(dl, a_ref) if u > 1e-12 else 0.0
    # beta' (the offsets' motion and the path's curvature change what "along" means)
    if u > 1e-12 and dl != 0.0:
        g_dot = -f.dkappa * sigma_dot * l - kappa * dl
        a_dot = g_dot * v_star + g * off.dd_along
        beta_dot = (off.dd_lateral * a_ref - dl * a_dot) / (u * u)
    else:
        beta_dot = 0.0
    th = math.tanh(ye)
    sgn = 1.0 if v_d >= 0.0 else -1.0
    dlt = -sgn * gains.theta_a * th
    dlt_p = dlt - beta
    e = the - dlt_p
    q = _sin_diff_over(the + beta, dlt)
    # w = K - delta' with delta' = c (-x_e w + W) - beta' solved for w
    c = -sgn * gains.theta_a * (1.0 - th * th)
    w_rest = g * sigma_dot * math.sin(the) + dl * math.cos(the)
    k_part = k5 * e + kappa * v_star + k1 * ye * u * q
    den = 1.0 - c * xe
    if den < 0.2:           # |x_e| > ~1 m: keep the solve well conditioned
        den = 0.2
    omega = (k_part + beta_dot - c * w_rest) / den
    v = gains.k4 * xe + u * math.cos(the + beta)
    s_tilde = sigma_dot - v_star
    s_ddot = (off.dd_along - gains.k6 * s_tilde
              - g * (xe * math.cos(the) + ye * math.sin(the)) - kappa * e / k1
              - 2.0 * gains.k2 * coord - gains.k3 * coord_rate)
    return Law(v, omega, s_ddot, err, dlt_p, u)


def lyapunov_robot(err: Errors, dlt_p: float, sigma_dot: float, v_star: float, k1: float) -> float:
    """Robot i's own part of eq. 13's V."""
    e = err.the - dlt_p
    st = sigma_dot - v_star
    return 0.5 * (err.xe ** 2 + err.ye ** 2 + e * e / k1 + st * st)


def lyapunov_coordination(s_hat: list[float], edges: Iterable[tuple[int, int]], k2: float) -> float:
    """Eq. 13's coordination part, (k2/2) sum_i sum_{j in N_i} (s^_i - s^_j)^2 over the
    undirected ``edges`` (each counted from both ends)."""
    return k2 * sum((s_hat[i] - s_hat[j]) ** 2 for i, j in edges)
