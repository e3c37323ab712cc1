"""Golden traces: the in-memory runs below are byte-for-byte what they were when these digests
were taken.  A change of behaviour — any robot, world, bus or trace change that moves one
float — fails here, so that it is made on purpose: re-run, check the runs (formation verify,
the stress and campaign figures), and update the digest in the same commit that explains why.
"""

from __future__ import annotations

import hashlib

import pytest

from formation.scenarios.load import from_dict, load
from formation.scenarios.shipped import shipped
from formation.tools.launch.run import run
from formation.tools.study.bench import variant_scenario

GOLDEN = {
    ("paper_switching", 1): "d68084c9b7983562b6b04cfc26d9795e83180f1bdd79425ead2e28e5c5575459",
    ("paper_switching_team", 2): "85cbcb78e965787c18f1c535323d489605f948fbd378c8aa3ca3d921c2b3e458",
    ("paper_path_following", 1): "a1c9916c3152ae13b173c6a78f1f68ad175b76fddbbcd732e559ad821f9b526c",
    ("stress/loss30", 3): "5fee5168bdbad74274950daa7602a7a58a84562201ca69bd4925fd3344bbfe16",
    ("stress/crash_surplus", 2): "c513e2100ef1d3e8b3b2968642b25d7ed5c54eb35ecdda5117bc6cb01a855796",
    ("stress/partition", 2): "1b0c1ccffce294b5085214056a5e9b83f77eec86c3147b12dd9a7bd443c99dd3",
}
BENCH_25_CHOICE = "296617a8dfb945dd4d2772125327f832dd39cb1b14f93502fd3327fd521185a9"


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize(("name", "seed"), list(GOLDEN), ids=[f"{n}-seed{s}" for n, s in GOLDEN])
def test_shipped_scenario_trace_is_unchanged(name: str, seed: int, tmp_path) -> None:
    run(load(shipped()[name]), seed=seed, out=tmp_path)
    assert _digest(tmp_path / "trace.jsonl") == GOLDEN[(name, seed)]


@pytest.mark.slow
def test_bench_25_robots_choice_trace_is_unchanged(tmp_path) -> None:
    run(from_dict(variant_scenario(25, "choice", 1), "<bench choice 25>"), seed=1, out=tmp_path)
    assert _digest(tmp_path / "trace.jsonl") == BENCH_25_CHOICE
