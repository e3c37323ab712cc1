"""Driving (agents/control.py): eq. 10 on a simulated unicycle, the potential-field target
of Section IV-B, the safety guard and where a robot without a role stands."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from formation.agents import bodies, control, placement
from formation.world import dynamics

V_MAX = 0.2
K_C = 1.0
OMEGA_MAX = K_C * math.pi + V_MAX / 2      # the scenario default (Section IV-B)
DT = 0.01
D = 0.12                                   # robot diameter, m
CLEARANCE = 2.5 * D                        # RobotConfig.clearance

X = [(0.0, 0.0), (0.35, 0.35), (-0.35, 0.35), (-0.35, -0.35), (0.35, -0.35)]
TRIANGLE = [(0.0, 0.0), (0.45, 0.0), (0.9, 0.0), (0.675, 0.3897), (0.45, 0.7794), (0.225, 0.3897)]


def drive(poses: np.ndarray, goals: np.ndarray, seconds: float,
          length_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray, float]:
    """Close the loop: eq. 10, clamped to the robot's limits, integrated by the world's
    unicycle step.  Returns final poses, first time each robot came within 1 cm, and the
    largest |v| eq. 10 asked for."""
    k = len(poses)
    reached = np.full(k, np.inf)
    v_peak = 0.0
    for n in range(int(round(seconds / DT))):
        v, w = np.empty(k), np.empty(k)
        for i in range(k):
            v[i], w[i] = control.navigate(*poses[i], *goals[i], V_MAX, K_C, length_scale)
        v_peak = max(v_peak, float(np.abs(v).max()))
        v, w = dynamics.clamp_commands(v, w, V_MAX, OMEGA_MAX)
        poses = dynamics.step(poses, v, w, DT)
        e = np.hypot(*(poses[:, :2] - goals).T)
        reached = np.where((e < 0.01) & np.isinf(reached), (n + 1) * DT, reached)
    return poses, reached, v_peak


def test_navigate_reaches_goal_from_random_poses() -> None:
    rng = np.random.default_rng(7)
    k = 24
    poses = np.column_stack([rng.uniform(-1.5, 1.5, (k, 2)), rng.uniform(-math.pi, math.pi, k)])
    goals = rng.uniform(-1.5, 1.5, (k, 2))
    final, reached, v_peak = drive(poses, goals, seconds=60.0)
    assert np.isfinite(reached).all(), f"not within 1 cm after 60 s: {np.flatnonzero(~np.isfinite(reached))}"
    assert np.hypot(*(final[:, :2] - goals).T).max() < 0.01       # and it stays there
    assert v_peak <= V_MAX + 1e-12


def test_navigate_reaches_goal_behind_the_robot() -> None:
    # goal straight behind: alpha = pi, the law must still turn the robot and get there
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 2]])
    goals = np.array([[-1.0, 0.0], [0.0, -0.5]])
    _, reached, _ = drive(poses, goals, seconds=40.0)
    assert np.isfinite(reached).all()


def test_navigate_at_goal_stops() -> None:
    assert control.navigate(1.0, 2.0, 0.3, 1.0, 2.0, V_MAX, K_C) == (0.0, 0.0)


def test_navigate_drives_straight_at_a_goal_ahead() -> None:
    v, w = control.navigate(0.0, 0.0, 0.0, 2.0, 0.0, V_MAX, K_C)
    assert v == pytest.approx(V_MAX * math.tanh(2.0))
    assert w == pytest.approx(0.0)
    v, w = control.navigate(0.0, 0.0, 0.0, 0.0, 1.0, V_MAX, K_C)    # goal to the left: turn left
    assert w > 0
    assert v == pytest.approx(0.0, abs=1e-12)


coord = st.floats(-5.0, 5.0, allow_nan=False)


@given(x=coord, y=coord, th=st.floats(-math.pi, math.pi), gx=coord, gy=coord,
       gamma=st.floats(0.01, 1.0), scale=st.floats(0.05, 2.0))
def test_navigate_speed_never_exceeds_gamma(x: float, y: float, th: float, gx: float, gy: float,
                                            gamma: float, scale: float) -> None:
    v, w = control.navigate(x, y, th, gx, gy, gamma, K_C, scale)
    assert abs(v) <= gamma * (1 + 1e-12)
    assert math.isfinite(w)


def test_avoid_leaves_goal_alone_when_the_way_is_clear() -> None:
    goal = (1.0, 0.0)
    cases = [
        [],                                   # nobody around
        [(-0.2, 0.0)],                        # right behind
        [(0.0, 0.3)],                         # beside (not ahead)
        [(0.5, 1.0)],                         # ahead but outside the influence radius
        [(1.3, 0.0)],                         # beyond the goal
    ]
    for others in cases:
        assert control.detour(0.0, 0.0, *goal, others, D, 3 * D)[:2] == goal, others


def direction(x: float, y: float, p: tuple[float, float]) -> tuple[float, float]:
    n = math.hypot(p[0] - x, p[1] - y)
    return (p[0] - x) / n, (p[1] - y) / n


@pytest.mark.parametrize("obstacle", [(0.25, 0.0), (0.2, 0.03), (0.3, -0.05)])
def test_avoid_bends_the_goal_away_from_a_robot_in_the_way(obstacle: tuple[float, float]) -> None:
    goal = (1.0, 0.0)
    new = control.detour(0.0, 0.0, *goal, [obstacle], D, 3 * D)[:2]
    assert new != goal
    u_old, u_new = direction(0.0, 0.0, goal), direction(0.0, 0.0, new)
    u_obs = direction(0.0, 0.0, obstacle)
    bend = math.acos(max(-1.0, min(1.0, u_old[0] * u_new[0] + u_old[1] * u_new[1])))
    assert bend > math.radians(5)
    # the new heading points less at the obstacle than the straight one did
    assert u_new[0] * u_obs[0] + u_new[1] * u_obs[1] < u_old[0] * u_obs[0] + u_old[1] * u_obs[1]
    # and the target is not pulled in: still at least the goal's distance away
    assert math.hypot(*new) == pytest.approx(1.0)


def test_avoid_head_on_robots_swerve_to_opposite_sides() -> None:
    """Two robots meeting head-on: the vortex term turns each to the same hand, so they
    pass each other instead of stalling face to face."""
    a = control.detour(0.0, 0.0, 1.0, 0.0, [(0.3, 0.0)], D, 3 * D)[:2]
    b = control.detour(0.3, 0.0, -0.7, 0.0, [(0.0, 0.0)], D, 3 * D)[:2]
    assert a[1] != 0.0 and b[1] != 0.0
    assert (a[1] > 0) != (b[1] > 0)


def test_guard_stops_for_a_robot_right_in_front() -> None:
    near = 0.97 * control.GUARD_STOP * D
    assert control.guard(0.2, 0.0, 0.0, 0.0, [(near, 0.0)], D) == 0.0
    assert control.guard(0.2, 0.0, 0.0, math.pi / 2, [(0.0, near)], D) == 0.0
    # reversing: "in front" is behind the robot
    assert control.guard(-0.2, 0.0, 0.0, 0.0, [(-near, 0.0)], D) == 0.0


def test_guard_stops_a_graze_from_the_side() -> None:
    """A robot almost touching, ahead of the beam but outside the front cone: moving on
    would close the gap, so no forward motion; turning away is still free."""
    for deg in (70.0, -70.0, 85.0):
        a = math.radians(deg)
        other = (1.05 * D * math.cos(a), 1.05 * D * math.sin(a))
        assert control.guard(0.2, 0.0, 0.0, 0.0, [other], D) == 0.0, deg
    behind = (1.05 * D * math.cos(math.radians(100)), 1.05 * D * math.sin(math.radians(100)))
    assert control.guard(0.2, 0.0, 0.0, 0.0, [behind], D) == 0.2       # moving on opens the gap
    assert control.guard(0.2, 0.0, 0.0, 0.0, [(1.2 * D * math.cos(1.2), 1.2 * D * math.sin(1.2))], D) == 0.2


def test_guard_ignores_robots_behind_beside_or_far() -> None:
    for other in [(-1.2 * D, 0.0), (0.0, 1.2 * D), (0.0, -1.2 * D), (3 * D, 0.0)]:
        assert control.guard(0.2, 0.0, 0.0, 0.0, [other], D) == 0.2, other
    assert control.guard(-0.2, 0.0, 0.0, 0.0, [(1.2 * D, 0.0)], D) == -0.2
    assert control.guard(0.0, 0.0, 0.0, 0.0, [(1.2 * D, 0.0)], D) == 0.0


def test_guard_touch_band_and_without_the_cone() -> None:
    """A wider touch band stops closing motion sooner; without the cone only closing
    within the band is stopped (a robot holding its place in a tight formation is not
    slowed by its neighbour in front, but never backs into the one behind)."""
    at = (1.15 * D, 0.0)
    assert control.guard(0.2, 0.0, 0.0, 0.0, [at], D) == 0.0              # in the stop zone (cone)
    assert control.guard(0.2, 0.0, 0.0, 0.0, [at], D, cone=False) == 0.2  # outside the 1.1 band
    assert control.guard(0.2, 0.0, 0.0, 0.0, [at], D, touch=1.2, cone=False) == 0.0
    assert control.guard(-0.1, 0.0, 0.0, 0.0, [(-1.05 * D, 0.0)], D, cone=False) == 0.0
    assert control.guard(0.2, 0.0, 0.0, 0.0, [(1.6 * D, 0.0)], D, cone=False) == 0.2
    assert control.guard(0.2, 0.0, 0.0, 0.0, [(1.6 * D, 0.0)], D) < 0.2


def test_guard_slows_down_gradually() -> None:
    lo, hi = control.GUARD_STOP, control.GUARD_SLOW
    steps = [lo + f * (hi - lo) for f in (0.1, 0.3, 0.5, 0.8)] + [hi * 1.1]
    speeds = [control.guard(0.2, 0.0, 0.0, 0.0, [(d * D, 0.0)], D) for d in steps]
    assert speeds == sorted(speeds)
    assert 0.0 < speeds[0] < speeds[-2] < 0.2 == speeds[-1]


def keep_radius(targets: list[tuple[float, float]], centre: tuple[float, float]) -> float:
    """As the robot computes it: the formation's spread plus the clearance."""
    return max(math.dist(t, centre) for t in targets) + CLEARANCE


