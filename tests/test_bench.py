"""``formation bench --quick``: it runs every variant at small sizes and its figures are
sane.  No timing is asserted: timings are figures to read, not to test."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from formation.tools.cli.main import main
from formation.tools.study import bench


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, dict, str]:
    out = tmp_path_factory.mktemp("bench")
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["bench", "--quick", "--out", str(out)])
    return code, json.loads((out / "results.json").read_text()) | {"_out": str(out)}, buf.getvalue()


def test_quick_bench_runs_every_variant_and_size(quick: tuple[int, dict, str]) -> None:
    code, res, text = quick
    assert code == 0
    got = {(r["n"], r["variant"]) for r in res["rows"]}
    assert got == {(n, v) for n in bench.QUICK_SIZES for v in bench.VARIANTS}
    assert (Path(res["_out"]) / "bench.png").stat().st_size > 10_000
    for r in res["rows"]:
        assert r["completed"] and r["formations_done"] == r["formations_total"] == 3
        assert r["collisions"] == 0 and r["min_separation"] >= 0.12
        assert r["sim"] > 0 and r["wall"] > 0 and r["peak_mb"] > 10 and r["msgs_per_robot_s"] > 0
    # the table carries a line per run, the paper scenario and the machine
    assert sum(line.split()[:1] in (["6"], ["12"]) for line in text.splitlines()) >= 2 * len(bench.VARIANTS)
    assert "paper scenario in-memory" in text and "machine:" in text
    assert res["paper_scenario"]["ratio_median"] > 0 and math.isfinite(res["exponent_wall_per_sim_s"])
    # and the floor under it: the same run with robots that think nothing, at both rates
    floor = res["paper_scenario"]["floor"]
    assert len(floor) == 2 and all(f["ratio"] > 0 and f["radio_messages"] > 0 for f in floor)
    assert "its floor, robots that think nothing" in text


def test_quick_bench_figures_are_sane(quick: tuple[int, dict, str]) -> None:
    _, res, _ = quick
    for run in res["runs"]:
        for f in run["formations"]:
            # no robot outruns v_max: completion can never beat the bottleneck bound
            assert f["time_ratio"] >= 1.0
            # robots stop within the tolerance short of their points, so a little under 1 is possible
            assert 0.6 < f["cost_ratio"] < 10.0
            if run["variant"] != "optimal":
                assert f["agree_time"] > 0 and f["agree_broadcasts"] > 0
                assert f["centroid_error"] < 0.05 and f["axis_error_deg"] < 5.0
    rows = {(r["n"], r["variant"]): r for r in res["rows"]}
    for n in bench.QUICK_SIZES:
        # the all-knowing planner is the floor, and agreeing on moments is quicker than iterating
        # (up to how far short of their points, within the tolerance, the robots stopped)
        assert rows[n, "optimal"]["cost_ratio"] <= min(rows[n, v]["cost_ratio"] for v in bench.VARIANTS) + 0.05
        assert rows[n, "moments"]["agree_time"] < rows[n, "paper"]["agree_time"]
        # gathering the starts on the board is quicker still than a consensus round
        assert rows[n, "team"]["agree_time"] < rows[n, "moments"]["agree_time"]


@pytest.mark.parametrize("argv", [["--sizes", "6,x"], ["--sizes", "2"], ["--variants", "paper,magic"],
                                  ["--jobs", "0"], ["--bogus"]])
def test_bad_bench_flags_are_one_line(argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--out", str(tmp_path / "b"), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and err.startswith("formation")


def test_fit_exponent() -> None:
    ns = [6, 25, 100, 250]
    assert bench.fit_exponent(ns, [3.0 * n**1.25 for n in ns]) == pytest.approx(1.25)
    assert bench.fit_exponent([10], [1.0]) is None
    assert bench.fit_exponent([10, 10], [1.0, 2.0]) is None


def test_the_default_plan_leaves_the_slow_variants_out_at_250() -> None:
    every = bench.plan(list(bench.SIZES), list(bench.VARIANTS))
    default = bench.plan(list(bench.SIZES), list(bench.VARIANTS), every=False)
    assert len(every) == len(bench.SIZES) * len(bench.VARIANTS)
    assert {v for n, v in default if n == 250} == set(bench.AT_LARGE)
    assert {(n, v) for n, v in default if n <= bench.LARGE} == {(n, v) for n, v in every if n <= bench.LARGE}
    assert default[0][0] == 250                  # the long ones first


def test_floor_runs_the_same_sim_time_with_idle_robots() -> None:
    """tools/bench_floor: the real run, then robots that only receive and broadcast for the
    same sim time — at twice the broadcast rate about twice the radio messages."""
    from formation.tools.study.bench_floor import floor

    real, moving, agreeing = floor("scenarios/paper_switching.toml", repeats=1)
    assert real["sim"] == moving["sim"] == agreeing["sim"] > 0
    assert 1.7 < agreeing["delivered"] / moving["delivered"] < 2.3
    assert moving["delivered"] > 0.3 * real["delivered"]


@pytest.mark.parametrize("spec", ["no/such/scenario.toml", "6:bogus", "1:team"])
def test_floor_bad_scenario_is_one_line(spec: str, capsys) -> None:
    assert main(["bench-floor", spec]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and spec in err[0]
