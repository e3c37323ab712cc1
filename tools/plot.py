"""Snapshots of a run like the paper's Fig. 3: ``formation plot RUN_DIR``.

One panel at t = 0 and one at each formation's completion time (summary.json), each with
the robots at their true poses (trace.jsonl frame at or just before that time), their
trails since the previous panel, and the formation's target points in the world.  The
targets come from the robots' ``placement`` events (centroid and axis, agents/placement.py);
a formation without one is fitted rigidly (Kabsch) to its assigned robots' positions.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import matplotlib
import msgspec
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection, PatchCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from agents.placement import place  # noqa: E402

MAX_LABELS = 60     # more robots than this: no R{id} labels (they would only be ink)


class Panel(NamedTuple):
    t: float
    name: str
    formation: int | None    # index into summary["formations"], None for the start panel


class Trace(NamedTuple):
    header: dict[str, Any]
    times: np.ndarray        # (F,)
    poses: np.ndarray        # (F, N, 3)
    placements: dict[int, dict[int, dict[str, Any]]]   # epoch -> robot -> last placement event


def panels_of(summary: dict[str, Any]) -> list[Panel]:
    out = [Panel(0.0, "start", None)]
    for k, f in enumerate(summary["formations"]):
        if f.get("completed_at") is not None:
            out.append(Panel(float(f["completed_at"]), f["name"], k))
    return out


def panels(run_dir: Path) -> list[Panel]:
    """The panels plot_run draws for this run folder: start, then each completed formation."""
    return panels_of(json.loads((Path(run_dir) / "summary.json").read_text()))


def read_trace(path: Path) -> Trace:
    """One pass over trace.jsonl: header, frames as arrays, placement events per epoch."""
    dec = msgspec.json.Decoder()
    header: dict[str, Any] = {}
    times: list[float] = []
    poses: list[list[list[float]]] = []
    placements: dict[int, dict[int, dict[str, Any]]] = {}
    with open(path, "rb") as fh:
        for line in fh:
            if not line.strip():
                continue
            rec = dec.decode(line)
            kind = rec.get("type")
            if kind == "frame":
                times.append(rec["t"])
                poses.append(rec["poses"])
            elif kind == "header":
                header = rec
            elif kind == "event" and rec.get("kind") == "placement" and rec.get("epoch") is not None:
                placements.setdefault(int(rec["epoch"]), {})[rec.get("robot")] = rec
    if not times:
        raise ValueError(f"{path}: no frames")
    arr = np.asarray(poses, float).reshape(len(times), -1, 3)
    return Trace(header, np.asarray(times, float), arr, placements)


def kabsch(template: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The template moved by the rigid motion (no reflection) taking src (template rows)
    onto dst best in least squares."""
    ps, pd = src.mean(0), dst.mean(0)
    r = np.eye(2)
    if len(src) >= 2:
        u, _, vt = np.linalg.svd((src - ps).T @ (dst - pd))
        d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
        r = vt.T @ np.diag([1.0, d]) @ u.T
    return (template - ps) @ r.T + pd


def targets(tr: Trace, k: int, t: float, assignment: list[int | None], xy: np.ndarray) -> np.ndarray:
    """Formation k's target points in the world, (M, 2)."""
    pts = tr.header["formations"][k].get("points") or []    # path formations carry offsets only
    if not pts:
        return np.zeros((0, 2))
    events = [e for e in tr.placements.get(k, {}).values() if e["t"] <= t + 1e-9] or \
        list(tr.placements.get(k, {}).values())
    if events:   # robots agree to rounding; the median shrugs off a straggler
        c = np.median([[e["cx"], e["cy"], e["qx"], e["qy"]] for e in events], axis=0)
        return np.asarray(place(pts, (c[0], c[1]), (c[2], c[3])), float)
    pairs = [(r, i) for i, r in enumerate(assignment) if r is not None and 0 <= r < len(pts)]
    tpl = np.asarray(pts, float)
    if not pairs:
        return tpl[:0]
    roles, ids = zip(*pairs, strict=True)
    return kabsch(tpl, tpl[list(roles)], xy[list(ids)])


