"""tools/view/plot.py: Fig. 3-style snapshots of a run folder."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from formation.agents.placement import place
from formation.scenarios.load import from_dict
from formation.tools.cli.main import main
from formation.tools.launch.run import run
from formation.tools.view.plot import panels, plot_run
from formation.tools.view.tracefile import read_trace, targets
from formation.world.ledger import kabsch

PNG = b"\x89PNG\r\n\x1a\n"
TRIANGLE = [[0.0, 0.0], [0.4, 0.0], [0.2, 0.3464]]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real 3-robot run: a triangle, then a pair (one robot left without a role)."""
    sc = from_dict({
        "name": "plot-test", "seed": 3, "duration": 120.0,
        "robots": {"count": 3, "start": [[0.0, 0.0, 0.0], [0.3, 0.0, 1.57], [0.15, 0.3, 3.14]]},
        "formations": [{"name": "triangle", "points": TRIANGLE},
                       {"name": "pair", "points": [[0.0, 0.0], [0.4, 0.0]]}],
    })
    out = tmp_path_factory.mktemp("plot") / "run"
    summary = run(sc, seed=3, out=out)
    assert summary["completed"], summary
    return out


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == PNG
    return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")


def test_plot_run_writes_png_with_a_panel_per_completed_formation(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    pans = panels(run_dir)
    assert [p.name for p in pans] == ["start", "triangle", "pair"]
    assert pans[0].t == 0.0
    assert [p.t for p in pans[1:]] == [f["completed_at"] for f in summary["formations"]]
    assert [p.formation for p in pans] == [None, 0, 1]
    path = plot_run(run_dir)
    assert path == run_dir / "snapshots.png"
    w, h = _png_size(path)
    assert w > 2 * h          # three panels side by side


def test_plot_run_out_argument_and_cli(
    run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "sub" / "fig.png"
    assert plot_run(run_dir, out) == out
    assert out.read_bytes().startswith(PNG)
    assert main(["plot", str(run_dir), "--out", str(tmp_path / "cli.png")]) == 0
    assert (tmp_path / "cli.png").read_bytes().startswith(PNG)
    assert "wrote" in capsys.readouterr().out


def test_targets_from_placement_events_match_where_the_robots_stopped(run_dir: Path) -> None:
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = read_trace(run_dir / "trace.jsonl")
    tol = tr.header["tolerance"]
    for p in panels(run_dir)[1:]:
        asg = summary["formations"][p.formation]["assignment"]
        xy = tr.poses[np.searchsorted(tr.times, p.t, side="right") - 1, :, :2]
        tgt = targets(tr, p.formation, p.t, asg, xy)
        assert len(tgt) == len(tr.header["formations"][p.formation]["points"])
        for i, r in enumerate(asg):
            if r is not None:
                assert math.dist(xy[i], tgt[r]) <= tol + 1e-3, (p.name, i, r)
    assert summary["formations"][1]["assignment"].count(None) == 1


def test_kabsch_recovers_a_rigid_motion() -> None:
    tpl = np.array(TRIANGLE + [[0.1, 0.1]])
    world = np.array(place(tpl.tolist(), (2.0, -1.0), (math.cos(0.7), math.sin(0.7))))
    roles = [0, 1, 2]
    np.testing.assert_allclose(kabsch(tpl, tpl[roles], world[roles]), world, atol=1e-9)


def _synthetic(run_dir: Path) -> None:
    """A run that completed its first formation and not its second, with no placement events."""
    run_dir.mkdir()
    n, frames = 3, 50
    start = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    goal = np.array(place(TRIANGLE, (2.0, 2.0), (0.0, 1.0)))
    lines = [{"type": "header", "robots": n, "diameter": 0.12, "tolerance": 0.05,
              "formations": [{"name": "triangle", "points": TRIANGLE}, {"name": "line", "points": TRIANGLE}]}]
    for k in range(frames):
        a = k / (frames - 1)
        xy = (1 - a) * start + a * goal
        lines.append({"type": "frame", "t": k * 0.1, "poses": [[x, y, a] for x, y in xy.tolist()]})
    lines.append({"type": "event", "t": 1.0, "robot": 0, "kind": "role", "epoch": 0, "role": 0})
    (run_dir / "trace.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    (run_dir / "summary.json").write_text(json.dumps({
        "scenario": "synthetic", "seed": 0, "completed": False,
        "formations": [{"name": "triangle", "completed_at": 4.9, "assignment": [0, 1, 2]},
                       {"name": "line", "completed_at": None, "assignment": None}]}))


def test_incomplete_run_without_placement_events_falls_back_to_a_fit(tmp_path: Path) -> None:
    d = tmp_path / "run"
    _synthetic(d)
    assert [p.name for p in panels(d)] == ["start", "triangle"]
    tr = read_trace(d / "trace.jsonl")
    assert tr.placements == {}
    tgt = targets(tr, 0, 4.9, [0, 1, 2], tr.poses[-1, :, :2])
    np.testing.assert_allclose(tgt, place(TRIANGLE, (2.0, 2.0), (0.0, 1.0)), atol=1e-4)
    w, h = _png_size(plot_run(d))
    assert 1.5 * h < w < 3 * h    # two panels


def test_cli_plot_without_trace_exits_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "trace.jsonl" in err
    assert not (tmp_path / "snapshots.png").exists()