def clearance_of(p: tuple[float, float], targets: list[tuple[float, float]]) -> float:
    return min(math.dist(p, t) for t in targets)


@pytest.mark.parametrize("seed", range(4))
def test_surplus_goal_keeps_clear_of_the_x_formation(seed: int) -> None:
    """The paper's case: six robots, five points of the X, one robot left over."""
    rng = np.random.default_rng(seed)
    for _ in range(25):
        centre = tuple(rng.uniform(-2, 2, 2).tolist())
        targets = placement.place([list(p) for p in X], centre, tuple(rng.normal(size=2)))
        keep = keep_radius(targets, centre)
        starts = [targets[int(rng.integers(len(targets)))],                 # on a point
                  tuple((np.array(centre) + rng.normal(0, 0.4, 2)).tolist()),
                  tuple((np.array(centre) + rng.normal(0, 2.0, 2)).tolist())]
        for s in starts:
            g = control.surplus_goal(*s, targets, centre, CLEARANCE, keep)
            assert clearance_of(g, targets) >= CLEARANCE - 1e-3, (s, g)
            assert math.dist(g, centre) <= keep + 1e-3 or math.dist(g, centre) < math.dist(s, centre)


def test_surplus_goal_stays_put_when_already_clear() -> None:
    targets = list(X)
    start, centre = (0.0, 0.6), (0.0, 0.0)
    assert control.surplus_goal(*start, targets, centre, CLEARANCE, keep_radius(targets, centre)) == start


