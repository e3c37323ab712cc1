"""``formation bench``: how the distributed method scales, and how far it is from the best.

    formation bench --out runs/bench [--quick] [--sizes 6,25,100,250] [--variants ...]
                    [--seed 1] [--jobs 2 | --scheduler tcp://HOST:8786] [--paper-repeats 3]

For each team size N a generated scenario (tools/study/scale.py: N robots, formations grid ->
random (M < N) -> rings) is run by every variant, on the same starts (by default N = 6,
25, 100, and 250 for the variants that take minutes there, not tens of minutes: team,
choice, optimal; ``--sizes`` runs every variant at every size given):

    paper     eqs. 7-8 (power method) placement, local Hungarian + Algorithm 1
    moments   the same, placement by direct consensus on the 2x2 second-moment matrix
    team      the team view: every robot's start on the board; placement computed from
              the starts once every robot is known ("gather"), Hungarian on all of them
    choice    our additions: team, then the cheapest of 12 turns of the axis, fitted
              (agents/placement.py, "candidates"), eq. 10 with tanh(e / 0.15 m) instead
              of the paper's tanh(e / 1 m) (full speed until the last 15 cm, not a slow
              exponential approach over the last metre), and eq. 11 with k_z = 2 instead
              of 0.5 (the board's confirmation already rules out an early switch; z's
              lag after the last robot is done is only delay)
    optimal   baseline: a central planner's optimum placement and roles (tools/study/optimum.py)
    nearest   baseline: the paper's placement, each robot heads for its nearest point,
              conflicts settled by id

Each run is a fresh process (its peak memory is its own; ``--jobs`` run side by side, or
with ``--scheduler`` on a Dask cluster's workers, tools/study/cluster.py) writing its run
folder under OUT/runs/.  Measured per run: wall and sim time and their
ratio, peak resident memory, radio messages delivered per robot per sim second; per
formation: time to agree on the placement and its accuracy (centroid and axis against
the true ones of where the robots stood), State broadcasts spent agreeing, completion
time against the lower bound (bottleneck assignment / v_max, tools/study/optimum.py), and the
displacement cost against the centralised optimum (eq. 1).  Plus the paper scenario's
times real time (median of ``--paper-repeats``) and the exponent of wall time per sim
second against N.  Written: OUT/results.json, OUT/bench.png; the table goes to stdout.
Timings are figures to read, never something a test asserts.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import statistics
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from formation.scenarios.shipped import shipped
from formation.tools.study.scale import scale_scenario
from formation.tools.view.figures import bench_figure, draw

VARIANTS: dict[str, dict[str, Any]] = {
    "paper": {"method": "power"},
    "moments": {"method": "moments"},
    "team": {"method": "gather", "view": "team"},
    "choice": {"method": "gather", "view": "team", "candidates": 12},   # + control.length_scale
    "optimal": {"rule": "optimal"},
    "nearest": {"rule": "nearest"},
}
CHOICE_LENGTH_SCALE = 0.15    # m
CHOICE_FORGETTING = 2.0       # eq. 11's k_z for "choice" (the paper's 0.5): with the board's
                              # confirmation a switch never comes early, and z's lag (1 / k_z s)
                              # after the last robot is done is pure delay
SIZES = (6, 25, 100, 250)
QUICK_SIZES = (6, 12)
LARGE = 100                                 # by default, above this size only ...
AT_LARGE = ("team", "choice", "optimal")    # ... these variants run: at N = 250 the others take
                                            # 10-25 min each on 2 cores; --sizes 250 runs them all
PAPER = shipped()["paper_switching"]


def variant_scenario(n: int, variant: str, seed: int, duration: float | None = None) -> dict[str, Any]:
    if variant not in VARIANTS:
        raise ValueError(f"variant: expected one of {', '.join(VARIANTS)}, got {variant!r}")
    data = scale_scenario(n, seed, "mix", duration)
    data["name"] = f"bench-{variant}-{n}"
    data["placement"] = dict(VARIANTS[variant])
    if variant == "choice":
        data["control"] = {"length_scale": CHOICE_LENGTH_SCALE}
        data.setdefault("sequencing", {})["forgetting"] = CHOICE_FORGETTING
    return data


# ---------------------------------------------------------------------- measuring
def measure(run_dir: Path, agree_rate: float) -> dict[str, Any]:
    """Per-formation figures of one run, from its files (tools/study/analysis.py reads them)."""
    from formation.tools.study.analysis import axis_of, frame_at, load
    from formation.tools.study.optimum import bottleneck, optimum

    summary, header, t, p, events = load(run_dir)
    n = int(header["robots"])
    v_max = float(header["v_max"])
    rows = []
    start = float(t[0]) if len(t) else 0.0
    for k, rec in enumerate(summary["formations"]):
        tpl = np.asarray(header["formations"][k]["points"], dtype=float)
        begin = p[frame_at(t, start), :, :2]
        row: dict[str, Any] = {"name": rec["name"], "m": len(tpl), "started": start}
        places = [e for e in events if e["kind"] == "placement" and e.get("epoch") == k]
        if places:
            places.sort(key=lambda e: e["t"])
            e0 = places[0]
            row["agree_time"] = e0["t"] - start
            per_robot: dict[int, float] = {}           # robot -> when it had a placement
            for e in places:
                per_robot.setdefault(e["robot"], e["t"])
            row["agree_broadcasts"] = float(np.mean([max(0.0, tt - start) * agree_rate for tt in per_robot.values()]))
            row["rounds"] = int(e0.get("rounds", 0))
        if places and not places[0].get("planner"):      # a planner's placement is no estimate
            e0 = places[0]
            cx, cy = e0.get("centroid_x", e0["cx"]), e0.get("centroid_y", e0["cy"])
            ax = np.array([e0.get("axis_x", e0["qx"]), e0.get("axis_y", e0["qy"])])
            xy = p[frame_at(t, start + 0.3), :, :2]
            true_axis, conditioning = axis_of(xy)
            row["centroid_error"] = float(math.hypot(cx - xy[:, 0].mean(), cy - xy[:, 1].mean()))
            c = abs(float(true_axis @ ax)) / max(float(np.linalg.norm(ax)), 1e-12)
            row["axis_error_deg"] = math.degrees(math.acos(min(1.0, c)))
            row["axis_conditioning"] = conditioning
        at = rec.get("completed_at")
        assignment = rec.get("assignment") or []
        pairs = [(i, r) for i, r in enumerate(assignment) if r is not None]
        if at is None or not pairs:
            rows.append(row)
            break
        at = float(at)
        robots = np.array([i for i, _ in pairs])
        end = p[frame_at(t, at), :, :2]
        opt = optimum(begin, tpl)
        cost = float(((end[robots] - begin[robots]) ** 2).sum())
        bound = bottleneck(begin[robots], end[robots]) / v_max
        row.update(completed=at - start, cost=cost, optimal_cost=opt.cost,
                   cost_ratio=cost / opt.cost if opt.cost > 1e-12 else 1.0,
                   time_bound=bound, time_ratio=(at - start) / bound if bound > 1e-9 else math.inf)
        dones = [e["t"] for e in events if e["kind"] == "done" and e.get("epoch") == k]
        if dones and places:
            row["travel"] = max(dones) - places[0]["t"]
            row["travel_ratio"] = row["travel"] / bound if bound > 1e-9 else math.inf
        rows.append(row)
        start = at
    return {"n": n, "formations": rows}


def _peak_mb() -> float:
    """This process's peak resident memory.  Linux's VmHWM is the run's own; ru_maxrss also
    counts the parent's size when it forked us (it survives exec), so a run started by a
    large parent (a Dask worker) would read larger."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0                        # kB
    except (OSError, ValueError, IndexError):
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0      # kB on Linux


