"""scenarios/path.py: C² reference paths by arc length, closest-point projection, sampling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.scenarios.path import Path

WAYPOINTS = [[-0.5, 0.0], [1.5, 0.5], [3.5, -0.3], [5.5, -1.0], [7.5, -0.3], [9.5, 0.7]]


@pytest.fixture(scope="module")
def snake() -> Path:
    return Path.through(WAYPOINTS)


def test_waypoint_path_passes_through_its_waypoints(snake: Path) -> None:
    for w in WAYPOINTS:
        s, lat = snake.project(w)
        assert abs(lat) < 1e-6
        assert math.dist(snake.point(s), w) < 1e-6
    assert math.dist(snake.point(0.0), WAYPOINTS[0]) < 1e-9
    assert math.dist(snake.point(snake.length), WAYPOINTS[-1]) < 1e-9


def test_parameter_is_arc_length(snake: Path) -> None:
    fine = snake.points(np.linspace(0.0, snake.length, 200_001))
    assert np.linalg.norm(np.diff(fine, axis=0), axis=1).sum() == pytest.approx(snake.length, rel=1e-7)
    for s in np.linspace(0.1, snake.length - 0.1, 37):
        h = 1e-4
        assert math.dist(snake.point(s + h), snake.point(s - h)) == pytest.approx(2 * h, rel=1e-5)


def test_tangent_heading_curvature_are_the_derivatives(snake: Path) -> None:
    h = 1e-5
    for s in np.linspace(0.2, snake.length - 0.2, 41):
        f = snake.frame(float(s))
        (xa, ya), (xb, yb) = snake.point(s - h), snake.point(s + h)
        assert math.hypot(f.tx, f.ty) == pytest.approx(1.0, abs=1e-12)
        assert f.tx == pytest.approx((xb - xa) / (2 * h), abs=1e-6)
        assert f.ty == pytest.approx((yb - ya) / (2 * h), abs=1e-6)
        assert snake.heading(s) == pytest.approx(math.atan2(f.ty, f.tx))
        dpsi = math.remainder(snake.heading(s + h) - snake.heading(s - h), 2 * math.pi) / (2 * h)
        assert f.kappa == pytest.approx(dpsi, abs=1e-5)
        # dkappa/ds is only piecewise continuous (a cubic spline's third derivative): stay inside a segment
        i = int(s / snake.h)
        mid = (i + 0.5) * snake.h
        g = 1e-4
        assert snake.frame(mid).dkappa == pytest.approx(
            (snake.curvature(mid + g) - snake.curvature(mid - g)) / (2 * g), abs=1e-5)


def test_curvature_is_continuous_across_knots(snake: Path) -> None:
    """C²: the curvature (second derivative) does not jump where the cubic pieces meet."""
    for i in range(1, snake.n_seg):
        s = i * snake.h
        assert snake.curvature(s - 1e-9) == pytest.approx(snake.curvature(s + 1e-9), abs=1e-6)


def test_sine_matches_its_analytic_curvature_and_length() -> None:
    a, lam, length = 0.4, 3.0, 6.0
    p = Path.sine(a, lam, length)
    k = 2 * math.pi / lam
    xs = np.linspace(0.0, length, 200_001)
    ys = a * np.sin(k * xs)
    assert p.length == pytest.approx(np.hypot(np.diff(xs), np.diff(ys)).sum(), rel=1e-8)
    for x in np.linspace(0.3, 5.7, 19):
        s, lat = p.project((x, a * math.sin(k * x)))
        assert abs(lat) < 1e-7
        want = -a * k * k * math.sin(k * x) / (1 + (a * k * math.cos(k * x)) ** 2) ** 1.5
        assert p.curvature(s) == pytest.approx(want, abs=2e-4 * a * k * k)     # 2 cm knots: ~1e-4 relative
    assert p.max_curvature() == pytest.approx(a * k * k, rel=1e-3)


def test_sine_placement_rotates_and_moves() -> None:
    p = Path.sine(0.3, 2.0, 4.0, origin=(1.0, 2.0), heading=math.pi / 2)
    assert p.point(0.0) == pytest.approx((1.0, 2.0), abs=1e-9)
    x, y = p.point(p.length)
    assert (x, y) == pytest.approx((1.0, 6.0), abs=1e-6)
    assert p.heading(p.length) == pytest.approx(math.pi / 2 + math.atan(0.3 * math.pi), abs=1e-5)


def test_figure_eight_closes_and_a_hint_picks_the_branch_at_the_crossing() -> None:
    p = Path.figure8(1.5)
    assert p.point(0.0) == pytest.approx((0.0, 0.0), abs=1e-9)
    assert p.point(p.length) == pytest.approx((0.0, 0.0), abs=1e-6)
    assert p.point(0.5 * p.length) == pytest.approx((0.0, 0.0), abs=1e-6)
    # near the crossing, the hint decides which pass is meant
    q = (0.01, 0.0)
    s_early, _ = p.project(q, hint=0.05)
    s_late, _ = p.project(q, hint=0.5 * p.length)
    assert s_early < 0.2 and abs(s_late - 0.5 * p.length) < 0.2
    assert abs(math.remainder(p.heading(s_early) - p.heading(s_late), 2 * math.pi)) > 0.5


def test_project_recovers_arc_length_and_lateral_offset(snake: Path) -> None:
    rng = np.random.default_rng(0)
    for s in rng.uniform(0.5, snake.length - 0.5, 40):
        f = snake.frame(float(s))
        lat = float(rng.uniform(-0.35, 0.35))
        q = (f.x - lat * f.ty, f.y + lat * f.tx)
        for hint in (None, float(s) + 0.3):
            s2, lat2 = snake.project(q, hint=hint)
            assert s2 == pytest.approx(s, abs=1e-7)
            assert lat2 == pytest.approx(lat, abs=1e-7)


def test_before_its_start_the_path_runs_on_as_its_tangent_line(snake: Path) -> None:
    """A robot behind the start (or whose place is behind the formation's centre) gets a
    reference that moves with its s, not one stuck at the start point."""
    f0 = snake.frame(0.0)
    f = snake.frame(-0.8)
    assert (f.x, f.y) == pytest.approx((f0.x - 0.8 * f0.tx, f0.y - 0.8 * f0.ty))
    assert (f.tx, f.ty, f.kappa, f.dkappa) == pytest.approx((f0.tx, f0.ty, 0.0, 0.0))
    q = (f.x - 0.3 * f0.ty, f.y + 0.3 * f0.tx)           # 0.3 m to the left of that point
    s, lat = snake.project(q)
    assert (s, lat) == pytest.approx((-0.8, 0.3), abs=1e-9)


def test_project_clamps_to_the_end(snake: Path) -> None:
    s, _ = snake.project((20.0, 0.7))
    assert s == pytest.approx(snake.length)
    assert snake.point(snake.length + 1.0) == pytest.approx(snake.point(snake.length))


def test_a_robot_joins_a_path_that_passes_twice_on_its_first_pass() -> None:
    """At a figure-eight's crossing, or on a second lap, the closest point may be a pass
    a lap later; robots starting together must start together."""
    eight = Path.figure8(1.5, laps=2.0)
    for q in [(0.02, 0.01), (0.05, -0.04), (-0.1, 0.0)]:
        s, _ = eight.enter(q)
        assert s < 0.3, q
        assert math.dist(eight.point(s), q) < 0.12
    far = eight.length * 0.3                                # a robot only near one stretch
    q = eight.point(far)
    assert eight.enter(q)[0] == pytest.approx(far, abs=1e-6)


def test_sample_is_a_fine_polyline_in_the_direction_of_travel(snake: Path) -> None:
    pts = np.asarray(snake.sample(0.01))
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() <= 0.01 + 1e-12
    assert pts[0] == pytest.approx(snake.point(0.0))
    assert pts[-1] == pytest.approx(snake.point(snake.length))
    assert steps.sum() == pytest.approx(snake.length, rel=1e-5)
    with pytest.raises(ValueError):
        snake.sample(0.02)


@pytest.mark.parametrize("build", [
    lambda: Path.through([[0.0, 0.0]]),
    lambda: Path.through([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]]),
    lambda: Path.sine(0.1, 0.0, 1.0),
    lambda: Path.figure8(-1.0),
], ids=["one-waypoint", "repeated-waypoint", "zero-wavelength", "negative-size"])
def test_degenerate_paths_are_value_errors(build) -> None:
    with pytest.raises(ValueError):
        build()