def plot_run(run_dir: Path, out: Path | None = None) -> Path:
    """Draw the run's snapshots (see the module docstring) into a PNG; return its path."""
    run_dir = Path(run_dir)
    out = run_dir / "snapshots.png" if out is None else Path(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = read_trace(run_dir / "trace.jsonl")
    if "path" in tr.header:     # path following (Section V): Fig. 5-style figures, tools/plot_path.py
        from tools.plot_path import plot_path_run

        return plot_path_run(run_dir, out, tr)[0]
    n, diam = tr.poses.shape[1], float(tr.header.get("diameter", 0.12))
    pans = panels_of(summary)
    idx = [max(0, int(np.searchsorted(tr.times, p.t, side="right")) - 1) for p in pans]

    scenes = []      # (panel, frame index, previous frame index, assignment or None, targets)
    for j, (p, fi) in enumerate(zip(pans, idx, strict=True)):
        xy = tr.poses[fi, :, :2]
        asg = tgt = None
        if p.formation is not None:
            asg = list(summary["formations"][p.formation].get("assignment") or [None] * n)
            tgt = targets(tr, p.formation, p.t, asg, xy)
        scenes.append((p, fi, idx[j - 1] if j else fi, asg, tgt))

    allxy = [tr.poses[: max(idx) + 1, :, :2].reshape(-1, 2)] + [s[4] for s in scenes if s[4] is not None]
    pts = np.concatenate(allxy)
    lo, hi = pts.min(0), pts.max(0)
    margin = max(2.0 * diam, 0.06 * float((hi - lo).max()))
    lo, hi = lo - margin, hi + margin

    ncols = min(len(pans), 4)
    nrows = math.ceil(len(pans) / ncols)
    span = hi - lo
    w = 3.6
    h = max(1.8, min(3 * w, w * span[1] / span[0]))
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows + 0.6), squeeze=False)
    colours = plt.get_cmap("tab10" if n <= 10 else "turbo")(np.linspace(0, 1, n) if n > 10 else np.arange(n))
    label = n <= MAX_LABELS
    for j, ax in enumerate(axes.flat):
        if j >= len(scenes):
            ax.set_visible(False)
            continue
        p, fi, fprev, asg, tgt = scenes[j]
        pose = tr.poses[fi]
        xy = pose[:, :2]
        free = np.array([asg is not None and (i >= len(asg) or asg[i] is None) for i in range(n)])
        trails = [tr.poses[fprev: fi + 1, i, :2] for i in range(n)]
        ax.add_collection(LineCollection(trails, colors=colours, linewidths=0.8, alpha=0.6))
        if tgt is not None and len(tgt):
            owner = {r: i for i, r in enumerate(asg or []) if r is not None}
            edge = [colours[owner[r]] if r in owner else "k" for r in range(len(tgt))]
            a = 1.5 * diam      # squares frame the robots that reached them
            ax.add_collection(PatchCollection([Rectangle((x - a / 2, y - a / 2), a, a) for x, y in tgt],
                                              facecolors="none", edgecolors=edge, linewidths=1.0, zorder=4))
        face = np.where(free[:, None], np.array([[0.0, 0.0, 0.0, 0.0]]), colours)
        ax.add_collection(EllipseCollection(
            np.full(n, diam), np.full(n, diam), np.zeros(n), units="xy", offsets=xy,
            offset_transform=ax.transData, facecolors=face,
            edgecolors=np.where(free[:, None], np.array([[0.5, 0.5, 0.5, 1.0]]), np.array([[0, 0, 0, 1.0]])),
            linewidths=np.where(free, 1.2, 0.6), zorder=3))
        tip = xy + 0.75 * diam * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
        ax.add_collection(LineCollection(np.stack([xy, tip], 1), colors="k", linewidths=1.0, zorder=4))
        if label:
            for i in range(n):
                ax.text(xy[i, 0] + 0.55 * diam, xy[i, 1] + 0.55 * diam, f"R{i}", fontsize=7,
                        color="0.5" if free[i] else "k", zorder=5)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"({chr(97 + j)}) {p.name}  t={p.t:.2f} s", fontsize=10)
        ax.set_xlabel("x (m)")
        if j % ncols == 0:
            ax.set_ylabel("y (m)")
        ax.tick_params(labelsize=8)
    state = "completed" if summary.get("completed") else "NOT completed"
    fig.suptitle(f"{summary.get('scenario', '')} seed {summary.get('seed', '')}: {state}"
                 f" ({len(pans) - 1}/{len(summary['formations'])} formations)", fontsize=11)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=120)
    finally:
        plt.close(fig)
    return out
