"""Path-following runs drawn like the paper's Fig. 5 (``formation plot RUN_DIR``).

``snapshots.png``: on top the whole reference path with the robots' trails; below, one
panel zoomed on the team at the start, at the middle of each switch and when each
formation completed, with the trails since the previous panel and the formation's
reference points (squares, placed at the team's mean formation centre).
``errors.png``: the three errors of docs/design.md ("Path following") over time — distance
per robot, coordination per pair, orientation per robot — against the offsets of the
formation in force, with each formation's steady-state window shaded.
Both are computed from the trace alone, with the projection formation verify uses.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.collections import EllipseCollection, LineCollection, PatchCollection  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from formation.world.pathmetrics import TAIL, Polyline, frame_errors  # noqa: E402

VIEW = 1.1           # m: half-width of a zoomed snapshot


def _along(poly: Polyline, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Points and unit tangents of the polyline at arc lengths s."""
    s = np.clip(s, 0.0, poly.s0[-1] + poly.len[-1])
    k = np.clip(np.searchsorted(poly.s0, s, side="right") - 1, 0, len(poly.s0) - 1)
    t = poly.seg[k] / poly.len[k][:, None]
    return poly.a[k] + (s - poly.s0[k])[:, None] * t, t


def references(poly: Polyline, pose: np.ndarray, offsets: np.ndarray, roles: list[int | None]) -> np.ndarray:
    """The formation's points in the world at one frame: each role's offset from the
    robots' mean formation centre (arc length minus along offset) on the path."""
    pairs = [(i, r) for i, r in enumerate(roles) if r is not None and r < len(offsets)]
    if not pairs:
        return np.zeros((0, 2))
    s, _, _ = poly.project(pose[[i for i, _ in pairs], :2])
    centre = float(np.mean(s - offsets[[r for _, r in pairs], 0]))
    p, t = _along(poly, centre + offsets[:, 0])
    n = np.column_stack([-t[:, 1], t[:, 0]])
    return p + offsets[:, 1:2] * n


def _intervals(summary: dict[str, Any], t_end: float) -> list[tuple[float, float]]:
    out = []
    for f in summary["formations"]:
        start = f.get("started_at")
        start = t_end if start is None else float(start)
        end = f.get("completed_at")
        out.append((start, t_end if end is None else float(end)))
    return out