def test_surplus_goal_pulls_a_far_robot_back_towards_the_formation() -> None:
    targets = list(X)
    keep = keep_radius(targets, (0.0, 0.0))
    g = control.surplus_goal(3.0, 0.0, targets, (0.0, 0.0), CLEARANCE, keep)
    assert math.dist(g, (0.0, 0.0)) < 3.0
    assert clearance_of(g, targets) >= CLEARANCE - 1e-3


def test_surplus_goal_escapes_from_inside_the_triangle() -> None:
    centre = tuple(np.mean(TRIANGLE, axis=0).tolist())
    targets = list(TRIANGLE)
    keep = keep_radius(targets, centre)
    for start in [(0.46, 0.25), (0.2, 0.1), centre]:
        g = control.surplus_goal(*start, targets, centre, CLEARANCE, keep)
        assert clearance_of(g, targets) >= CLEARANCE - 1e-3, (start, g)


def test_surplus_goal_leaves_a_spot_taken_by_a_standing_robot() -> None:
    """Two robots without a role must not want the same spot: the first stands there, and
    the second, blocked, would never be done (a one-point formation with four robots left
    over never completed).  The second takes the nearest clear point with room."""
    targets, centre = [(0.0, 0.0)], (0.0, 0.0)
    keep, room = CLEARANCE, 0.24
    start = (0.0, 0.25)
    alone = control.surplus_goal(*start, targets, centre, CLEARANCE, keep)
    g = control.surplus_goal(*start, targets, centre, CLEARANCE, keep, standing=[alone], room=room)
    assert math.dist(g, alone) >= room
    assert clearance_of(g, targets) >= CLEARANCE - 1e-3
    assert math.dist(g, centre) <= keep + CLEARANCE
    # a spot nobody stands on is kept, whoever stands elsewhere
    assert control.surplus_goal(*start, targets, centre, CLEARANCE, keep, standing=[(0.0, -0.3)], room=room) == alone
    # the ring all taken: a clear point still (standing in the way beats standing on a point)
    ring = [(CLEARANCE * math.cos(a), CLEARANCE * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)]
    crowded = control.surplus_goal(*start, targets, centre, CLEARANCE, keep, standing=ring, room=room)
    assert clearance_of(crowded, targets) >= CLEARANCE - 1e-3


