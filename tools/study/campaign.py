"""`formation campaign`: scenarios nobody tuned for, run in-memory and checked.

Each case number seeds one scenario: 2-14 robots (4-30 with ``--faults``), one to four
formations of random shape — ring, line, grid, V or random points, 2.5-4 diameters apart,
as many points as robots or up to four (five) fewer —, a radio range of 0.8, 1.2 or 2 m,
a lossy, delayed, jittered or duplicating network in three cases of five, sensing noise
or none, and any of the placement variants (the paper's, moments, candidates, the team
view).  ``--faults`` adds to some a crash (M < N then: a robot to spare), a crash and a
restart, or a partition of the team in two.  A case passes when every formation
completes with no contact, no role held twice, and the assigned robots within
tolerance + 2 cm of their points by the best rigid fit (tools/study/analysis.py) — what
``formation verify`` checks (tools/view/verify.py), less its count of roles held.

With ``--path``, coordinated path following (Section V): 2-7 robots (3-7 with
``--faults``) spawned at random behind the start of a random path — a spline through
random waypoints, a sine or a figure-eight — at 0.05-0.15 m/s, one to three formations
of offsets (a line, a column, a wedge or random, 2.5-3.5 diameters apart), a radio
range of 1.2 or 2 m, the same kinds of network and sensing.  A path case passes when
every formation completes with no contact and its steady-state maxima are within
``formation verify``'s limits (2 cm distance, 2 cm coordination, 5 degrees).

A case's cautions (scenarios.load.cautions: a formation the radio or v_max cannot hold)
are counted in results.json beside its result; a path case's way into its first
formation too (``first_formation``: when it completed, the robots' mean travel until
then), with the means over the cases in the report.

The same case number gives the same scenario and the same run, byte for byte: a failure
is reproduced by its number alone (``--cases N``); its scenario is in
OUT/caseN/scenario.json (for scenarios.load.from_dict) beside the run's trace.
"""

from __future__ import annotations

import json
import math
import random
import sys
import time
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from formation.tools.study.stress import sweep
from formation.tools.view.verify import FIT_MARGIN, over_limits

SHAPES = ("ring", "line", "grid", "random", "vee")
PATH_SHAPES = ("line", "column", "wedge", "random")
DIAMETER = 0.12


