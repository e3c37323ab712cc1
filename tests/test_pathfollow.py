"""agents/pathfollow.py (eqs. 12-18) and agents/pathswitch.py, without a bus: the closed
loop of three robots integrated here, eq. 13's V along it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.agents.pathfollow import Gains, Offset, delta, errors, law, lyapunov_coordination, lyapunov_robot, wrap
from formation.agents.pathswitch import Repulsion, blend, min_separation_of_plan, role_maps, smoothstep
from formation.scenarios.path import Path

PATH = Path.through([[-0.5, 0.0], [1.5, 0.5], [3.5, -0.3], [5.5, -1.0], [7.5, -0.3], [9.5, 0.7]])
LINE = [(0.0, 0.3), (0.0, 0.0), (0.0, -0.3)]
COLUMN = [(0.3, 0.0), (0.0, 0.0), (-0.3, 0.0)]
TRIANGLE = [(0.2, 0.0), (-0.1, 0.17), (-0.1, -0.17)]
EDGES = [(0, 1), (0, 2), (1, 2)]
GAINS = Gains()
V_D = 0.1


class Team:
    """Three unicycles and their virtual vehicles, exact eqs. 12-17 (complete graph)."""

    def __init__(self, poses: list[list[float]], offsets, gains: Gains = GAINS) -> None:
        self.poses = np.array(poses, dtype=float)
        self.sigma = np.array([PATH.project(p[:2])[0] for p in poses])
        self.sigma_dot = np.zeros(3)
        self.t = 0.0
        self.offsets = offsets          # t -> [Offset] * 3
        self.gains = gains

    def laws(self, t: float | None = None, poses=None, sigma=None, sigma_dot=None):
        t = self.t if t is None else t
        poses = self.poses if poses is None else poses
        sigma = self.sigma if sigma is None else sigma
        sigma_dot = self.sigma_dot if sigma_dot is None else sigma_dot
        offs = self.offsets(t)
        s_hat = sigma - np.array([o.along for o in offs])
        s_hat_dot = sigma_dot - np.array([o.d_along for o in offs])
        out = []
        for i in range(3):
            coord = sum(s_hat[i] - s_hat[j] for j in range(3) if j != i)
            rate = sum(s_hat_dot[i] - s_hat_dot[j] for j in range(3) if j != i)
            out.append(law(PATH.frame(float(sigma[i])), self.gains, V_D, float(sigma_dot[i]), offs[i],
                           *poses[i], coord, rate))
        return out, offs, s_hat, s_hat_dot

    def lyapunov(self, **state) -> float:
        laws, offs, s_hat, _ = self.laws(**state)
        sd = self.sigma_dot if state.get("sigma_dot") is None else state["sigma_dot"]
        return (sum(lyapunov_robot(L.err, L.delta, float(sd[i]), V_D + offs[i].d_along, self.gains.k1)
                    for i, L in enumerate(laws)) + lyapunov_coordination(list(s_hat), EDGES, self.gains.k2))

    def derivative(self):
        laws, _, _, _ = self.laws()
        th = self.poses[:, 2]
        v = np.array([L.v for L in laws])
        w = np.array([L.omega for L in laws])
        return (np.column_stack([v * np.cos(th), v * np.sin(th), w]), self.sigma_dot.copy(),
                np.array([L.s_ddot for L in laws]), laws)

    def step(self, dt: float):
        dp, ds, dsd, laws = self.derivative()
        self.poses = self.poses + dt * dp
        self.sigma = self.sigma + dt * ds
        self.sigma_dot = self.sigma_dot + dt * dsd
        self.t += dt
        return laws


def fixed(offs):
    return lambda t: [Offset(a, b) for a, b in offs]


START = [[0.1, 0.45, 0.3], [0.0, -0.05, -0.2], [0.2, -0.2, 0.5]]


def test_error_state_of_eq_12_in_the_robot_frame() -> None:
    f = PATH.frame(2.0)
    psi = f.psi
    # robot 0.1 m behind the point, heading along the path: the point is straight ahead
    e = errors(f, 0.0, f.x - 0.1 * f.tx, f.y - 0.1 * f.ty, psi)
    assert e.xe == pytest.approx(0.1) and e.ye == pytest.approx(0.0, abs=1e-12) and e.the == pytest.approx(0.0)
    # robot on the path, reference 0.2 m to the left (lateral offset), robot turned right by 0.3 rad
    e = errors(f, 0.2, f.x, f.y, psi - 0.3)
    assert e.the == pytest.approx(0.3)
    assert e.xe == pytest.approx(-0.2 * math.sin(0.3))      # turned right: the point drops behind
    assert e.ye == pytest.approx(0.2 * math.cos(0.3))
    assert abs(wrap(3 * math.pi)) == pytest.approx(math.pi)


def test_delta_has_the_properties_the_proof_needs() -> None:
    """delta(0, v) = 0, y_e v sin(delta) <= 0, |delta| < theta_a (Section V-A)."""
    assert delta(0.0, V_D) == 0.0
    for ye in np.linspace(-3, 3, 61):
        for v in (-0.2, 0.1):
            d = delta(float(ye), v)
            assert ye * v * math.sin(d) <= 0.0
            assert abs(d) < math.pi / 4


def test_on_its_reference_a_robot_gets_the_feed_forward_only() -> None:
    for s, lat in ((1.0, 0.0), (3.3, 0.3), (5.5, -0.3)):
        f = PATH.frame(s)
        x, y = f.x - lat * f.ty, f.y + lat * f.tx
        out = law(f, GAINS, V_D, V_D, Offset(0.0, lat), x, y, f.psi)
        g = 1.0 - f.kappa * lat
        assert out.v == pytest.approx(g * V_D)                    # the offset curve's speed
        assert out.omega == pytest.approx(f.kappa * V_D)          # omega_d = kappa v_d
        assert out.s_ddot == pytest.approx(0.0, abs=1e-12)
        assert out.delta == pytest.approx(0.0)


def _v_dot_18(team: Team) -> float:
    """Eq. 18's right-hand side at the team's state."""
    laws, offs, _, s_hat_dot = team.laws()
    g = team.gains
    total = 0.0
    for i, L in enumerate(laws):
        e = L.err.the - L.delta
        st = team.sigma_dot[i] - V_D - offs[i].d_along
        total += (-g.k4 * L.err.xe ** 2 - g.k5 / g.k1 * e * e - g.k6 * st * st
                  + L.u * L.err.ye * math.sin(delta(L.err.ye, V_D, g.theta_a)))
    return total - g.k3 * sum((s_hat_dot[i] - s_hat_dot[j]) ** 2 for i, j in EDGES)


def _switching(t0: float, old, new, duration: float):
    def offsets(t: float):
        return [blend(old[i], new[i], t - t0, duration) for i in range(3)]
    return offsets


@pytest.mark.parametrize("offsets", [fixed(LINE), _switching(0.0, LINE, COLUMN, 10.0)], ids=["held", "switching"])
def test_v_dot_is_eq_18(offsets) -> None:
    """The derivative of eq. 13's V along the closed loop is eq. 18's expression, at
    several states — also while the offsets move (the feed-forward terms cancel)."""
    team = Team(START, offsets)
    for _ in range(6):
        for _ in range(400):
            team.step(2e-3)
        h = 1e-6
        dp, ds, dsd, _ = team.derivative()
        v0 = team.lyapunov()
        v1 = team.lyapunov(t=team.t + h, poses=team.poses + h * dp, sigma=team.sigma + h * ds,
                           sigma_dot=team.sigma_dot + h * dsd)
        want = _v_dot_18(team)
        assert want <= 0.0
        assert (v1 - v0) / h == pytest.approx(want, rel=1e-3, abs=1e-9)


def test_v_decreases_along_a_noise_free_closed_loop_run() -> None:
    """Eq. 13's V never grows (beyond the integrator's rounding) and falls by orders of
    magnitude; the robots end in formation on the path, coordinated."""
    team = Team(START, fixed(LINE))
    vs = [team.lyapunov()]
    for _ in range(12_500):                    # 25 s at 2 ms
        team.step(2e-3)
        vs.append(team.lyapunov())
    vs = np.array(vs)
    assert np.diff(vs).max() <= 1e-12 + 1e-9 * vs[0]
    assert vs[-1] < 1e-5 * vs[0]
    laws, _, s_hat, _ = team.laws()
    for L in laws:
        assert math.hypot(L.err.xe, L.err.ye) < 1e-3
    assert np.ptp(s_hat) < 1e-3


def test_offsets_move_with_feed_forward_so_tracking_survives_a_switch() -> None:
    """A team in formation stays on its moving references through line -> column."""
    team = Team(START, fixed(LINE))
    for _ in range(10_000):
        team.step(2e-3)
    team.offsets = _switching(team.t, LINE, [COLUMN[1], COLUMN[0], COLUMN[2]], 10.0)
    worst = 0.0
    for _ in range(6_000):
        laws = team.step(2e-3)
        worst = max(worst, max(math.hypot(L.err.xe, L.err.ye) for L in laws))
    assert worst < 1e-3


def test_smoothstep_and_blend() -> None:
    assert smoothstep(-1.0) == (0.0, 0.0, 0.0) and smoothstep(2.0) == (1.0, 0.0, 0.0)
    assert smoothstep(0.5)[0] == pytest.approx(0.5)
    h = 1e-6
    for tau in (0.1, 0.37, 0.8):
        p, dp, ddp = smoothstep(tau)
        assert dp == pytest.approx((smoothstep(tau + h)[0] - smoothstep(tau - h)[0]) / (2 * h), rel=1e-6)
        assert ddp == pytest.approx((smoothstep(tau + h)[1] - smoothstep(tau - h)[1]) / (2 * h), rel=1e-5, abs=1e-6)
    b = blend((0.0, 0.3), (0.3, 0.0), 0.0, 10.0)
    assert (b.along, b.lateral, b.d_along, b.d_lateral) == (0.0, 0.3, 0.0, 0.0)
    b = blend((0.0, 0.3), (0.3, 0.0), 10.0, 10.0)
    assert (b.along, b.lateral, b.d_along) == pytest.approx((0.3, 0.0, 0.0))
    b = blend((0.0, 0.3), (0.3, 0.0), 5.0, 10.0)
    assert b.d_along == pytest.approx(0.3 * 1.875 / 10.0) and b.d_lateral == pytest.approx(-b.d_along)
    assert blend((0.0, 0.0), (1.0, 2.0), 0.0, 0.0) == Offset(1.0, 2.0)


def test_role_maps_minimise_displacement_and_every_robot_gets_one_role() -> None:
    roles = role_maps([LINE, COLUMN, TRIANGLE])
    assert roles[0] == [0, 1, 2]
    for k in range(3):
        assert sorted(roles[k]) == [0, 1, 2]
    # column -> triangle: the front robot takes the apex
    front = roles[1].index(0)
    assert roles[2][front] == 0
    assert role_maps([LINE, COLUMN, TRIANGLE]) == roles           # the same on every robot


def test_planned_switches_keep_robots_apart() -> None:
    """The plans of the paper scenario never bring two robots closer than 1.7 diameters."""
    forms = [LINE, COLUMN, TRIANGLE]
    roles = role_maps(forms)
    for k in range(2):
        old = [forms[k][r] for r in roles[k]]
        new = [forms[k + 1][r] for r in roles[k + 1]]
        assert min_separation_of_plan(old, new) > 1.7 * 0.12


def test_repulsion_pushes_the_reference_away_and_relaxes() -> None:
    rep = Repulsion(reach=0.2, tau=0.5)
    assert rep.target(0.0, 0.0, 1.0, 0.0, [(0.5, 0.0)]) == (0.0, 0.0)       # out of reach
    pa, pl = rep.target(0.0, 0.0, 1.0, 0.0, [(0.1, 0.0)])                    # ahead: pushed back
    assert pa < 0 and pl == pytest.approx(0.0)
    pa, pl = rep.target(0.0, 0.0, 1.0, 0.0, [(0.0, -0.1)])                   # on the right: pushed left
    assert pl > 0 and pa == pytest.approx(0.0)
    for _ in range(100):
        rep.step(0.04, (pa, pl))
    assert rep.lateral == pytest.approx(pl, rel=1e-3)
    for _ in range(400):
        ra, rl = rep.step(0.04, (0.0, 0.0))
    assert rep.idle and abs(rl) < 1e-9
