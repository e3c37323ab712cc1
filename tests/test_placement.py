"""Placement (agents/placement.py): power iteration of eqs. 7-8, canonical axes, template
frames, and putting a template into the world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from formation.agents import placement as pl

CIRCLE = [[0.45 * math.cos(k * math.pi / 3), 0.45 * math.sin(k * math.pi / 3)] for k in range(6)]
X = [[0.0, 0.0], [0.35, 0.35], [-0.35, 0.35], [-0.35, -0.35], [0.35, -0.35]]
TRIANGLE = [[0.0, 0.0], [0.45, 0.0], [0.9, 0.0], [0.675, 0.3897], [0.45, 0.7794], [0.225, 0.3897]]
LINE = [[0.0, 0.0], [0.3, 0.1], [0.6, 0.2], [0.9, 0.3]]


def rot(theta: float) -> np.ndarray:
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def random_cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    """An elongated random point set (clear eigen-gap) at a random angle and offset."""
    p = rng.normal(size=(n, 2)) * np.array([1.0, rng.uniform(0.1, 0.6)])
    return p @ rot(rng.uniform(-math.pi, math.pi)).T + rng.uniform(-3, 3, 2)


def power_method(points: np.ndarray, iterations: int = 200) -> tuple[float, float]:
    """Eqs. 7-8 with the exact mean standing in for the consensus averages."""
    c = points.mean(0)
    q = pl.Q0
    for _ in range(iterations):
        terms = [pl.power_input(x, y, c[0], c[1], q) for x, y in points]
        q = pl.power_step(np.mean(terms, axis=0).tolist(), q)
    return q


def eigh_axis(points: np.ndarray) -> np.ndarray:
    y = points - points.mean(0)
    _, v = np.linalg.eigh(y.T @ y)
    return v[:, 1]


@pytest.mark.parametrize("seed", range(10))
def test_power_iteration_finds_principal_axis(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = random_cloud(rng, int(rng.integers(4, 15)))
    q = power_method(pts)
    assert math.hypot(*q) == pytest.approx(1.0)
    assert pl.angle_between_lines(q, pl.principal_axis(pts)) < 1e-6
    assert pl.angle_between_lines(q, tuple(eigh_axis(pts))) < 1e-6


def test_power_step_keeps_q_when_the_average_vanishes() -> None:
    assert pl.power_step([0.0, 0.0], (0.6, 0.8)) == (0.6, 0.8)


def test_power_input_is_eq8_term() -> None:
    # y = (2, 1) - (1, 1) = (1, 0); y (y . q) with q = (0.6, 0.8) is 0.6 * (1, 0)
    assert pl.power_input(2.0, 1.0, 1.0, 1.0, (0.6, 0.8)) == pytest.approx([0.6, 0.0])


@pytest.mark.parametrize("q, expected", [
    ((2.0, 0.0), (1.0, 0.0)),
    ((-2.0, 0.0), (1.0, 0.0)),
    ((-3.0, 4.0), (0.6, -0.8)),
    ((3.0, -4.0), (0.6, -0.8)),
    ((0.0, -5.0), (0.0, 1.0)),
    ((0.0, 5.0), (0.0, 1.0)),
    ((0.0, 0.0), pl.Q0),
])
def test_canonical(q: tuple[float, float], expected: tuple[float, float]) -> None:
    assert pl.canonical(*q) == pytest.approx(expected)


@pytest.mark.parametrize("seed", range(5))
def test_canonical_maps_q_and_minus_q_to_the_same_unit_vector(seed: int) -> None:
    rng = np.random.default_rng(seed)
    qx, qy = rng.normal(size=2) * 3
    a, b = pl.canonical(qx, qy), pl.canonical(-qx, -qy)
    assert a == pytest.approx(b)
    assert math.hypot(*a) == pytest.approx(1.0)
    assert pl.angle_between_lines(a, (qx, qy)) < 1e-7


def test_angle_between_lines_ignores_sign() -> None:
    assert pl.angle_between_lines((1.0, 0.0), (-2.0, 0.0)) == pytest.approx(0.0)
    assert pl.angle_between_lines((1.0, 0.0), (0.0, 3.0)) == pytest.approx(math.pi / 2)
    assert pl.angle_between_lines((1.0, 1.0), (-1.0, 0.0)) == pytest.approx(math.pi / 4)


@pytest.mark.parametrize("seed", range(6))
def test_axis_from_moments_matches_principal_axis(seed: int) -> None:
    rng = np.random.default_rng(seed)
    pts = random_cloud(rng, int(rng.integers(3, 12)))
    avg = np.mean([pl.moments_input(x, y) for x, y in pts], axis=0).tolist()
    centre, axis = pl.axis_from_moments(avg)
    assert centre == pytest.approx(tuple(pts.mean(0)))
    assert pl.angle_between_lines(axis, pl.principal_axis(pts)) < 1e-6
    assert axis == pytest.approx(pl.canonical(*axis))      # already sign-fixed


@pytest.mark.parametrize("name, template, direction", [
    ("circle", CIRCLE, (1.0, 0.0)),                           # first point's direction
    ("X", X, (math.sqrt(0.5), math.sqrt(0.5))),               # first point is the centroid
])
def test_template_frame_isotropic_uses_first_point_off_centre(name: str, template: list[list[float]],
                                                              direction: tuple[float, float]) -> None:
    (cx, cy), d = pl.template_frame(template)
    assert (cx, cy) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert d == pytest.approx(direction)


@pytest.mark.parametrize("template", [CIRCLE, X])
def test_template_frame_isotropic_turns_with_the_template(template: list[list[float]]) -> None:
    """No axis of its own: the reference direction is a fixed feature of the template, so
    it turns and moves with it (every robot, every time, gets the same answer)."""
    _, d0 = pl.template_frame(template)
    th = 0.9
    moved = (np.array(template) @ rot(th).T + [1.0, -2.0]).tolist()
    (cx, cy), d = pl.template_frame(moved)
    assert (cx, cy) == pytest.approx((1.0, -2.0))
    assert d == pytest.approx(tuple(rot(th) @ np.array(d0)))
    assert pl.template_frame(template) == pl.template_frame(template)


def test_template_frame_anisotropic_is_the_principal_axis() -> None:
    (cx, cy), d = pl.template_frame(LINE)
    assert (cx, cy) == pytest.approx(tuple(np.mean(LINE, axis=0)))
    assert d == pytest.approx(pl.canonical(3.0, 1.0))


def test_template_frame_single_point() -> None:
    assert pl.template_frame([[1.0, 2.0]]) == ((1.0, 2.0), pl.Q0)


@pytest.mark.parametrize("template", [TRIANGLE, LINE, CIRCLE, X], ids=["triangle", "line", "circle", "X"])
@pytest.mark.parametrize("seed", range(4))
def test_place_puts_centroid_on_centre_and_axis_along_axis(template: list[list[float]], seed: int) -> None:
    rng = np.random.default_rng(seed)
    centre = tuple(rng.uniform(-3, 3, 2))
    axis = tuple(rng.normal(size=2))
    out = np.array(pl.place(template, centre, axis))
    t = np.array(template)
    # rigid: every pairwise distance is kept
    d_in = np.linalg.norm(t[:, None] - t[None], axis=-1)
    d_out = np.linalg.norm(out[:, None] - out[None], axis=-1)
    assert d_out == pytest.approx(d_in, abs=1e-12)
    assert tuple(out.mean(0)) == pytest.approx(centre)
    # the template's reference direction lands exactly on the axis, as given
    (_, _), ref = pl.template_frame(out.tolist())
    (_, _), tref = pl.template_frame(template)
    th = pl.rotation_of(template, axis)
    n = math.hypot(*axis)
    assert tuple(rot(th) @ np.array(tref)) == pytest.approx((axis[0] / n, axis[1] / n))
    assert pl.angle_between_lines(ref, axis) < 1e-6     # acos resolves ~1e-8
    # the other sign is the half-turn about the centre ...
    minus = np.array(pl.place(template, centre, (-axis[0], -axis[1])))
    assert minus == pytest.approx(2 * np.array(centre) - out)
    # ... and the paper's placement, on the canonical axis, is the same whichever sign a robot found
    assert np.array(pl.place(template, centre, pl.canonical(-axis[0], -axis[1]))) == \
        pytest.approx(np.array(pl.place(template, centre, pl.canonical(*axis))))


def test_place_isotropic_x_puts_its_first_arm_along_the_axis() -> None:
    out = pl.place(X, (1.0, 1.0), pl.canonical(0.0, -2.0))      # canonical: (0, 1)
    assert out[0] == pytest.approx((1.0, 1.0))      # the centre point stays at the centre
    assert out[1] == pytest.approx((1.0, 1.0 + 0.35 * math.sqrt(2)))