def _points(rng: random.Random, m: int, kind: str, spacing: float) -> list[list[float]]:
    if kind == "ring":
        r = max(spacing * m / (2 * math.pi), spacing)
        return [[r * math.cos(2 * math.pi * k / m), r * math.sin(2 * math.pi * k / m)] for k in range(m)]
    if kind == "line":
        return [[spacing * k, 0.0] for k in range(m)]
    if kind == "grid":
        c = math.ceil(math.sqrt(m))
        return [[spacing * (k % c), spacing * (k // c)] for k in range(m)]
    if kind == "vee":
        return [[spacing * (k // 2 + 1) * (1 if k % 2 else -1) * 0.7, -spacing * (k // 2)] if k else [0.0, 0.0]
                for k in range(m)]
    side = spacing * math.sqrt(m) * 1.6
    pts: list[list[float]] = []
    while len(pts) < m:
        p = [rng.uniform(0, side), rng.uniform(0, side)]
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= spacing for q in pts):
            pts.append(p)
    return pts


def scenario(case: int, faults: bool = False) -> dict[str, Any]:
    """The scenario of one case (a dict for scenarios.load.from_dict)."""
    rng = random.Random(case)
    n = rng.randint(4, 30) if faults else rng.randint(2, 14)
    radio = rng.choice([0.8, 1.2, 2.0])
    forms = []
    for k in range(rng.randint(1, 4)):
        m = rng.randint(max(2, n - 5), n - 1) if faults else rng.randint(max(1, n - 4), n)
        kind = rng.choice(SHAPES)
        forms.append({"name": f"f{k}-{kind}{m}", "points": _points(rng, m, kind, rng.uniform(2.5, 4.0) * DIAMETER)})
    side = max(1.0, 0.5 * math.sqrt(n))
    network: dict[str, float] = {}
    if rng.random() < 0.6:
        network = {"delay": rng.choice([0.0, 0.02, 0.1]), "jitter": rng.choice([0.0, 0.005, 0.05]),
                   "loss": rng.choice([0.0, 0.1, 0.3]), "duplicate": rng.choice([0.0, 0.0, 0.2])}
    placement: dict[str, Any] = {}
    r = rng.random()
    if r < 0.25:
        placement = {"view": "team", "candidates": rng.choice([0, 4])}
    elif r < 0.4:
        placement = {"method": "moments"}
    elif r < 0.5:
        placement = {"candidates": 4}
    data: dict[str, Any] = {
        "name": f"campaign-{case}", "seed": case, "duration": 1200.0,
        "robots": {"count": n, "diameter": DIAMETER, "v_max": 0.2, "spawn": [[0.0, side * 1.4], [0.0, side]]},
        "radio": {"range": radio}, "network": network, "sensing": _sensing(rng),
        "placement": placement, "formations": forms}
    if faults:
        data["faults"] = _faults(rng, n)
    return data


def _offsets(rng: random.Random, n: int, kind: str, spacing: float) -> list[list[float]]:
    """A path-frame formation of n robots: [along, lateral] per role."""
    if kind == "line":
        return [[0.0, spacing * (k - (n - 1) / 2)] for k in range(n)]
    if kind == "column":
        return [[spacing * ((n - 1) / 2 - k), 0.0] for k in range(n)]
    if kind == "wedge":
        return [[-0.8 * spacing * ((k + 1) // 2), spacing * ((k + 1) // 2) * (1 if k % 2 else -1)]
                for k in range(n)]
    half = 0.2 * math.sqrt(n)
    pts: list[list[float]] = []
    tries = 0
    while len(pts) < n:
        p = [rng.uniform(-half, half), rng.uniform(-half, half)]
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= spacing for q in pts):
            pts.append(p)
        tries += 1
        if tries % 100 == 0:         # too crowded for this spacing: a larger square
            half *= 1.1
    return pts


def path_scenario(case: int, faults: bool = False) -> dict[str, Any]:
    """The path-following scenario of one case (a dict for scenarios.load.from_dict)."""
    from formation.scenarios.load import build_path
    from formation.scenarios.schema import PathSpec

    rng = random.Random(case)
    n = rng.randint(3, 7) if faults else rng.randint(2, 7)
    nf = rng.randint(1, 3)
    speed = rng.choice([0.05, 0.08, 0.1, 0.12, 0.15])
    transition, hold = 10.0, 20.0
    need = speed * (nf * (transition + hold + 40) + 60)         # m of path the formations need
    kind = rng.choice(["waypoints", "waypoints", "sine", "figure8"])
    path: dict[str, Any] = {"speed": speed}
    if kind == "waypoints":
        x = y = h = 0.0
        w = []
        for _ in range(max(3, int(need / 2.0) + 2)):
            w.append([round(x, 3), round(y, 3)])
            h += rng.uniform(-0.6, 0.6)
            step = rng.uniform(1.5, 2.5)
            x, y = x + step * math.cos(h), y + step * math.sin(h)
        path["waypoints"] = w
    elif kind == "sine":
        path.update(kind="sine", amplitude=rng.uniform(0.2, 0.7), wavelength=rng.uniform(3.0, 6.0), length=need + 2)
    else:
        path.update(kind="figure8", size=max(rng.uniform(1.5, 2.5), need / 6.0), laps=1.0)
    kmax = build_path(msgspec.convert(path, PathSpec)).max_curvature()
    spacing = rng.uniform(2.5, 3.5) * DIAMETER
    forms = []
    for j in range(nf):
        shape = rng.choice(PATH_SHAPES)
        offs = _offsets(rng, n, shape, spacing)
        if max(abs(o[1]) for o in offs) * kmax >= 0.85:      # too wide for the sharpest bend: a column
            shape, offs = "column", _offsets(rng, n, "column", spacing)
        forms.append({"name": f"f{j}-{shape}{n}", "offsets": offs})
    data: dict[str, Any] = {
        "name": f"campaign-path-{case}", "seed": case, "duration": nf * (transition + hold + 60) + 120,
        # every path starts at (0, 0): the robots behind and beside its start
        "robots": {"count": n, "diameter": DIAMETER, "v_max": 0.2, "spawn": [[-0.8, 0.2], [-0.6, 0.6]]},
        "radio": {"range": rng.choice([1.2, 2.0])}, "network": _path_network(rng), "sensing": _sensing(rng),
        "path": path, "formations": forms}
    if faults:
        data["faults"] = _faults(rng, n)
    return data


def _sensing(rng: random.Random) -> dict[str, float]:
    return {"rate": 25.0, "position_noise": rng.choice([0.0, 0.003]), "heading_noise": rng.choice([0.0, 0.01])}


def _path_network(rng: random.Random) -> dict[str, float]:
    if rng.random() < 0.6:
        return {"delay": rng.choice([0.0, 0.03, 0.1]), "jitter": rng.choice([0.0, 0.01, 0.03]),
                "loss": rng.choice([0.0, 0.1, 0.3])}
    return {}


def _faults(rng: random.Random, n: int) -> list[dict[str, Any]]:
    r = rng.random()
    if r < 0.35:
        who, at = rng.randrange(n), rng.uniform(2.0, 60.0)
        out: list[dict[str, Any]] = [{"at": at, "kind": "crash", "robot": who}]
        if rng.random() < 0.5:
            out.append({"at": at + rng.uniform(5.0, 30.0), "kind": "restart", "robot": who})
        return out
    if r < 0.6:
        ids = list(range(n))
        rng.shuffle(ids)
        k, at = rng.randint(1, n // 2), rng.uniform(2.0, 40.0)
        return [{"at": at, "until": at + rng.uniform(5.0, 40.0), "kind": "partition",
                 "groups": [sorted(ids[:k]), sorted(ids[k:])]}]
    return []


def problems(figures: dict[str, Any], tolerance: float = 0.05) -> list[str]:
    """Why a run (formation.tools.study.stress._job's figures) fails the campaign's checks; [] = passes."""
    if "error" in figures:
        return [f"error: {figures['error']}"]
    out = []
    if not figures["completed"]:
        out.append(f"not completed in {figures['sim_time']:.0f} s")
    if figures["collisions"]:
        out.append(f"{figures['collisions']} contact(s)")
    if not figures["roles_unique"]:
        out.append("a role held twice")
    if figures["max_error"] is not None and figures["max_error"] > tolerance + FIT_MARGIN:
        out.append(f"a robot {100 * figures['max_error']:.1f} cm off its point")
    out.extend(f"{what} in a steady state" for what in over_limits(figures.get("steady_state") or {}))
    return out


def first_formation(run_dir: Path) -> dict[str, float | None]:
    """A path run's way into its first formation, from its files: when the first
    formation completed (s, summary.json) and the robots' mean travel until then (m,
    the trace's frames: the length of each assigned robot's track from its start)."""
    from formation.tools.view.tracefile import read_trace

    f0 = json.loads((run_dir / "summary.json").read_text())["formations"][0]
    t, roles = f0.get("completed_at"), f0.get("assignment") or []
    robots = [i for i, r in enumerate(roles) if r is not None]
    if t is None or not robots:
        return {"first_completed_at": t, "travel_to_first": None}
    tr = read_trace(run_dir / "trace.jsonl")
    xy = tr.poses[tr.times <= t + 1e-9][:, robots, :2]
    travel = float(np.linalg.norm(np.diff(xy, axis=0), axis=-1).sum(0).mean()) if len(xy) > 1 else 0.0
    return {"first_completed_at": t, "travel_to_first": round(travel, 4)}


def _mean(values: list[float | None]) -> float | None:
    vs = [v for v in values if v is not None]
    return round(sum(vs) / len(vs), 3) if vs else None


def parse_cases(text: str) -> list[int]:
    from formation.tools.study.stress import parse_seeds

    try:
        return parse_seeds(text)
    except ValueError as exc:
        raise ValueError(str(exc).replace("--seeds", "--cases")) from None


def campaign(cases: list[int], out: Path, faults: bool = False, jobs: int | None = None,
             log=print, path: bool = False, scheduler: str | None = None) -> dict[str, Any]:
    """Run every case (``jobs`` worker processes, or the workers of the Dask cluster at
    ``scheduler``: tools/study/cluster.py), write out/results.json, return it.  Ctrl-C
    writes the cases done, marked ``"partial": true``, and raises KeyboardInterrupt on."""
    from formation.scenarios.load import cautions, from_dict

    work, cautioned = [], []
    for c in cases:
        data = (path_scenario if path else scenario)(c, faults)
        cautioned.append(len(cautions(from_dict(data, f"case {c}"))))      # (a generated scenario always loads)
        case_dir = out / f"case{c}"
        case_dir.mkdir(parents=True, exist_ok=True)
        (case_dir / "scenario.json").write_text(json.dumps(data, indent=1) + "\n")
        work.append((f"case{c}", data, c, str(case_dir)))
    t0 = time.perf_counter()
    source, jobs = sweep(work, jobs, scheduler, "campaign", log, failed=lambda fig: bool(problems(fig)))
    results: dict[int, dict[str, Any]] = {}
    partial = False
    try:
        for n, (i, fig) in enumerate(source, 1):
            c = cases[i]
            why = problems(fig)
            first = first_formation(Path(work[i][3])) if path and "error" not in fig else {}
            results[i] = {"case": c, "robots": work[i][1]["robots"]["count"], "passed": not why,
                          "problems": why, "cautions": cautioned[i],
                          **{k: fig.get(k) for k in ("completed", "sim_time", "collisions", "max_error",
                                                     "steady_state", "roles_unique", "wall")}, **first,
                          **({"host": fig.get("host")} if scheduler else {})}
            if why:
                log(f"formation campaign: case {c}: " + "; ".join(why)
                    + (f" ({cautioned[i]} caution(s) at load)" if cautioned[i] else ""), file=sys.stderr)
            if not scheduler and (n % 20 == 0 or n == len(work)):
                log(f"formation campaign: {n}/{len(work)} cases, {time.perf_counter() - t0:.0f} s", file=sys.stderr)
    except KeyboardInterrupt:
        partial = True
    finally:
        source.close()
    rows = [results[i] for i in sorted(results)]
    report = {"cases": cases, "faults": faults, "path": path, "jobs": jobs,
              **({"scheduler": scheduler} if scheduler else {}), "partial": partial,
              "wall_time": round(time.perf_counter() - t0, 1),
              "passed": sum(r["passed"] for r in rows), "failed": [r["case"] for r in rows if not r["passed"]],
              "results": rows}
    if path:       # the means over the cases whose first formation completed
        report["first_completed_at_mean"] = _mean([r.get("first_completed_at") for r in rows])
        report["travel_to_first_mean"] = _mean([r.get("travel_to_first") for r in rows])
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(report, indent=1) + "\n")
    if partial:
        raise KeyboardInterrupt
    return report