def run_one(n: int, variant: str, seed: int, out: Path, duration: float | None = None) -> dict[str, Any]:
    """Run one (size, variant) in this process, write its folder and measure it."""
    from formation.scenarios.load import from_dict
    from formation.tools.launch.run import run

    data = variant_scenario(n, variant, seed, duration)
    sc = from_dict(data, f"<bench {variant} {n}>")
    t0 = time.perf_counter()
    s = run(sc, seed=seed, out=out)
    wall = time.perf_counter() - t0
    sim = float(s["sim_time"])
    res = measure(out, sc.protocol.agree_rate)
    return {"n": n, "variant": variant, "seed": seed, "wall": round(wall, 3), "sim": sim,
            "ratio": round(sim / wall, 2) if wall > 0 else None, "completed": bool(s["completed"]),
            "formations_done": sum(f["completed_at"] is not None for f in s["formations"]),
            "formations_total": len(s["formations"]), "peak_mb": round(_peak_mb(), 1),
            "msgs_per_robot_s": round(s["messages"]["delivered"] / (n * sim), 1) if sim > 0 else 0.0,
            "radio": s["radio"],
            "collisions": int(s["collisions"]), "min_separation": s["min_separation"],
            "formations": res["formations"]}


def run_isolated(n: int, variant: str, seed: int, out: Path, duration: float | None = None) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "formation.tools.study.bench", "--one", str(n), "--variant", variant,
           "--seed", str(seed), "--out", str(out)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    res = subprocess.run(cmd, capture_output=True, text=True)
    if res.returncode != 0:
        tail = (res.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {"n": n, "variant": variant, "seed": seed, "error": tail}
    return json.loads(res.stdout.strip().splitlines()[-1])


def run_timed(sc: Any, repeats: int) -> tuple[list[float], dict[str, Any]]:
    """Run a scenario in-memory ``repeats`` times (no files): the wall times, the last summary."""
    from formation.tools.launch.run import run

    walls, s = [], {}
    for _ in range(repeats):
        t0 = time.perf_counter()
        s = run(sc, out=None)
        walls.append(time.perf_counter() - t0)
    return walls, s


def paper_speed(repeats: int) -> dict[str, Any]:
    """The paper scenario in-memory: times real time, median of ``repeats`` runs."""
    from formation.scenarios.load import load

    walls, s = run_timed(load(PAPER), repeats)
    ratios = [s["sim_time"] / w for w in walls]
    return {"repeats": repeats, "sim": s["sim_time"], "wall_median": statistics.median(walls),
            "ratio_median": statistics.median(ratios), "ratios": [round(r, 1) for r in ratios]}


def fit_exponent(ns: list[int], ys: list[float]) -> float | None:
    """The slope of log(y) against log(N), least squares (None with < 2 sizes)."""
    pts = [(math.log(n), math.log(y)) for n, y in zip(ns, ys) if n > 0 and y > 0]
    if len({x for x, _ in pts}) < 2:
        return None
    slope, _ = np.polyfit([x for x, _ in pts], [y for _, y in pts], 1)
    return float(slope)


def _mean(rows: list[dict[str, Any]], key: str) -> float | None:
    vals = [f[key] for f in rows if key in f and f[key] is not None and math.isfinite(f[key])]
    return float(np.mean(vals)) if vals else None


def summarise(runs: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per run: the run's figures and the means over its formations."""
    out = []
    for r in runs:
        if "error" in r:
            out.append(r)
            continue
        fs = r["formations"]
        row = {k: r[k] for k in ("n", "variant", "wall", "sim", "ratio", "completed", "formations_done",
                                 "formations_total", "peak_mb", "msgs_per_robot_s", "collisions", "min_separation")}
        radio = r.get("radio") or {}
        row["air_b_s"] = radio.get("bytes_per_robot_s")
        row["air_max_b"] = radio.get("max_message_bytes")
        row["air_agree_b_s"] = (radio.get("agreeing") or {}).get("bytes_per_robot_s")
        row["air_move_b_s"] = (radio.get("moving") or {}).get("bytes_per_robot_s")
        for key in ("agree_time", "agree_broadcasts", "centroid_error", "axis_error_deg", "cost_ratio",
                    "time_ratio", "travel_ratio"):
            row[key] = _mean(fs, key)
        out.append(row)
    return out


def _f(v: Any, fmt: str) -> str:
    return "-".rjust(int(fmt.split(".")[0])) if v is None else format(v, fmt)


def table(rows: list[dict[str, Any]]) -> str:
    head = (f"{'N':>4} {'variant':<8} {'done':>5} {'wall s':>7} {'sim s':>7} {'x real':>7} {'MB':>6} "
            f"{'msg/r/s':>7} {'air B/r/s':>9} {'agreeing':>8} {'moving':>6} {'max B':>6} "
            f"{'agree s':>7} {'bcasts':>6} {'c err cm':>8} {'ax deg':>6} "
            f"{'cost x':>6} {'time x':>6} {'trav x':>6} {'contacts':>8}")
    lines = [head]
    for r in rows:
        if "error" in r:
            lines.append(f"{r['n']:>4} {r['variant']:<8} failed: {r['error']}")
            continue
        ce = None if r["centroid_error"] is None else 100 * r["centroid_error"]
        lines.append(
            f"{r['n']:>4} {r['variant']:<8} {r['formations_done']}/{r['formations_total']:<3} {r['wall']:>7.1f} "
            f"{r['sim']:>7.1f} {_f(r['ratio'], '7.1f')} {r['peak_mb']:>6.0f} {r['msgs_per_robot_s']:>7.0f} "
            f"{_f(r.get('air_b_s'), '9.0f')} {_f(r.get('air_agree_b_s'), '8.0f')} "
            f"{_f(r.get('air_move_b_s'), '6.0f')} {_f(r.get('air_max_b'), '6.0f')} "
            f"{_f(r['agree_time'], '7.1f')} {_f(r['agree_broadcasts'], '6.0f')} {_f(ce, '8.2f')} "
            f"{_f(r['axis_error_deg'], '6.2f')} {_f(r['cost_ratio'], '6.2f')} {_f(r['time_ratio'], '6.1f')} "
            f"{_f(r['travel_ratio'], '6.1f')} {r['collisions']:>8}")
    return "\n".join(lines)


def machine() -> dict[str, Any]:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version()}


def plan(sizes: list[int], variants: list[str], every: bool = True) -> list[tuple[int, str]]:
    """(size, variant) runs, the long ones first; ``every=False`` (the default command)
    leaves the slow variants out above ``LARGE``."""
    return [(n, v) for n in sorted(sizes, reverse=True) for v in variants if every or n <= LARGE or v in AT_LARGE]


def case(work: tuple[str, dict[str, Any], int, str]) -> dict[str, Any]:
    """One (size, variant) run as a sweep's case: (label, {n, variant, duration}, seed, out)."""
    _, spec, seed, out = work
    return run_isolated(spec["n"], spec["variant"], seed, Path(out), spec["duration"])


def bench(out: Path, sizes: list[int], variants: list[str], seed: int = 1, jobs: int = 2,
          paper_repeats: int = 3, duration: float | None = None, log=print, every: bool = True,
          scheduler: str | None = None) -> dict[str, Any]:
    """Every (size, variant) run, ``jobs`` side by side here or on the workers of the Dask
    cluster at ``scheduler`` (tools/study/cluster.py; the paper scenario is still timed
    here).  Ctrl-C writes the runs done, marked ``"partial": true``, and raises on."""
    out.mkdir(parents=True, exist_ok=True)
    work = [(f"{v}-{n}", {"n": n, "variant": v, "duration": duration}, seed, str(out / "runs" / f"{v}-{n}"))
            for n, v in plan(sizes, variants, every)]

    def local() -> Iterator[tuple[int, dict[str, Any]]]:
        with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
            yield from enumerate(pool.map(case, work))

    if scheduler:
        from formation.tools.study.cluster import connect

        cluster = connect(scheduler, "bench")
        jobs = cluster.workers
        source = cluster.run(work, case)
    else:
        source = local()
    done: dict[int, dict[str, Any]] = {}
    partial = False
    try:
        for i, r in source:
            done[i] = r
            log(f"  N={r['n']:<4} {r['variant']:<8} " + (
                f"failed: {r['error']}" if "error" in r else
                f"{r['formations_done']}/{r['formations_total']} in {r['wall']:.1f} s wall"))
    except KeyboardInterrupt:
        partial = True
    finally:
        source.close()
    runs = sorted(done.values(), key=lambda r: (r["n"], list(VARIANTS).index(r["variant"])))
    if partial:
        (out / "results.json").write_text(json.dumps({"machine": machine(), "seed": seed, "jobs": jobs,
                                                      "partial": True, "runs": runs}, indent=1))
        raise KeyboardInterrupt
    rows = summarise(runs)
    paper = paper_speed(paper_repeats) if paper_repeats > 0 else None
    if paper is not None:      # what the architecture allows there at all (tools/study/bench_floor.py)
        from formation.tools.study.bench_floor import floor
        paper["floor"] = [{"what": r["what"], "ratio": r["sim"] / r["wall"], "radio_messages": r["delivered"]}
                          for r in floor(str(PAPER), paper_repeats, sim=paper["sim"])]

    def exponents(v: str) -> tuple[float | None, float | None]:
        ok = [r for r in rows if "error" not in r and r["variant"] == v and r["sim"] > 0]
        return (fit_exponent([r["n"] for r in ok], [r["wall"] for r in ok]),
                fit_exponent([r["n"] for r in ok], [r["wall"] / r["sim"] for r in ok]))

    fits = {v: exponents(v) for v in variants}
    report = {
        "machine": machine(), "seed": seed, "jobs": jobs, **({"scheduler": scheduler} if scheduler else {}),
        "partial": False, "sizes": sorted(sizes), "variants": variants,
        "rows": rows, "runs": runs, "paper_scenario": paper,
        "exponent_wall": fits[variants[0]][0],
        "exponent_wall_per_sim_s": fits[variants[0]][1],
        "exponents_wall_per_sim_s": {v: f[1] for v, f in fits.items()},
    }
    (out / "results.json").write_text(json.dumps(report, indent=1))
    draw(bench_figure, rows, list(VARIANTS), out / "bench.png")
    return report


def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--sizes: expected e.g. 6,25,100, got {text!r}") from None
    if not sizes or any(s < 3 for s in sizes):
        raise ValueError(f"--sizes: expected sizes of at least 3, got {text!r}")
    return sizes


def parse_variants(text: str) -> list[str]:
    got = [v.strip() for v in text.split(",") if v.strip()]
    bad = [v for v in got if v not in VARIANTS]
    if not got or bad:
        raise ValueError(f"--variants: expected some of {','.join(VARIANTS)}, got {text!r}")
    return got


def report_text(report: dict[str, Any]) -> str:
    lines = [table(report["rows"])]
    exp, per = report["exponent_wall"], report["exponent_wall_per_sim_s"]
    if per is not None:
        lines.append(f"{report['variants'][0]}: wall time ~ N^{exp:.2f}; wall time per sim second ~ N^{per:.2f}")
    others = {v: e for v, e in report.get("exponents_wall_per_sim_s", {}).items()
              if e is not None and v != report["variants"][0]}
    if others:
        sizes = {v: sorted(r["n"] for r in report["rows"] if r["variant"] == v and "error" not in r) for v in others}
        lines.append("wall time per sim second ~ N^e: " + ", ".join(
            f"{v} {e:.2f} ({sizes[v][0]}-{sizes[v][-1]})" for v, e in others.items()))
    p = report["paper_scenario"]
    if p:
        lines.append(f"paper scenario in-memory: {p['ratio_median']:.0f}x real time (median of {p['repeats']}: "
                     f"{p['sim']:.1f} s sim in {p['wall_median']:.2f} s wall)")
        if p.get("floor"):
            lines.append("  its floor, robots that think nothing (tools/study/bench_floor.py): " + ", ".join(
                f"{f['ratio']:.0f}x {f['what'].removeprefix('floor, ')}" for f in p["floor"]))
    m = report["machine"]
    lines.append(f"machine: {m['cpu']}, {m['cores']} cores, Python {m['python']}; {report['jobs']} runs side by side")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m formation.tools.study.bench --one N --variant V --out DIR``: one run, as a child of ``bench``."""
    p = argparse.ArgumentParser(prog="python -m formation.tools.study.bench")
    p.add_argument("--one", type=int, required=True)
    p.add_argument("--variant", required=True, choices=list(VARIANTS))
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", required=True)
    p.add_argument("--duration", type=float, default=None)
    args = p.parse_args(argv)
    print(json.dumps(run_one(args.one, args.variant, args.seed, Path(args.out), args.duration)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
