"""Sweeps on a Dask cluster (tools/study/cluster.py): the same results as the local pool,
nothing lost to a killed worker, Ctrl-C and re-runs, one-line errors.

The cluster is a ``dask scheduler`` and ``dask worker`` processes on 127.0.0.1 started
here (module-scoped: the tests share it) and killed at teardown, whatever happened; the
sweeps run as ``formation`` child processes, as a user runs them.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from formation.tools.launch.spawn import free_port
from formation.tools.study.cluster import identity, run_remote
from formation.tools.study.stress import _job

pytest.importorskip("distributed")       # the [cluster] extra (make test installs it)

ROOT = Path(__file__).resolve().parents[1]
CLI = [sys.executable, "-m", "formation.tools.cli"]
WALL = {"wall", "wall_time", "host", "scheduler"}     # the fields that name hosts or wall times
ENV = {**os.environ, "FORMATION_SCHEDULER_TIMEOUT": "5", "PYTHONUNBUFFERED": "1"}


class Dask:
    """A scheduler and workers on loopback, as child processes."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.procs = tmp, {}
        self.address = f"tcp://127.0.0.1:{free_port()}"
        port = self.address.rsplit(":", 1)[1]
        self.start("scheduler", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port", port,
                   "--no-dashboard")
        self.wait("scheduler", "Scheduler at:")

    def start(self, name: str, module: str, *argv: str) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")
        p = subprocess.Popen([sys.executable, "-m", module, *argv], cwd=self.tmp, stdout=log,
                             stderr=subprocess.STDOUT, env=ENV)
        log.close()
        self.procs[name] = p
        return p

    def worker(self, name: str) -> subprocess.Popen:
        # no nanny: the worker is the process, and killing it loses what it held
        p = self.start(name, "distributed.cli.dask_worker", self.address, "--nthreads", "1", "--no-nanny",
                       "--no-dashboard", "--host", "127.0.0.1")
        self.wait(name, "Registered to:")
        return p

    def wait(self, name: str, text: str, timeout: float = 60.0) -> None:
        end = time.monotonic() + timeout
        while text not in (self.tmp / f"{name}.log").read_text():
            assert self.procs[name].poll() is None, (self.tmp / f"{name}.log").read_text()
            assert time.monotonic() < end, f"{name}: no {text!r} in {timeout:.0f} s"
            time.sleep(0.2)

    def stop(self) -> None:
        for p in reversed(list(self.procs.values())):
            if p.poll() is None:
                p.kill()
            p.wait(timeout=10)


@pytest.fixture(scope="module")
def dask(tmp_path_factory: pytest.TempPathFactory):
    d = None
    try:
        d = Dask(tmp_path_factory.mktemp("dask"))
        d.worker("worker1")
        d.worker("worker2")
        yield d
    finally:
        if d is not None:
            d.stop()


def formation(*argv: str, timeout: float = 600) -> subprocess.CompletedProcess:
    return subprocess.run(CLI + list(argv), cwd=ROOT, capture_output=True, text=True, env=ENV, timeout=timeout)


def _strip(x):
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in WALL}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def results(out: Path) -> dict:
    return _strip(json.loads((out / "results.json").read_text()))


def folder(case_dir: Path) -> dict[str, bytes | dict]:
    """A run folder's files, the summary less its wall time (and its speed-up, sim / wall)."""
    files: dict[str, bytes | dict] = {}
    for f in sorted(case_dir.iterdir()):
        if f.name == "figures.json":            # the cluster client's record of a complete case
            continue
        if f.name == "summary.json":
            s = json.loads(f.read_text())
            files[f.name] = {k: v for k, v in s.items() if k not in ("wall_time", "speedup")}
        else:
            files[f.name] = f.read_bytes()
    return files


