"""The generated scale scenarios (tools/study/scale.py): they load, place and keep their spacing."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from formation.scenarios.load import connected, from_dict, starts
from formation.tools.study import scale as bench


@pytest.mark.parametrize("n", [2, 6, 25, 100, 250])
@pytest.mark.parametrize("shape", bench.SHAPES)
def test_scale_scenarios_load_and_place(n: int, shape: str) -> None:
    data = bench.scale_scenario(n, seed=3, shape=shape)
    assert bench.scale_scenario(n, seed=3, shape=shape, spacing=0.4)["formations"] != data["formations"]
    sc = from_dict(data, "<test>")
    assert sc.robots.count == n and sc.duration > 0
    xy = starts(sc, 3)[:, :2]
    assert connected(xy, sc.radio.range)
    for f in sc.formations:
        pts = np.asarray(f.points)
        m = len(pts)
        assert m == n if f.name in ("grid", "ring") else 2 <= m <= max(2, n - 1)
        if m > 1:
            d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)[np.triu_indices(m, 1)]
            assert d.min() >= 0.9 * bench.SPACING - 1e-9
            assert m < 6 or d.min() <= 1.05 * bench.SPACING      # about the spacing asked for, not sparser
    names = [f.name for f in sc.formations]
    assert names == (["grid", "random", "ring"] if shape == "mix" else [shape])


def test_scale_scenario_is_seeded() -> None:
    assert bench.scale_scenario(40, 5, "mix") == bench.scale_scenario(40, 5, "mix")
    assert bench.scale_scenario(40, 5, "mix")["formations"] != bench.scale_scenario(40, 6, "mix")["formations"]
    assert bench.scale_scenario(40, 5)["seed"] == 5


def test_bad_shape_or_size() -> None:
    with pytest.raises(ValueError, match="shape"):
        bench.scale_scenario(6, shape="star")
    with pytest.raises(ValueError, match="at least 2"):
        bench.scale_scenario(1)


def test_shapes_keep_their_spacing() -> None:
    for m in (6, 30, 77):
        for pts in (bench.grid_points(m), bench.ring_points(m)):
            assert len(pts) == m
            d = min(math.dist(a, b) for a, b in itertools.combinations(pts, 2))
            assert d == pytest.approx(bench.SPACING, rel=0.05) or d > bench.SPACING
