"""Sweeps on a Dask cluster: ``formation stress | campaign | bench --scheduler tcp://HOST:8786``.

Every case becomes one task on the cluster's workers, run in the worker's process exactly
as the local pool runs it (the same function, ``stress._job`` or ``bench.case``), but in a
temporary folder: what travels out is the scenario (a dict) and the seed, what comes back
is the figures and the run folder's files as bytes, which the client writes under
``--out``.  So the workers need no shared filesystem and nothing of the client's cwd, and
the folders are the local run's byte for byte (in-memory runs are deterministic by seed).

A task's key names the function, the case and a digest of its scenario: a worker lost
mid-task has its tasks rescheduled by Dask under the same key, and the client keeps one
result per case, so nothing is lost or counted twice.  Beside each case's files the client
writes ``figures.json`` (the key, the files' sizes, the figures) last: a re-run with the
same ``--out`` takes a case whose figures.json matches its key and files as done, and runs
only the rest.  A worker with another formation version or source is refused (one line).

Dask is an optional extra (``pip install 'formation[cluster]'``), imported only here and
only when ``--scheduler`` is given.
"""

from __future__ import annotations

import functools
import hashlib
import json
import os
import platform
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import formation

CONNECT_TIMEOUT = 10.0      # s to reach the scheduler and to see a first worker
RETRIES = 1                 # a task that raises (never a run's own error: that is a result) runs once more
FIGURES = "figures.json"    # written last in each case folder: the case is complete
SOURCES = ("agents", "scenarios", "transport", "world", "tools")

Work = tuple[Any, ...]      # (label, scenario dict, seed, out folder, ...): the out folder at index 3


class ClusterError(Exception):
    """The scheduler cannot be reached, has no workers, or a worker runs other code: one line."""


@functools.cache
def identity() -> dict[str, str]:
    """This process's formation: its version and a digest of its Python source (a changed
    file without a new version number is other code all the same)."""
    root = Path(formation.__file__).resolve().parent
    h = hashlib.sha256()
    for f in [root / "__init__.py"] + [f for sub in SOURCES for f in sorted((root / sub).rglob("*.py"))]:
        h.update(f.relative_to(root).as_posix().encode() + b"\0" + f.read_bytes() + b"\0")
    return {"formation": formation.__version__, "source": h.hexdigest()[:12], "python": platform.python_version()}


def _differs(theirs: dict[str, str], mine: dict[str, str]) -> bool:
    return theirs.get("formation") != mine["formation"] or theirs.get("source") != mine["source"]


def _mismatch(where: str, theirs: dict[str, str], mine: dict[str, str]) -> ClusterError:
    return ClusterError(f"worker {where} runs formation {theirs.get('formation')} (source {theirs.get('source')}), "
                        f"this client {mine['formation']} (source {mine['source']}): install the same on every machine")


def case_key(fn: Callable, work: Work) -> str:
    """One key per (function, case, scenario): the same key is the same task, whoever submits it."""
    label, data, seed = work[:3]
    digest = hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:10]
    return f"{fn.__module__.rsplit('.', 1)[-1]}.{fn.__name__}-{label}-{seed}-{digest}"


def run_remote(fn: Callable[[Work], dict[str, Any]], work: Work, expect: dict[str, str]) -> dict[str, Any]:
    """On a worker: ``fn`` on the case, in a temporary folder; its figures and files' bytes."""
    mine = identity()
    if _differs(mine, expect):
        return {"mismatch": mine, "host": socket.gethostname()}
    with tempfile.TemporaryDirectory(prefix="formation-case-") as tmp:
        run_dir = Path(tmp) / "run"
        figures = fn((*work[:3], str(run_dir), *work[4:]))
        files = {p.relative_to(run_dir).as_posix(): p.read_bytes()
                 for p in sorted(run_dir.rglob("*")) if p.is_file()} if run_dir.is_dir() else {}
    return {"figures": figures, "files": files, "host": socket.gethostname()}


