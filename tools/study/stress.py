"""``formation stress``: run a matrix of scenarios x seeds and say where the team breaks.

    formation stress scenarios/stress/ --seeds 1-20 --out runs/stress [--jobs 2 | --scheduler tcp://HOST:8786]

A folder stands for its scenarios of up to 30 robots (the default matrix takes minutes);
a larger one — ``scenarios/stress/channel100.toml``, minutes a run — runs when its file
is named.

Each scenario runs for every seed, and once more per seed as its fault-free twin (no
loss, delay, duplicates or faults; the same robots, shapes and sensing), so that "time
to finish" can be given relative to the run the network did not disturb.  Runs go to a
pool of worker processes (one per core by default), or with ``--scheduler`` to a Dask
cluster's workers (tools/study/cluster.py).  Everything is judged from the
runs' files (tools/study/analysis.py).  Writes ``results.json`` and ``stress.png``
(completion rate and finish time against loss rate), prints one row per scenario.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import signal
import statistics
import sys
import time
import tomllib
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

from formation.scenarios.load import ScenarioError, from_dict, load
from formation.tools.view.figures import draw, stress_figure


def parse_seeds(text: str) -> list[int]:
    """``1-20``, ``3``, ``1,4,9`` or ``1-5,10``."""
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        if not part:
            continue
        lo, _, hi = part.partition("-")
        if not lo.isdigit() or (hi and not hi.isdigit()):
            raise ValueError(f"--seeds: expected e.g. 1-20 or 1,4,9, got {text!r}")
        a, b = int(lo), int(hi or lo)
        if b < a:
            raise ValueError(f"--seeds: {part} is an empty range")
        out.extend(range(a, b + 1))
    if not out:
        raise ValueError("--seeds: no seeds given")
    return sorted(set(out))


FOLDER_MAX_ROBOTS = 30     # a folder stands for its scenarios of up to this many robots


def _robots(path: Path) -> int | None:
    """The scenario file's robot count, or None when it cannot be read (load says why)."""
    try:
        n = tomllib.loads(path.read_text()).get("robots", {}).get("count")
    except (OSError, tomllib.TOMLDecodeError, AttributeError):
        return None
    return n if isinstance(n, int) else None


def scenario_files(paths: list[str], left_out: list[Path] | None = None) -> list[Path]:
    """The scenario files the arguments name: a file as given; a folder, its ``*.toml`` of
    up to ``FOLDER_MAX_ROBOTS`` robots — a larger team takes minutes a run, hours for the
    matrix, and runs when its file is named (those left out are added to ``left_out``)."""
    files: list[Path] = []
    left: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            for f in sorted(p.glob("*.toml")):
                n = _robots(f)
                (left if n is not None and n > FOLDER_MAX_ROBOTS else files).append(f)
        elif p.is_file():
            files.append(p)
        else:
            raise ValueError(f"{p}: no such scenario file or folder")
    if left_out is not None:
        left_out.extend(left)
    if not files:
        more = (f" of up to {FOLDER_MAX_ROBOTS} robots (name the file of a larger one: "
                f"{', '.join(str(f) for f in left)})") if left else ""
        raise ValueError(f"no scenario files{more} in {' '.join(paths)}")
    return files


def fault_free(data: dict[str, Any]) -> dict[str, Any]:
    """The same scenario without network faults and [[faults]]."""
    d = json.loads(json.dumps(data))
    d.pop("faults", None)
    d["network"] = {}
    d["name"] = f"{d.get('name', 'scenario')}-fault-free"
    return d