def plot_path_run(run_dir: Path, out: Path | None = None, tr: Any = None) -> tuple[Path, Path]:
    """Draw snapshots.png and errors.png (see the module docstring); return their paths.
    ``tr``: the run's trace if already read (formation.tools.view.tracefile.read_trace)."""
    from formation.tools.view.tracefile import read_trace

    run_dir = Path(run_dir)
    out = run_dir / "snapshots.png" if out is None else Path(out)
    err_out = out.with_name("errors.png" if out.name == "snapshots.png" else f"{out.stem}-errors.png")
    summary = json.loads((run_dir / "summary.json").read_text())
    tr = read_trace(run_dir / "trace.jsonl") if tr is None else tr
    header = tr.header
    poly = Polyline(np.asarray(header["path"]["points"], dtype=float))
    offsets = [np.asarray(f["offsets"], dtype=float) for f in header["formations"]]
    n, diam = tr.poses.shape[1], float(header.get("diameter", 0.12))
    transition = float(header["path"].get("transition", 0.0))
    spans = _intervals(summary, float(tr.times[-1]))
    identity: list[int | None] = list(range(n))

    # panels: (time, title, formation whose points to draw or None)
    pans: list[tuple[float, str, int | None]] = [(0.0, "start", None)]
    for k, (f, (start, _)) in enumerate(zip(summary["formations"], spans)):
        if k and f.get("started_at") is not None and start < tr.times[-1]:
            pans.append((min(start + 0.5 * transition, float(tr.times[-1])), f"switch to {f['name']}", None))
        if f.get("completed_at") is not None:
            pans.append((float(f["completed_at"]), f["name"], k))
    idx = [max(0, int(np.searchsorted(tr.times, t, side="right")) - 1) for t, _, _ in pans]

    ncols = min(len(pans), 4)
    nrows = math.ceil(len(pans) / ncols)
    fig = plt.figure(figsize=(3.4 * ncols, 2.6 + 3.4 * nrows))
    grid = fig.add_gridspec(nrows + 1, ncols, height_ratios=[0.75 * nrows] + [1.0] * nrows)
    colours = plt.get_cmap("tab10")(np.arange(n) % 10)
    over = fig.add_subplot(grid[0, :])
    over.plot(poly.p[:, 0], poly.p[:, 1], color="0.6", lw=1.0, ls="--")
    for i in range(n):
        over.plot(tr.poses[:, i, 0], tr.poses[:, i, 1], color=colours[i], lw=0.8)
    for j, fi in enumerate(idx):
        over.text(*tr.poses[fi, :, :2].mean(0), f"({chr(98 + j)})", fontsize=7, ha="center", va="bottom")
    over.set_aspect("equal", adjustable="datalim")
    over.set_title(f"{summary.get('scenario', '')} seed {summary.get('seed', '')}: "
                   f"{'completed' if summary.get('completed') else 'NOT completed'}", fontsize=10)
    over.set_xlabel("x (m)")
    over.set_ylabel("y (m)")
    over.tick_params(labelsize=8)

    for j, ((t, title, k), fi) in enumerate(zip(pans, idx)):
        ax = fig.add_subplot(grid[1 + j // ncols, j % ncols])
        pose = tr.poses[fi]
        xy = pose[:, :2]
        prev = idx[j - 1] if j else 0
        ax.plot(poly.p[:, 0], poly.p[:, 1], color="0.6", lw=1.0, ls="--")
        ax.add_collection(LineCollection([tr.poses[prev: fi + 1, i, :2] for i in range(n)], colors=colours,
                                         linewidths=0.8, alpha=0.7))
        if k is not None:
            roles = summary["formations"][k].get("assignment") or identity
            ref = references(poly, pose, offsets[k], roles)
            owner = {r: i for i, r in enumerate(roles) if r is not None}
            a = 1.5 * diam
            ax.add_collection(PatchCollection([Rectangle((x - a / 2, y - a / 2), a, a) for x, y in ref],
                                              facecolors="none", linewidths=1.0, zorder=4,
                                              edgecolors=[colours[owner[r]] if r in owner else "k"
                                                          for r in range(len(ref))]))
        ax.add_collection(EllipseCollection(np.full(n, diam), np.full(n, diam), np.zeros(n), units="xy",
                                            offsets=xy, offset_transform=ax.transData, facecolors=colours,
                                            edgecolors="k", linewidths=0.6, zorder=3))
        tip = xy + 0.75 * diam * np.column_stack([np.cos(pose[:, 2]), np.sin(pose[:, 2])])
        ax.add_collection(LineCollection(np.stack([xy, tip], 1), colors="k", linewidths=1.0, zorder=4))
        for i in range(n):
            ax.text(xy[i, 0] + 0.55 * diam, xy[i, 1] + 0.55 * diam, f"R{i}", fontsize=7, zorder=5)
        c = xy.mean(0)
        ax.set_xlim(c[0] - VIEW, c[0] + VIEW)
        ax.set_ylim(c[1] - VIEW, c[1] + VIEW)
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(f"({chr(98 + j)}) {title}  t={t:.1f} s", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
    _plot_errors(tr, poly, offsets, summary, spans, err_out)
    return out, err_out


def _plot_errors(tr: Any, poly: Polyline, offsets: list[np.ndarray], summary: dict[str, Any],
                 spans: list[tuple[float, float]], out: Path) -> None:
    n = tr.poses.shape[1]
    forms = summary["formations"]
    which = np.zeros(len(tr.times), dtype=int)       # the formation in force at each frame
    for k, (start, _) in enumerate(spans):
        which[tr.times >= start] = k
    dist = np.full((len(tr.times), n), np.nan)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
    coord = np.full((len(tr.times), len(pairs)), np.nan)
    orient = np.full((len(tr.times), n), np.nan)
    pair_at = {pq: p for p, pq in enumerate(pairs)}
    for fi, pose in enumerate(tr.poses):
        k = int(which[fi])
        roles = forms[k].get("assignment") or list(range(n))
        held = [i for i, r in enumerate(roles) if r is not None]     # (a robot that died holds none)
        if not held:
            continue
        d, c, o = frame_errors(poly, pose[held], offsets[k][np.asarray([roles[i] for i in held])])
        dist[fi, held], orient[fi, held] = d, o
        coord[fi, [pair_at[(held[a], held[b])] for a, b in zip(*np.triu_indices(len(held), 1))]] = c
    fig, axes = plt.subplots(3, 1, figsize=(9, 7.5), sharex=True)
    colours = plt.get_cmap("tab10")(np.arange(max(n, len(pairs))) % 10)
    floor = 1e-5
    for i in range(n):
        axes[0].plot(tr.times, np.maximum(dist[:, i], floor) * 100, color=colours[i], lw=0.8, label=f"R{i}")
        axes[2].plot(tr.times, np.maximum(orient[:, i], floor), color=colours[i], lw=0.8, label=f"R{i}")
    for p, (i, j) in enumerate(pairs):
        axes[1].plot(tr.times, np.maximum(coord[:, p], floor) * 100, color=colours[p], lw=0.8, label=f"R{i}-R{j}")
    for ax, label, data in zip(axes, ("distance error (cm)", "coordination error (cm)", "orientation error (deg)"),
                               (dist, coord, orient)):
        if np.isfinite(data).any():        # (nothing to draw: a log scale would have no range)
            ax.set_yscale("log")
        ax.set_ylabel(label, fontsize=9)
        ax.legend(fontsize=7, loc="upper right", ncol=3)
        ax.tick_params(labelsize=8)
        for k, (start, end) in enumerate(spans):
            if end > start:
                ax.axvspan(end - TAIL * (end - start), end, color="0.9", zorder=0)
            if forms[k].get("completed_at") is not None:
                ax.axvline(end, color="0.5", lw=0.6, ls=":")
    fig.suptitle(f"{summary.get('scenario', '')} seed {summary.get('seed', '')}: errors against the formation "
                 "in force; shaded: steady state (last 30 %)", fontsize=10)
    for k, (start, end) in enumerate(spans):
        axes[0].text(0.5 * (start + end), 1.02, forms[k]["name"], transform=axes[0].get_xaxis_transform(),
                     ha="center", fontsize=8)
    axes[2].set_xlabel("t (s)")
    fig.tight_layout()
    try:
        fig.savefig(out, dpi=110)
    finally:
        plt.close(fig)