def _detour_scoring_every_heading(x, y, gx, gy, others, diameter, influence, prefer=None):
    """detour() as documented, without its shortcuts: every candidate heading scored, the
    preferred one first and with its bonus."""
    e = math.hypot(gx - x, gy - y)
    if e < 1e-9:
        return gx, gy, None
    ux, uy = (gx - x) / e, (gy - y) / e
    look = min(e, 2.0 * influence)
    near = [(ox, oy) for ox, oy in others if math.hypot(ox - x, oy - y) < min(e + 0.5 * diameter, look + influence)]
    if not near or all(control._seg_dist(x, y, ux, uy, look, ox, oy) >= influence for ox, oy in near):
        return gx, gy, None
    best, best_score, best_off = (ux, uy), -math.inf, None
    order = ([prefer] if prefer in control._OFFSETS else []) + [o for o in control._OFFSETS if o != prefer]
    for off in order:
        dx, dy = math.cos(math.atan2(uy, ux) + off), math.sin(math.atan2(uy, ux) + off)
        score = math.cos(off) + (control.STICK if off == prefer else 0.0)
        for ox, oy in near:
            d = control._seg_dist(x, y, dx, dy, look, ox, oy)
            if d < influence:
                rep = 1.0 / max(d - 0.5 * diameter, 1e-3) - 1.0 / (influence - 0.5 * diameter)
                score -= 0.02 * rep * rep
        if score > best_score + 1e-12:
            best, best_score, best_off = (dx, dy), score, off
    return x + e * best[0], y + e * best[1], best_off