def _job(args: tuple[str, dict[str, Any], int, str]) -> dict[str, Any]:
    """One run in a worker process: run, analyse, return the figures (never raises)."""
    from formation.tools.launch.run import run
    from formation.tools.study.analysis import analyse

    label, data, seed, out = args
    t0 = time.perf_counter()
    try:
        sc = from_dict(data, label)
        run(sc, seed=seed, out=Path(out))
        a = analyse(Path(out))
    except Exception as exc:        # an error in a run is a result, not the end of the sweep
        return {"label": label, "seed": seed, "error": f"{type(exc).__name__}: {exc}",
                "wall": time.perf_counter() - t0}
    s = a["summary"]
    rows = a["formations"]
    done = [r for r in rows if r.get("completed_at") is not None]
    last = max((r["completed_at"] for r in done), default=None)
    live_epochs = {e for e in a["epochs_at_end"] if e is not None}
    steady = [r for r in done if r.get("steady_state")]
    return {
        "label": label, "seed": seed, "completed": bool(s["completed"]), "finish": last if s["completed"] else None,
        "sim_time": s["sim_time"], "collisions": s["collisions"], "min_separation": s.get("min_separation"),
        "max_error": max((r.get("max_error", 0.0) for r in done), default=None),
        "roles_unique": all(r.get("roles_unique", True) for r in done),
        "same_formation": len(live_epochs) <= 1,
        "centroid_error": max((r["centroid_error"] for r in rows if "centroid_error" in r), default=None),
        "axis_error_deg": max((r["axis_error_deg"] for r in rows if "axis_error_deg" in r), default=None),
        "axis_error_deg_conditioned": max((r["axis_error_deg"] for r in rows
                                           if "axis_error_deg" in r and r["axis_conditioning"] < 0.5), default=None),
        "messages": s["messages"], "channel": s.get("channel"), "faults": s.get("faults", 0),
        "wall": time.perf_counter() - t0,
        # path following: the worst of each steady-state maximum over the formations completed
        "steady_state": {k: max(r["steady_state"][k] for r in steady) for k in steady[0]["steady_state"]
                         if k.endswith("_max") or k.endswith("_max_deg")} if steady else None,
    }


def default_jobs(jobs: int | None) -> int:
    """Worker processes: as asked, else one per core, at most 2 (this machine's kind)."""
    return jobs or max(1, min(os.cpu_count() or 1, 2))


def run_jobs(work: list[tuple[str, dict[str, Any], int, str]], jobs: int) -> Iterator[dict[str, Any]]:
    """``_job`` over ``work`` in ``jobs`` fresh (spawned) processes; results in order."""
    with ProcessPoolExecutor(max_workers=jobs, mp_context=mp.get_context("spawn"),
                             initializer=die_with_parent, initargs=(os.getpid(),)) as pool:
        yield from pool.map(_job, work, chunksize=1)


def die_with_parent(parent: int) -> None:
    """In a worker: end when the sweep's process ends, however it ends.  Ctrl-C reaches
    the workers too, but a sweep killed by SIGTERM or SIGKILL would leave them running
    their cases to the end, each a core's worth of work nobody reads (Linux: the kernel
    sends the worker SIGTERM when its parent goes; elsewhere nothing is done)."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGTERM)     # 1: PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:           # (gone before the line above took effect)
        os._exit(1)


def local(work: list[tuple[str, dict[str, Any], int, str]], jobs: int) -> Iterator[tuple[int, dict[str, Any]]]:
    """``run_jobs`` as (index in ``work``, figures), the shape of a cluster's results (tools/study/cluster.py)."""
    yield from enumerate(run_jobs(work, jobs))


def sweep(work: list[tuple[str, dict[str, Any], int, str]], jobs: int | None, scheduler: str | None, what: str,
          log=print, failed: Callable[[dict[str, Any]], bool] | None = None
          ) -> tuple[Iterator[tuple[int, dict[str, Any]]], int]:
    """``_job`` over ``work``: (index in ``work``, figures) as they finish, and how many
    run at once — on this machine's pool, or with ``scheduler`` on a Dask cluster
    (tools/study/cluster.py; ``failed`` counts a case's figures as a failure in its
    progress line).  Close the source when done (a cluster's client, a pool)."""
    if not scheduler:
        jobs = default_jobs(jobs)
        return local(work, jobs), jobs
    from formation.tools.study.cluster import connect

    cluster = connect(scheduler, what, log)
    return (cluster.run(work, _job) if failed is None else cluster.run(work, _job, failed=failed)), cluster.workers


