"""Golden traces: the in-memory runs below are byte-for-byte what they were when these digests
were taken.  A change of behaviour — any robot, world, bus or trace change that moves one
float — fails here, so that it is made on purpose: re-run, check the runs (formation verify,
the stress and campaign figures), and update the digest in the same commit that explains why.

A run gives the same bytes on any x86-64 processor: nothing on its path goes through the
BLAS (OpenBLAS picks its kernels per processor, with or without fused multiply-adds) or
through numpy's SIMD transcendentals (its own on AVX-512); world/dynamics.py takes sines
and angles from the C library, agents/placement.py turns its points in plain floats.
``test_traces_do_not_depend_on_the_processor`` holds that: runs on the plainest kernels
(OpenBLAS's Prescott, numpy's SIMD dispatch off) must give the same digests.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys

import pytest

from formation.scenarios.load import from_dict, load
from formation.scenarios.shipped import shipped
from formation.tools.launch.run import run
from formation.tools.study.bench import variant_scenario

GOLDEN = {
    ("paper_switching", 1): "f41faefd88485d55921626ace1216307fc8f4c4092c598ffbd06ab186da1d137",
    ("paper_switching_team", 2): "3c460a03fdec566a3ec01a3083daa0431acb82ae4505780606053df64cd4ee6b",
    ("paper_path_following", 1): "6b9c8fad723daa0207b1ff7d83e28223903615ee3307fe244ce6afee40b53b58",
    ("stress/loss30", 3): "6de5b0de40ea8658ffcababe1d07609d61f835e14e86719194781da3f5352994",
    ("stress/crash_surplus", 2): "99de7706637c4b7365e0b5405fea26a772734d263a4db197fe7d0aafbd931a68",
    ("stress/partition", 2): "02a0e21a43f4ff490d276430724c91295415f6e6f9dec3b0b9fba6a12889caf8",
}
BENCH_25_CHOICE = "5c082d0b4f2a029c7322bbcd48b941525f29016ade53a8f1466e621d2921e4f2"


# The plainest kernels: OpenBLAS's for the oldest x86-64 it knows, numpy's SIMD dispatch
# off (names of numpy 2.4, X86_V3 = AVX2 + FMA3, X86_V4 = AVX-512, and of numpy 1.x).
PLAIN_KERNELS = {
    "OPENBLAS_CORETYPE": "Prescott",
    "NPY_DISABLE_CPU_FEATURES": "X86_V3 X86_V4 AVX512_ICL AVX512_SPR AVX2 FMA3 AVX512F AVX512CD AVX512_SKX "
                                "AVX512_CLX AVX512_CNL",
}
_PLAIN_RUN = """
import hashlib, sys, tempfile
from pathlib import Path
from formation.scenarios.load import load
from formation.scenarios.shipped import shipped
from formation.tools.launch.run import run
for name, seed in [(a, int(b)) for a, b in (x.split(":") for x in sys.argv[1:])]:
    with tempfile.TemporaryDirectory() as d:
        run(load(shipped()[name]), seed=seed, out=Path(d))
        print(name, seed, hashlib.sha256((Path(d) / "trace.jsonl").read_bytes()).hexdigest())
"""


def _digest(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.mark.parametrize(("name", "seed"), list(GOLDEN), ids=[f"{n}-seed{s}" for n, s in GOLDEN])
def test_shipped_scenario_trace_is_unchanged(name: str, seed: int, tmp_path) -> None:
    run(load(shipped()[name]), seed=seed, out=tmp_path)
    assert _digest(tmp_path / "trace.jsonl") == GOLDEN[(name, seed)]


def test_traces_do_not_depend_on_the_processor() -> None:
    """The team view's placement (where the BLAS was) and a partition (where a robot at the
    edge of radio range turns a last bit of a sine into another run) on the plainest
    kernels: the digests this machine's own kernels must give too."""
    cases = [("paper_switching_team", 2), ("stress/partition", 2)]
    out = subprocess.run([sys.executable, "-c", _PLAIN_RUN, *(f"{n}:{s}" for n, s in cases)],
                         env={**os.environ, **PLAIN_KERNELS}, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    got = dict(((n, int(s)), d) for n, s, d in (line.split() for line in out.stdout.splitlines()))
    assert got == {c: GOLDEN[c] for c in cases}


@pytest.mark.slow
def test_bench_25_robots_choice_trace_is_unchanged(tmp_path) -> None:
    run(from_dict(variant_scenario(25, "choice", 1), "<bench choice 25>"), seed=1, out=tmp_path)
    assert _digest(tmp_path / "trace.jsonl") == BENCH_25_CHOICE
