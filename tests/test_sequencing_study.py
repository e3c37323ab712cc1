"""The eq. 11 switching study (tools/study/sequencing_study.py): runs, deterministic, honest counts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from formation.agents.sequencing import PIEstimator
from formation.tools.cli import main
from formation.tools.study.sequencing_study import EulerPIEstimator, _summary, connected_graph, run_trial, study


@pytest.fixture(scope="module")
def small() -> dict:
    return study(trials=30, seed=3)


def test_small_study_sane(small: dict) -> None:
    for key in ("estimate_only", "confirmed"):
        s = small[key]
        assert 0 <= s["early_trials"] <= 30
        assert s["early_share"] == s["early_trials"] / 30
        assert s["max_lead"] >= 0.0
        assert s["never"] == 0
    assert small["confirmed"]["early_trials"] == 0
    assert small["confirmed"]["early_switches"] == 0
    assert small["confirmed"]["max_lead"] == 0.0
    assert small["confirmed"]["mean_delay"] >= 0.0
    # the confirmed switch can only come at or after the estimate-only one
    assert small["confirmed"]["mean_delay"] >= small["estimate_only"]["mean_delay"]
    assert small["board_full_max"] is not None and small["board_full_max"] < 5.0


def test_deterministic(small: dict) -> None:
    assert study(trials=30, seed=3) == small
    assert study(trials=5, seed=4, keep_trials=True) == study(trials=5, seed=4, keep_trials=True)


def test_loss_and_euler_keep_confirmed_safe() -> None:
    for euler in (False, True):
        r = study(trials=30, seed=3, loss=0.3, euler=euler)
        assert r["confirmed"]["early_trials"] == 0
        assert 0 <= r["estimate_only"]["early_trials"] <= 30
        assert r["confirmed"]["never"] == 0


def test_same_graphs_and_done_times_across_loss() -> None:
    a = study(trials=4, seed=9, keep_trials=True)["trials"]
    b = study(trials=4, seed=9, loss=0.3, euler=True, keep_trials=True)["trials"]
    assert [t["done"] for t in a] == [t["done"] for t in b]
    assert [t["degrees"] for t in a] == [t["degrees"] for t in b]


def test_switch_times_after_last_done_for_confirmed() -> None:
    for tr in study(trials=10, seed=1, loss=0.2, keep_trials=True)["trials"]:
        for est, conf in zip(tr["estimate"], tr["confirmed"], strict=True):
            assert est is not None and conf is not None
            assert conf >= est
            assert conf >= tr["last_done"]


def test_stopping_once_all_recorded_changes_nothing() -> None:
    for k, (loss, euler) in enumerate([(0.0, False), (0.3, False), (0.3, True)]):
        args = (6, 1.2, 2.0, 25.0, 0.5, 0.1, (5.0, 30.0), loss, 20.0, euler)
        early = run_trial(np.random.default_rng(k), *args)
        full = run_trial(np.random.default_rng(k), *args, stop_early=False)
        assert early == full


def test_summary_counts_early_confirmed_switches_honestly() -> None:
    trials = [{"last_done": 10.0, "estimate": [4.0, 12.0], "confirmed": [9.5, 12.0]},
              {"last_done": 20.0, "estimate": [21.0, None], "confirmed": [22.0, 23.0]}]
    s = _summary(trials, "confirmed")
    assert (s["early_trials"], s["early_switches"], s["max_lead"]) == (1, 1, 0.5)
    e = _summary(trials, "estimate")
    assert (e["early_trials"], e["max_lead"], e["never"]) == (1, 6.0, 1)
    assert e["mean_delay"] == pytest.approx((-6.0 + 2.0 + 1.0) / 3)


def test_connected_graph_is_connected() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        pos, nbrs = connected_graph(rng, 6, 1.2, 2.0)
        assert pos.shape == (6, 2)
        for i, nb in enumerate(nbrs):
            for j in nb:
                assert i in nbrs[j]
                assert np.hypot(*(pos[i] - pos[j])) < 1.2


def test_euler_matches_estimator_when_it_takes_one_substep() -> None:
    # d = 1, k_z = 0.5, dt = 0.04: dt * (2 d + k_z) / 0.25 = 0.4, so PIEstimator takes one step
    a, b = PIEstimator(1.0, 0.5), EulerPIEstimator(1.0, 0.5)
    rng = np.random.default_rng(1)
    for k in range(200):
        nz, ne = [float(rng.uniform())], [float(rng.normal())]
        w = 1.0 if k < 100 else 0.0
        assert a.step(0.04, w, nz, ne) == b.step(0.04, w, nz, ne)
        assert (a.z, a.eta) == (b.z, b.eta)


def test_euler_differs_from_substepped_when_stiff() -> None:
    a, b = PIEstimator(1.0, 0.5), EulerPIEstimator(1.0, 0.5)
    nz, ne = [0.0] * 5, [0.1] * 5
    assert a.step(0.04, 1.0, nz, ne) != b.step(0.04, 1.0, nz, ne)


def test_main_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "s.json"
    assert main(["sequencing-study", "--trials", "3", "--both", "--loss", "0", "0.3", "--json", str(out)]) == 0
    runs = json.loads(out.read_text())["runs"]
    assert [(r["params"]["integrator"], r["params"]["loss"]) for r in runs] == [
        ("substep", 0.0), ("substep", 0.3), ("euler", 0.0), ("euler", 0.3)]
    assert "confirmed" in capsys.readouterr().out
