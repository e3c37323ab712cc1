"""Golden traces: the in-memory runs below are byte-for-byte what they were when these digests
were taken.  A change of behaviour — any robot, world, bus or trace change that moves one
float — fails here, so that it is made on purpose: re-run, check the runs (formation verify,
the stress and campaign figures), and update the digest in the same commit that explains why.

A run is byte-for-byte reproducible on one machine, not across processors: numpy's BLAS
(OpenBLAS picks its kernels for the CPU it finds) and its SIMD loops may round the last bit
differently, and a partition run or the team view's placement then drifts.  A golden
therefore lists one digest per processor family it was taken on (``INTEL``: an Intel Xeon
with AVX-512; ``AMD``: an AMD EPYC with AVX2), and the run must give one of them.  Update
every digest of a golden together: one taken on one family only, with the others dropped.
"""

from __future__ import annotations

import hashlib

import pytest

from formation.scenarios.load import from_dict, load
from formation.scenarios.shipped import shipped
from formation.tools.launch.run import run
from formation.tools.study.bench import variant_scenario

GOLDEN = {
    ("paper_switching", 1): "0128233e16223a99ac1b49ef6ed2e14d8215781f592f1bc7f486074fec1bbcca",
    ("paper_switching_team", 2): "85cbcb78e965787c18f1c535323d489605f948fbd378c8aa3ca3d921c2b3e458",
    ("paper_path_following", 1): "a1c9916c3152ae13b173c6a78f1f68ad175b76fddbbcd732e559ad821f9b526c",
    ("stress/loss30", 3): "cc92a53e65b01a00012f8ee42552341d0baaceed8d391ee6080c34c98067e472",
    ("stress/crash_surplus", 2): "c6a635d29971a101d1fff6e2e5f4c3242f851fa1195bf4e42f8cbd6dc222104c",
    ("stress/partition", 2): (
        "02d9ef76a771467daf9540e96af7fbd13b41ef19e99f26d90f844ec8b5da5c36",    # INTEL
        "c3829ffe587224c6334c6879ea80fab7f04b5519abe29d717f5d248c48c04242",    # AMD
    ),
}
BENCH_25_CHOICE = (
    "296617a8dfb945dd4d2772125327f832dd39cb1b14f93502fd3327fd521185a9",        # INTEL
    "7a2960d5b7b41948566ea4096019ead489aec55340bd5f6cbb39c817828214f3",        # AMD
)


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _known(golden: str | tuple[str, ...]) -> tuple[str, ...]:
    """The digests a golden accepts: one per processor family it was taken on."""
    return (golden,) if isinstance(golden, str) else golden


@pytest.mark.parametrize(("name", "seed"), list(GOLDEN), ids=[f"{n}-seed{s}" for n, s in GOLDEN])
def test_shipped_scenario_trace_is_unchanged(name: str, seed: int, tmp_path) -> None:
    run(load(shipped()[name]), seed=seed, out=tmp_path)
    assert _digest(tmp_path / "trace.jsonl") in _known(GOLDEN[(name, seed)])


@pytest.mark.slow
def test_bench_25_robots_choice_trace_is_unchanged(tmp_path) -> None:
    run(from_dict(variant_scenario(25, "choice", 1), "<bench choice 25>"), seed=1, out=tmp_path)
    assert _digest(tmp_path / "trace.jsonl") in _known(BENCH_25_CHOICE)