coord = st.floats(-1.0, 1.0, allow_nan=False)


@given(st.tuples(coord, coord), st.tuples(coord, coord), st.lists(st.tuples(coord, coord), max_size=8),
       st.one_of(st.none(), st.sampled_from(control._OFFSETS)))
def test_detour_chooses_as_if_it_scored_every_heading(me, goal, others, prefer) -> None:
    """detour() stops scoring once no heading left can win: the same target, to the bit."""
    d = 0.12
    got = control.detour(*me, *goal, others, d, 3 * d, prefer)
    assert got == _detour_scoring_every_heading(*me, *goal, others, d, 3 * d, prefer)


def test_a_detour_once_taken_is_kept_until_another_is_clearly_better() -> None:
    """A wall of robots across the way, two ways round nearly as good: the side taken at
    the last frame is taken again (it stood still, switching sides at every frame)."""
    d = 0.12
    wall = [(0.3, -0.1), (0.3, 0.1)]
    _, _, right = control.detour(0.0, 0.0, 1.0, 0.0, wall, d, 3 * d)
    assert right is not None and right < 0                  # right first, as documented
    left = -right
    gx, gy, again = control.detour(0.0, 0.0, 1.0, 0.0, wall, d, 3 * d, prefer=left)
    assert again == left and gy > 0                         # having gone left, it goes on left
    # with the way clear there is no detour to keep
    assert control.detour(0.0, 0.0, 1.0, 0.0, [], d, 3 * d, prefer=left) == (1.0, 0.0, None)


def _onto(body: tuple[float, float], pose: np.ndarray, tol: float) -> tuple[float | None, float]:
    """The robot's own frame (``control.drive`` at 10 Hz, arrived at 0.4 of the tolerance,
    as agents/robot.py) driving to a point at the origin past ``body``: when it first got
    within ``tol`` of the point (None: not in 120 s), and how near it came to the body."""
    turn, frame, closest, within = None, 0.1, math.inf, None
    for n in range(int(120 / frame)):
        x, y, th = pose[0]
        if math.hypot(x, y) < 0.4 * tol:
            within = within if within is not None else n * frame
            break
        v, w, turn = control.drive(x, y, th, 0.0, 0.0, [body], D, V_MAX, K_C, 1.0, turn)
        v_, w_ = dynamics.clamp_commands(np.array([v]), np.array([w]), V_MAX, OMEGA_MAX)
        for _ in range(10):
            pose = dynamics.step(pose, v_, w_, frame / 10)
            closest = min(closest, math.dist(pose[0, :2], body))
        if within is None and math.hypot(*pose[0, :2]) <= tol:
            within = (n + 1) * frame
    return within, closest


@pytest.mark.parametrize("approach", [k * math.pi / 6 for k in range(-5, 7)])
def test_a_robot_drives_onto_a_point_from_any_side_past_a_body_beyond_blocking_range(approach: float) -> None:
    """agents/bodies.py's ``blocking``: a body farther than that from a point leaves room
    to drive onto it — from 1 m away, ``approach`` the angle round the point from the side
    away from the body (0: head on, the body straight behind the point; pi: through it) —
    within the tolerance, never within a diameter of the body."""
    r = 1.0
    pose = np.array([[-r * math.cos(approach), r * math.sin(approach), 0.0]])
    within, closest = _onto((bodies.blocking(D) + 0.001, 0.0), pose, 0.05)
    assert within is not None and closest >= D


def test_a_body_nearer_than_blocking_range_keeps_a_robot_off_the_point_from_some_side() -> None:
    """Nearer than ``blocking``, a robot coming round the point (from above, at 2 rad) comes
    to rest off it, the guard holding it GUARD_STOP diameters from the body it points at:
    the point is blocked for a reason."""
    pose = np.array([[-math.cos(2.0), math.sin(2.0), 0.0]])
    within, closest = _onto((0.11, 0.0), pose, 0.05)
    assert within is None and closest >= D