def _agg(values: list[float | None], fn) -> float | None:
    vs = [v for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return fn(vs) if vs else None


def summarise(name: str, runs: list[dict], base: dict[int, dict], loss: float) -> dict[str, Any]:
    ok = [r for r in runs if "error" not in r]
    ratios = [r["finish"] / base[r["seed"]]["finish"] for r in ok
              if r.get("finish") and base.get(r["seed"], {}).get("finish")]
    return {
        "scenario": name, "loss": loss, "runs": len(runs), "errors": len(runs) - len(ok),
        "completion_rate": sum(r["completed"] for r in ok) / len(runs) if runs else 0.0,
        "worst_error": _agg([r["max_error"] for r in ok], max),
        "min_separation": _agg([r["min_separation"] for r in ok], min),
        "collisions": sum(r["collisions"] for r in ok),
        "roles_unique": all(r["roles_unique"] for r in ok),
        "same_formation": all(r["same_formation"] for r in ok),
        "finish_ratio_median": statistics.median(ratios) if ratios else None,
        "finish_ratio_max": max(ratios) if ratios else None,
        "sent": _agg([r["messages"]["sent"] for r in ok], statistics.mean),
        "dropped": _agg([r["messages"]["dropped"] for r in ok], statistics.mean),
        "rejected": _agg([r["messages"]["rejected"] for r in ok], statistics.mean),
        "queue_dropped": _agg([(r.get("channel") or {}).get("queue_dropped") for r in ok], statistics.mean),
        "centroid_error": _agg([r["centroid_error"] for r in ok], max),
        "axis_error_deg": _agg([r["axis_error_deg"] for r in ok], max),
        "axis_error_deg_conditioned": _agg([r["axis_error_deg_conditioned"] for r in ok], max),
    }


def _fmt(v: float | None, scale: float = 1.0, digits: int = 1) -> str:
    return "-" if v is None else f"{v * scale:.{digits}f}"


def table(rows: list[dict]) -> str:
    head = (f"{'scenario':<15} {'done':>5} {'err cm':>6} {'sep cm':>6} {'coll':>4} {'t/t0':>5} "
            f"{'sent':>7} {'dropped':>7} {'rej':>5} {'c cm':>5} {'axis°':>6} {'axis° λ2/λ1<.5':>14} {'roles':>5}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(
            f"{r['scenario']:<15} {r['completion_rate'] * 100:>4.0f}% {_fmt(r['worst_error'], 100):>6} "
            f"{_fmt(r['min_separation'], 100):>6} {r['collisions']:>4} {_fmt(r['finish_ratio_median'], 1, 2):>5} "
            f"{_fmt(r['sent'], 1, 0):>7} {_fmt(r['dropped'], 1, 0):>7} {_fmt(r['rejected'], 1, 0):>5} "
            f"{_fmt(r['centroid_error'], 100, 2):>5} {_fmt(r['axis_error_deg'], 1, 2):>6} "
            f"{_fmt(r['axis_error_deg_conditioned'], 1, 2):>14} {'ok' if r['roles_unique'] else 'TWICE':>5}")
    return "\n".join(lines)


def stress(paths: list[str], seeds: list[int], out: Path, jobs: int | None = None,
           log=print, scheduler: str | None = None) -> dict[str, Any]:
    """Run the matrix (``jobs`` worker processes, or the workers of the Dask cluster at
    ``scheduler``: tools/study/cluster.py), write results.json and stress.png.  Ctrl-C
    writes the runs done, marked ``"partial": true``, and raises KeyboardInterrupt on."""
    left: list[Path] = []
    files = scenario_files(paths, left)
    if left:
        log(f"formation stress: left out {', '.join(f.stem for f in left)} (more than {FOLDER_MAX_ROBOTS} robots: "
            f"minutes a run); name the file to run it", file=sys.stderr)
    specs = []
    for f in files:
        try:
            load(f)                                      # errors name the file and the key
            data = tomllib.loads(f.read_text())
        except (ScenarioError, tomllib.TOMLDecodeError) as exc:
            raise ValueError(str(exc)) from None
        specs.append((f.stem, data))
    work: list[tuple[str, dict[str, Any], int, str]] = []
    for name, data in specs:
        for s in seeds:
            work.append((name, data, s, str(out / name / f"seed{s}")))
            work.append((f"{name}~base", fault_free(data), s, str(out / name / f"seed{s}-fault-free")))
    t0 = time.perf_counter()
    source, jobs = sweep(work, jobs, scheduler, "stress", log)
    done: dict[int, dict] = {}
    partial = False
    try:
        for n, (i, r) in enumerate(source, 1):
            done[i] = r
            if not scheduler and (n % 10 == 0 or n == len(work)):
                log(f"formation stress: {n}/{len(work)} runs, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    except KeyboardInterrupt:
        partial = True
    finally:
        source.close()
    results = [done[i] for i in sorted(done)]
    rows = []
    for name, data in specs:
        runs = [r for r in results if r["label"] == name]
        base = {r["seed"]: r for r in results if r["label"] == f"{name}~base" and "error" not in r}
        if runs:
            rows.append(summarise(name, runs, base, float(data.get("network", {}).get("loss", 0.0))))
    report = {"seeds": seeds, "jobs": jobs, **({"scheduler": scheduler} if scheduler else {}), "partial": partial,
              "wall_time": round(time.perf_counter() - t0, 1), "scenarios": rows, "runs": results}
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    if partial:
        raise KeyboardInterrupt
    draw(stress_figure, rows, out / "stress.png")
    return report
