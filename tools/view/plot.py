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
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection, PatchCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from formation.tools.view.tracefile import read_trace, targets  # noqa: E402

MAX_LABELS = 60     # more robots than this: no R{id} labels (they would only be ink)


class Panel(NamedTuple):
    t: float
    name: str
    formation: int | None    # index into summary["formations"], None for the start panel


def panels_of(summary: dict[str, Any]) -> list[Panel]:
    out = [Panel(0.0, "start", None)]
    for k, f in enumerate(summary["formations"]):
        if f.get("completed_at") is not None:
            out.append(Panel(float(f["completed_at"]), f["name"], k))
    return out


def panels(run_dir: Path) -> list[Panel]:
    """The panels plot_run draws for this run folder: start, then each completed formation."""
    return panels_of(json.loads((Path(run_dir) / "summary.json").read_text()))


def robot_colours(n: int) -> np.ndarray:
    """One RGBA colour per robot: tab10 for small teams, turbo beyond."""
    return plt.get_cmap("tab10" if n <= 10 else "turbo")(np.linspace(0, 1, n) if n > 10 else np.arange(n))


def view_bounds(points: np.ndarray, diameter: float) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corners of a view of ``points`` (K, 2), with a margin."""
    lo, hi = points.min(0), points.max(0)
    margin = max(2.0 * diameter, 0.06 * float((hi - lo).max()))
    return lo - margin, hi + margin


def plot_run(run_dir: Path, out: Path | None = None) -> Path:
    """Draw the run's snapshots (see the module docstring) into a PNG; return its path."""
    run_dir = Path(run_dir)
    out = run_dir / "snapshots.png" if out is None else Path(out)
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = read_trace(run_dir / "trace.jsonl")
    if "path" in tr.header:     # path following (Section V): Fig. 5-style figures, tools/view/plot_path.py
        from formation.tools.view.plot_path import plot_path_run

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
    lo, hi = view_bounds(np.concatenate(allxy), diam)

    ncols = min(len(pans), 4)
    nrows = math.ceil(len(pans) / ncols)
    span = hi - lo
    w = 3.6
    h = max(1.8, min(3 * w, w * span[1] / span[0]))
    fig, axes = plt.subplots(nrows, ncols, figsize=(w * ncols, h * nrows + 0.6), squeeze=False)
    colours = robot_colours(n)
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