def test_a_local_sweep_never_imports_dask(tmp_path: Path) -> None:
    code = ("import sys\nfrom formation.tools.cli import main\n"
            f"assert main(['campaign', '--cases', '2', '--jobs', '1', '--out', {str(tmp_path)!r}]) == 0\n"
            "print('distributed' in sys.modules, 'dask' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-2:] == ["False", "False"]


def test_a_worker_with_other_code_is_refused() -> None:
    other = {**identity(), "source": "0123456789ab"}
    r = run_remote(_job, ("x", {}, 1, "unused"), other)
    assert r["mismatch"] == identity()                # it says what it runs, and runs nothing


def test_an_unreachable_or_bad_scheduler_is_one_line_and_exit_2(tmp_path: Path) -> None:
    for address in (f"tcp://127.0.0.1:{free_port()}", "nonsense", "tcp://127.0.0.1:port"):
        t0 = time.monotonic()
        r = formation("campaign", "--cases", "1", "--out", str(tmp_path / "out"), "--scheduler", address,
                      timeout=60)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and address in r.stderr, r.stderr
        assert time.monotonic() - t0 < 30


def test_a_campaign_on_the_cluster_is_the_local_one(dask: Dask, tmp_path: Path) -> None:
    local, remote = tmp_path / "local", tmp_path / "cluster"
    r = formation("campaign", "--cases", "1-20", "--jobs", "2", "--out", str(local))
    assert r.returncode in (0, 1), r.stderr
    r = formation("campaign", "--cases", "1-20", "--out", str(remote), "--scheduler", dask.address)
    assert r.returncode in (0, 1), r.stderr
    assert "20/20 cases" in r.stderr and "left" in r.stderr           # the progress line
    assert results(remote) == results(local)
    for c in range(1, 21):
        assert folder(remote / f"case{c}") == folder(local / f"case{c}"), f"case{c}"

    # a re-run with the same --out runs only what is missing: a case gone, one incomplete
    for f in (remote / "case3").iterdir():
        f.unlink()
    (remote / "case7" / "trace.jsonl").write_text("")
    r = formation("campaign", "--cases", "1-20", "--out", str(remote), "--scheduler", dask.address)
    assert r.returncode in (0, 1), r.stderr
    assert "18 case(s) already in --out, 2 to run" in r.stderr
    assert results(remote) == results(local)
    assert folder(remote / "case3") == folder(local / "case3")
    assert folder(remote / "case7") == folder(local / "case7")


def test_a_stress_and_a_bench_on_the_cluster_are_the_local_ones(dask: Dask, tmp_path: Path) -> None:
    for cmd in (["stress", "paper_switching", "--seeds", "1"],
                ["bench", "--sizes", "6", "--variants", "paper", "--paper-repeats", "0"]):
        local, remote = tmp_path / f"{cmd[0]}-local", tmp_path / f"{cmd[0]}-cluster"
        r = formation(*cmd, "--jobs", "2", "--out", str(local))
        assert r.returncode == 0, r.stderr
        r = formation(*cmd, "--out", str(remote), "--scheduler", dask.address)
        assert r.returncode == 0, r.stderr
        a, b = results(local), results(remote)
        if cmd[0] == "bench":        # timings, never compared: the runs' rows less those
            a, b = ([{k: v for k, v in run.items() if k not in ("ratio", "peak_mb")} for run in x["runs"]]
                    for x in (a, b))
        assert a == b
        runs = sorted(p.parent for p in local.rglob("summary.json"))
        assert runs
        for run in runs:
            assert folder(remote / run.relative_to(local)) == folder(run), run


def test_a_worker_killed_mid_sweep_loses_no_case(dask: Dask, tmp_path: Path) -> None:
    victim = dask.worker("worker3")
    out = tmp_path / "out"
    p = subprocess.Popen(CLI + ["campaign", "--cases", "21-30", "--out", str(out), "--scheduler", dask.address],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
    try:
        end = time.monotonic() + 300
        while len(list(out.glob("case*/figures.json"))) < 2:
            assert p.poll() is None and time.monotonic() < end
            time.sleep(0.1)
        victim.send_signal(signal.SIGKILL)
        _, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode in (0, 1), err
    r = json.loads((out / "results.json").read_text())
    assert [x["case"] for x in r["results"]] == list(range(21, 31))       # each once, in order
    assert not r["partial"] and not any("error" in " ".join(x["problems"]) for x in r["results"])
    assert "10/10 cases" in err
    assert "Remove worker" in (dask.tmp / "scheduler.log").read_text()     # the scheduler saw it go


def test_ctrl_c_cancels_and_leaves_a_partial_results_json(dask: Dask, tmp_path: Path) -> None:
    out = tmp_path / "out"
    # SIGINT as a terminal's Ctrl-C sends it (a shell may have had the test ignore it: restore it)
    p = subprocess.Popen(CLI + ["campaign", "--cases", "31-50", "--out", str(out), "--scheduler", dask.address],
                         cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV,
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        end = time.monotonic() + 300
        while not list(out.glob("case*/figures.json")):
            assert p.poll() is None and time.monotonic() < end
            time.sleep(0.1)
        p.send_signal(signal.SIGINT)
        _, err = p.communicate(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    r = json.loads((out / "results.json").read_text())
    done = [x["case"] for x in r["results"]]
    assert r["partial"] is True and done and done == sorted(set(done)) and len(done) < 20