def done_before(work: Work, key: str) -> dict[str, Any] | None:
    """The figures of a case this ``--out`` already holds complete, else None."""
    out = Path(work[3])
    try:
        rec = json.loads((out / FIGURES).read_text())
        if rec["key"] != key or any((out / f).stat().st_size != n for f, n in rec["files"].items()):
            return None
        return rec["figures"]
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _write(out: Path, key: str, res: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    for rel, data in res["files"].items():
        (out / rel).parent.mkdir(parents=True, exist_ok=True)
        (out / rel).write_bytes(data)
    if "error" not in res["figures"]:       # an error is run again next time
        rec = {"key": key, "files": {f: len(b) for f, b in res["files"].items()}, "figures": res["figures"]}
        (out / FIGURES).write_text(json.dumps(rec, indent=1) + "\n")


class Cluster:
    """A connection to a Dask scheduler whose workers run formation's code as this client does."""

    def __init__(self, address: str, what: str, timeout: float = CONNECT_TIMEOUT, log=print) -> None:
        try:
            import distributed
        except ImportError:
            raise ClusterError("--scheduler needs Dask: pip install 'formation[cluster]'") from None
        self.address, self.what, self.log = address, what, log
        self.mine = identity()
        try:
            from distributed.comm.addressing import parse_address, parse_host_port
            parse_host_port(parse_address(address)[1])
        except (ValueError, TypeError) as exc:
            raise ClusterError(f"--scheduler {address}: not a scheduler address, want tcp://HOST:PORT "
                               f"({exc})") from None
        try:
            self.client = distributed.Client(address, timeout=timeout, set_as_default=False)
        except Exception as exc:
            why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ClusterError(f"--scheduler {address}: cannot reach the scheduler ({why})") from None
        try:
            self.client.wait_for_workers(1, timeout=timeout)
            for where, theirs in self.client.run(identity).items():
                if _differs(theirs, self.mine):
                    raise _mismatch(where, theirs, self.mine)
        except ClusterError:
            self.close()
            raise
        except Exception as exc:
            self.close()
            why = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            raise ClusterError(f"--scheduler {address}: no worker within {timeout:.0f} s ({why})") from None
        self.workers = sum(self.client.nthreads().values())

    def close(self) -> None:
        try:
            self.client.close(timeout=5)
        except Exception:   # closing is best effort: the sweep's outcome is already decided
            pass

    def run(self, work: list[Work], fn: Callable[[Work], dict[str, Any]],
            failed: Callable[[dict[str, Any]], bool] = lambda f: "error" in f) -> Iterator[tuple[int, dict[str, Any]]]:
        """(index in ``work``, figures) as the cases finish, each one's files written under
        its out folder first; the cases ``--out`` already holds come first, not run again.
        Closing the iterator (Ctrl-C included) cancels what is left and closes the client."""
        import distributed

        keys = [case_key(fn, w) for w in work]
        todo, n_failed, n_done = [], 0, 0
        futures: dict[Any, int] = {}          # submitted, not yet back
        try:
            for i, w in enumerate(work):
                fig = done_before(w, keys[i])
                if fig is None:
                    todo.append(i)
                    continue
                n_done += 1
                n_failed += failed(fig)
                yield i, fig
            if n_done:
                self.log(f"formation {self.what}: {n_done} case(s) already in --out, {len(todo)} to run "
                         f"on {self.workers} worker(s)", file=sys.stderr)
            futures.update({self.client.submit(run_remote, fn, work[i], self.mine, key=keys[i], retries=RETRIES): i
                            for i in todo})
            t0, ran = time.monotonic(), 0
            for fut in distributed.as_completed(list(futures), loop=self.client.loop):
                i = futures.pop(fut)
                try:
                    res = fut.result()
                except Exception as exc:          # e.g. KilledWorker: the case took down workers thrice
                    res = {"figures": {"label": work[i][0], "seed": work[i][2],
                                       "error": f"{type(exc).__name__}: {exc}"}, "files": {}, "host": None}
                if "mismatch" in res:
                    raise _mismatch(res["host"], res["mismatch"], self.mine)
                _write(Path(work[i][3]), keys[i], res)
                fig = {**res["figures"], "host": res["host"]}
                ran, n_done, n_failed = ran + 1, n_done + 1, n_failed + failed(fig)
                left = (time.monotonic() - t0) / ran * (len(work) - n_done)
                self.log(f"formation {self.what}: {n_done}/{len(work)} cases, {n_failed} failed, "
                         f"~{left:.0f} s left", file=sys.stderr)
                yield i, fig
        finally:
            if futures:
                self.client.cancel(list(futures), force=True)
            self.close()


def connect(address: str, what: str, log=print) -> Cluster:
    """``Cluster(address)`` with the environment's ``FORMATION_SCHEDULER_TIMEOUT`` (s), if set."""
    timeout = float(os.environ.get("FORMATION_SCHEDULER_TIMEOUT", CONNECT_TIMEOUT))
    return Cluster(address, what, timeout=timeout, log=log)
