"""``formation verify``'s judgement of one run, from its files alone (docs/design.md, "Running").

A switching run passes when every formation completed, in order; each assignment is a
valid partial permutation (no role held twice, a role for min(M - blocked, robots up)
robots: a robot down at the completion — or silent, its process stopped or hung:
world/world.py — cannot hold one, and a point the body of such a robot lies on, blocked,
nobody can: ``_blocked``); at each completion the best rigid fit of
the template onto the assigned robots' true positions leaves every robot within the
tolerance (the header's + FIT_MARGIN, or the caller's); and no two robots ever came
closer than one diameter.  The displacement cost against the centralised optimum and the
time against the bottleneck bound (tools/study/optimum.py) are figures, never failures.

A path-following run (its trace header carries the path) passes when every formation
completed, held its roles once each, kept the steady-state maxima of distance,
coordination and orientation error (world/pathmetrics.py, recomputed from the trace)
within PathLimits, and no two robots came within a diameter.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formation.agents.bodies import blocking
from formation.tools.study.analysis import frame_at, kabsch_residual, read_run
from formation.tools.study.optimum import bottleneck, optimum
from formation.tools.view.tracefile import Timeline, Trace, targets
from formation.world import pathmetrics, radio

FIT_MARGIN = 0.02      # m a robot may stand off its point beyond the header's tolerance at completion


@dataclass(frozen=True)
class PathLimits:
    """The steady-state maxima a path-following run must keep (the paper's Section V targets)."""
    distance: float = 0.02        # m
    coordination: float = 0.02    # m
    orientation: float = 5.0      # degrees
    tail: float = pathmetrics.TAIL


# figure key -> (PathLimits field, what it is, scale to the unit shown)
PATH_FIGURES = {"distance_max": ("distance", "distance error {:.1f} cm", 100.0),
                "coordination_max": ("coordination", "coordination error {:.1f} cm", 100.0),
                "orientation_max_deg": ("orientation", "orientation error {:.1f} deg", 1.0)}


def over_limits(steady: dict[str, float], limits: PathLimits = PathLimits()) -> list[str]:
    """The steady-state maxima of ``steady`` beyond ``limits``, one phrase each."""
    out = []
    for key, (name, what, scale) in PATH_FIGURES.items():
        v = steady.get(key)
        if v is not None and v > getattr(limits, name):
            out.append(what.format(scale * v))
    return out


class RunError(ValueError):
    """A run folder that cannot be judged: missing, unreadable, or its files disagree."""


@dataclass
class Report:
    run: str
    kind: str                                   # "switching" or "path"
    ok: bool
    failures: list[str]
    formations: list[dict[str, Any]]            # figures, one row per formation judged
    formations_total: int                       # formations in the header
    min_separation: float                       # m, over every frame and pair
    frames: int
    sim_time: float
    tolerance: float | None = None              # m: the fit tolerance used (switching runs)
    limits: dict[str, float] = field(default_factory=dict)   # the path limits used (path runs)

    def to_json(self) -> str:
        def finite(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: finite(x) for k, x in v.items()}
            if isinstance(v, list):
                return [finite(x) for x in v]
            return v
        return json.dumps(finite(asdict(self)), indent=2)


def load(run_dir: Path) -> tuple[dict[str, Any], Trace, Timeline]:
    """summary.json, the trace (frames in time order) and its timeline, checked for the
    shape the judgement relies on."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunError(f"{run_dir} is not a run folder")
    try:
        summary, tr = read_run(run_dir)
        timeline = Timeline(tr)
    except (OSError, ValueError) as exc:          # (TraceError, JSONDecodeError and bad numbers are ValueErrors)
        raise RunError(str(exc)) from None
    except (KeyError, TypeError) as exc:
        raise RunError(f"{run_dir / 'trace.jsonl'}: a record without its t, poses or robot ({exc!r})") from None
    why = _malformed(summary, tr.header, tr.poses.shape[1])
    if why:
        raise RunError(f"{run_dir}: {why}")
    order = np.argsort(tr.times, kind="stable")
    return summary, tr._replace(times=tr.times[order], poses=tr.poses[order]), timeline


def _malformed(summary: Any, h: dict[str, Any], poses: int) -> str | None:
    """What in the files the judgement cannot rely on, or None."""
    if not isinstance(summary, dict) or not isinstance(summary.get("formations"), list) \
            or not all(isinstance(f, dict) for f in summary["formations"]):
        return "summary.json holds no list of formations"
    for k, f in enumerate(summary["formations"]):
        asg = f.get("assignment")
        times_ok = all(f.get(key) is None or _number(f[key]) for key in ("completed_at", "started_at"))
        if not times_ok or not (asg is None or isinstance(asg, list) and all(r is None or _integer(r) for r in asg)):
            return f"summary.json: formation {k}: its times or assignment malformed"
    if not _integer(h.get("robots")) or not isinstance(h.get("formations"), list):
        return "the trace header names no robots or formations"
    if not all(h.get(key) is None or _number(h[key]) for key in ("diameter", "tolerance", "v_max")):
        return "the trace header's diameter, tolerance or v_max is not a number"
    shape = "offsets" if "path" in h else "points"
    for k, f in enumerate(h["formations"]):
        if not isinstance(f, dict) or not _xy(f.get(shape)):
            return f"the trace header's formation {k} has no {shape}"
    if "path" in h and not (isinstance(h["path"], dict) and _xy(h["path"].get("points"))):
        return "the trace header's path has no points"
    if poses != h["robots"]:
        return f"the trace's frames hold {poses} poses, its header {h['robots']} robots"
    return None


def _number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _integer(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _xy(v: Any) -> bool:
    """A non-empty list of [x, y]."""
    return isinstance(v, list) and bool(v) and all(isinstance(q, list) and len(q) == 2 and all(map(_number, q))
                                                   for q in v)


def verify(run_dir: Path, tol: float | None = None, limits: PathLimits = PathLimits()) -> Report:
    """Judge the run in ``run_dir`` (raises RunError when it cannot be read)."""
    summary, tr, timeline = load(run_dir)
    h = tr.header
    failures: list[str] = []
    if not summary.get("completed"):
        failures.append("summary says the run did not complete")
    if len(summary["formations"]) != len(h["formations"]):
        failures.append(f"summary lists {len(summary['formations'])} formations, the header {len(h['formations'])}")
    path = "path" in h
    tolerance = tol if tol is not None else float(h.get("tolerance", 0.05)) + FIT_MARGIN
    rows = (_path(summary, tr, timeline, limits, failures) if path
            else _switching(summary, tr, timeline, tolerance, failures))
    # every body counts, a dead robot's too: the others must drive round it
    sep = min((radio.nearest_distance(xy) for xy in tr.poses[:, :, :2]), default=math.inf)
    diameter = float(h.get("diameter", 0.12))
    if sep < diameter - 1e-6:
        failures.append(f"robots came within {sep:.3f} m of each other (diameter {diameter})")
    return Report(run=str(run_dir), kind="path" if path else "switching", ok=not failures, failures=failures,
                  formations=rows, formations_total=len(h["formations"]), min_separation=sep,
                  frames=len(tr.times), sim_time=float(tr.times[-1]), tolerance=None if path else tolerance,
                  limits=asdict(limits) if path else {})


def _roles(k: int, rec: dict[str, Any], m: int, up: int, n: int, failures: list[str],
           blocked: int = 0) -> list[tuple[int, int]] | None:
    """The (robot, role) pairs of formation k's assignment, or None (a failure noted) when
    it is no partial permutation holding min(m - blocked, up) of the m roles (``blocked``:
    points a body lies on, ``_blocked``)."""
    assignment = rec.get("assignment") or []
    pairs = [(i, r) for i, r in enumerate(assignment) if r is not None]
    roles = [r for _, r in pairs]
    want = min(m - blocked, up)
    if len(assignment) not in (0, n):
        failures.append(f"formation {k}: an assignment for {len(assignment)} robots, {n} in the team")
    elif len(set(roles)) != len(roles):
        failures.append(f"formation {k}: a role is held twice: {assignment}")
    elif any(not 0 <= r < m for r in roles) or len(pairs) < want:
        failures.append(f"formation {k}: {len(pairs)} valid roles held, {want} wanted ({up} robots up"
                        + (f", {blocked} points blocked by a body" if blocked else "") + ")")
    else:
        return pairs
    return None


def _blocked(tr: Trace, k: int, at: float, assignment: list[int | None], up: list[int]) -> set[int]:
    """The points of formation k that, at its completion ``at``, the body of a robot not up
    (down, or silent: world/world.py) and holding no role lies within reach of — the
    robots' own rule (agents/bodies.py, ``blocking``: a robot could not drive onto such a
    point, so nobody takes it) — with FIT_MARGIN to spare for where the others last heard
    the body against where it stands.  Nobody can hold them: they are not wanted.  A body
    holds a point (its role in the assignment) only as the world credits it: within the
    tolerance of it (world/ledger.py)."""
    h = tr.header
    bodies = [i for i in range(tr.poses.shape[1]) if i not in up and (i >= len(assignment) or assignment[i] is None)]
    if not bodies:
        return set()
    xy = tr.poses[frame_at(tr.times, at), :, :2]
    pts = targets(tr, k, at, assignment, xy)
    reach = blocking(float(h.get("diameter", 0.12))) + FIT_MARGIN
    return {j for j, q in enumerate(pts) if any(math.dist(q, xy[i]) <= reach for i in bodies)}


def _switching(summary: dict[str, Any], tr: Trace, timeline: Timeline, tol: float,
               failures: list[str]) -> list[dict[str, Any]]:
    t, p = tr.times, tr.poses
    n = p.shape[1]
    v_max = tr.header.get("v_max")
    rows: list[dict[str, Any]] = []
    start = float(t[0])
    for k, (form, rec) in enumerate(zip(tr.header["formations"], summary["formations"])):
        at = rec.get("completed_at")
        if at is None:
            failures.append(f"formation {k} ({rec.get('name')}) never completed")
            break
        at = float(at)
        if at < start:
            failures.append(f"formation {k} completed at {at} s, before formation {k - 1} at {start} s")
        tpl = np.asarray(form["points"], dtype=float)
        up = [i for i, alive in enumerate(timeline.up_at(at)) if alive]
        blocked = _blocked(tr, k, at, rec.get("assignment") or [], up)
        pairs = _roles(k, rec, len(tpl), len(up), n, failures, len(blocked))
        if not pairs:
            start = at
            continue
        robots = np.array([i for i, _ in pairs])
        begin, end = p[frame_at(t, start), :, :2], p[frame_at(t, at), :, :2]
        resid = kabsch_residual(tpl[np.array([r for _, r in pairs])], end[robots])
        cost = float(((end[robots] - begin[robots]) ** 2).sum())
        # the robots that could have taken the points: those up at the completion (and those that did)
        able = sorted(set(up) | set(robots.tolist()))
        best = optimum(begin[able], tpl).cost
        row: dict[str, Any] = {"formation": k, "name": rec.get("name"), "completed_at": at, "duration": at - start,
                               "max_error": float(resid.max()), "cost": cost, "optimal_cost": best,
                               "cost_ratio": cost / best if best > 1e-12 else (1.0 if cost < 1e-9 else math.inf)}
        if v_max:
            bound = bottleneck(begin[able], end[robots]) / float(v_max)
            row["time_lower_bound"] = bound
            row["time_ratio"] = (at - start) / bound if bound > 1e-9 else math.inf
        rows.append(row)
        if row["max_error"] > tol:
            failures.append(f"formation {k} ({rec.get('name')}): a robot stood {row['max_error']:.3f} m "
                            f"off its point at {at:.2f} s (tol {tol:.3f})")
        start = at
    return rows


def _path(summary: dict[str, Any], tr: Trace, timeline: Timeline, limits: PathLimits,
          failures: list[str]) -> list[dict[str, Any]]:
    t, p = tr.times, tr.poses
    n = p.shape[1]
    line = pathmetrics.Polyline(np.asarray(tr.header["path"]["points"], dtype=float))
    done = summary["formations"]
    rows: list[dict[str, Any]] = []
    for k, form in enumerate(tr.header["formations"]):
        rec = done[k] if k < len(done) else {}
        prev = done[k - 1].get("completed_at") if 0 < k <= len(done) else None
        start = rec.get("started_at")
        start = float(start if start is not None else prev if prev is not None else t[0])
        end = rec.get("completed_at")
        if end is None:
            failures.append(f"formation {k} ({form.get('name')}) never completed")
        end = float(end) if end is not None else float(t[-1])
        offsets = np.asarray(form["offsets"], dtype=float)
        up = sum(timeline.up_at(end))
        pairs = _roles(k, rec, len(offsets), up, n, failures) if rec.get("assignment") else list(enumerate(range(n)))
        if not pairs:
            continue
        asg: list[int | None] = [None] * n
        for i, r in pairs:
            asg[i] = r
        steady = pathmetrics.steady_state(line, t, p, offsets, start, end, asg, limits.tail)
        if steady is None:
            failures.append(f"formation {k}: fewer than two frames in its steady state")
            continue
        lo = end - limits.tail * (end - start)
        rows.append({"formation": k, "name": form.get("name"), "window": [lo, end], **steady})
        failures.extend(f"formation {k}: {what}" for what in over_limits(steady, limits))
    return rows
