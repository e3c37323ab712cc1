"""Figures of a run computed from its files alone (summary.json, trace.jsonl).

Used by ``formation stress`` and the benchmarks: how far each robot stood from its point
at completion, how well the team agreed on the placement, how long things took.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from formation.tools.view.tracefile import Timeline, Trace, read_trace
from formation.world.ledger import kabsch


def read_run(run: Path) -> tuple[dict, Trace]:
    """summary.json and the trace (tools/view/tracefile.py)."""
    return json.loads((run / "summary.json").read_text()), read_trace(run / "trace.jsonl")


def load(run: Path) -> tuple[dict, dict, np.ndarray, np.ndarray, list[dict]]:
    """summary.json and the trace: summary, header, frame times, poses (F, N, 3), events."""
    summary, tr = read_run(run)
    return summary, tr.header, tr.times, tr.poses, tr.events


def frame_at(t: np.ndarray, when: float) -> int:
    return max(int(np.searchsorted(t, when, side="right")) - 1, 0)


def kabsch_residual(points: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Distance of each robot from its point after the best rigid fit of the template."""
    return np.linalg.norm(kabsch(points, points, at) - at, axis=1)


def axis_of(xy: np.ndarray) -> tuple[np.ndarray, float]:
    """First principal axis and the ratio of the two eigenvalues (small: well defined)."""
    y = xy - xy.mean(0)
    w, v = np.linalg.eigh(y.T @ y / len(xy))
    return v[:, 1], float(w[0] / w[1]) if w[1] > 0 else 1.0


def analyse(run: Path) -> dict[str, Any]:
    summary, tr = read_run(run)
    header, t, p, events = tr.header, tr.times, tr.poses, tr.events
    n = int(header.get("robots", p.shape[1] if p.size else 0))
    timeline = Timeline(tr)

    rows = []
    for k, rec in enumerate(summary.get("formations", [])):
        row: dict[str, Any] = {"formation": k, "name": rec.get("name"), "completed_at": rec.get("completed_at")}
        forms = header.get("formations") or []
        pts_k = forms[k].get("points") if k < len(forms) else None       # None: path following (offsets)
        tpl = np.asarray(pts_k, dtype=float) if pts_k is not None else None
        if rec.get("steady_state") is not None:
            row["steady_state"] = rec["steady_state"]
        at = rec.get("completed_at")
        assignment = rec.get("assignment") or []
        pairs = [(i, r) for i, r in enumerate(assignment) if r is not None]
        if at is not None and tpl is not None and len(pairs) >= 2:
            robots = np.array([i for i, _ in pairs])
            pts = tpl[np.array([r for _, r in pairs])]
            row["max_error"] = float(kabsch_residual(pts, p[frame_at(t, at), robots, :2]).max())
            row["roles_unique"] = len({r for _, r in pairs}) == len(pairs)
        places = [e for e in events if e["kind"] == "placement" and e.get("epoch") == k]
        if places:
            first = min(places, key=lambda e: e["t"])
            live = [i for i, up in enumerate(timeline.alive_at(first["t"])) if up]
            # the robots agree on where they stood when the agreement began (the previous
            # formation's completion): compare with that, not with where they are later
            began = float(t[0]) if k == 0 else (summary["formations"][k - 1].get("completed_at") or first["t"])
            xy = p[frame_at(t, began + 0.3), live, :2]
            true_c = xy.mean(0)
            axis, ratio = axis_of(xy)
            agreed = np.array([first["qx"], first["qy"]])
            row["centroid_error"] = float(np.hypot(first["cx"] - true_c[0], first["cy"] - true_c[1]))
            c = abs(float(axis @ agreed)) / max(float(np.linalg.norm(agreed)), 1e-12)
            row["axis_error_deg"] = math.degrees(math.acos(min(1.0, c)))
            row["axis_conditioning"] = ratio        # lambda2 / lambda1 of the true positions
            spread = [math.hypot(e["cx"] - first["cx"], e["cy"] - first["cy"]) for e in places]
            row["placement_spread"] = max(spread)
        rows.append(row)
    return {"summary": summary, "formations": rows, "epochs_at_end": _last_epochs(events, n)}


def _last_epochs(events: list[dict], n: int) -> list[int | None]:
    last: list[int | None] = [None] * n
    for e in events:
        if e["kind"] == "switch" and e.get("robot") is not None and 0 <= e["robot"] < n:
            last[e["robot"]] = e.get("to")
    return last
