"""The scale benchmark (tools/bench.py): its scenarios load and place, and a tiny run gives
sane figures.  No timing is asserted: timings are figures to read, not to test."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest

from scenarios.load import connected, from_dict, starts
from tools import bench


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


def test_fit_exponent() -> None:
    ns = [6, 25, 100, 250]
    assert bench.fit_exponent(ns, [3.0 * n**1.25 for n in ns]) == pytest.approx(1.25)
    assert bench.fit_exponent([10], [1.0]) is None
    assert bench.fit_exponent([10, 10], [1.0, 2.0]) is None


def test_a_small_run_completes_with_sane_figures() -> None:
    r = bench.run_one(6, seed=1, shape="grid", duration=120.0)
    assert r.completed and r.formations_done == r.formations == 1
    assert 0 < r.sim <= 120.0 and r.wall > 0 and r.ratio > 0
    assert r.peak_mb > 0 and r.msgs_per_robot_s > 0 and r.collisions == 0


def test_main_runs_sizes_and_fits_an_exponent(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(["--sizes", "6,12", "--duration", "15", "--in-process", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [r["n"] for r in out["rows"]] == [6, 12]
    assert all(r["sim"] == 15.0 and r["ratio"] > 0 and r["msgs_per_robot_s"] > 0 for r in out["rows"])
    assert math.isfinite(out["exponent"]) and math.isfinite(out["exponent_per_sim_s"])


def test_main_table_from_fresh_processes(capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(["--sizes", "6", "--duration", "5"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[:2] == ["N", "wall"]
    assert lines[1].split()[0] == "6"


@pytest.mark.parametrize("sizes", ["", "6,x", "1,6"])
def test_bad_sizes_are_one_line(sizes: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(["--sizes", sizes]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("--sizes") and len(err.splitlines()) == 1


def test_shapes_keep_their_spacing() -> None:
    for m in (6, 30, 77):
        for pts in (bench.grid_points(m), bench.ring_points(m)):
            assert len(pts) == m
            d = min(math.dist(a, b) for a, b in itertools.combinations(pts, 2))
            assert d == pytest.approx(bench.SPACING, rel=0.05) or d > bench.SPACING
