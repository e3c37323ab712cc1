"""The figures the studies write beside their results.json (the ``[viz]`` extra).

``draw(figure, ..., path)`` writes one, or, where matplotlib is not installed, says so in one
line on stderr and returns None: a sweep's results never depend on the extra.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any


def draw(figure: Callable[..., Path], *args: Any) -> Path | None:
    try:
        return figure(*args)
    except ModuleNotFoundError as exc:
        if (exc.name or "").split(".")[0] != "matplotlib":
            raise
        print(f"formation: {Path(args[-1]).name} not drawn: pip install 'formation[viz]' for the figures",
              file=sys.stderr)
        return None


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def stress_figure(rows: list[dict], path: Path) -> Path:
    """stress.png: completion and slowdown against message loss, a point per scenario."""
    plt = _pyplot()
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for r in rows:
        a1.scatter(r["loss"] * 100, r["completion_rate"] * 100)
        a1.annotate(r["scenario"], (r["loss"] * 100, r["completion_rate"] * 100), fontsize=7)
        if r["finish_ratio_median"] is not None:
            a2.scatter(r["loss"] * 100, r["finish_ratio_median"])
            a2.annotate(r["scenario"], (r["loss"] * 100, r["finish_ratio_median"]), fontsize=7)
    a1.set(xlabel="message loss (%)", ylabel="runs completing every formation (%)", ylim=(-5, 105))
    a2.set(xlabel="message loss (%)", ylabel="finish time / fault-free finish time (median)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def bench_figure(rows: list[dict[str, Any]], variants: list[str], path: Path) -> Path:
    """bench.png: wall time per sim second, cost, completion time and agreement time against N."""
    plt = _pyplot()
    ok = [r for r in rows if "error" not in r]
    variants = [v for v in variants if any(r["variant"] == v for r in ok)]
    fig, axes = plt.subplots(2, 2, figsize=(11, 8))
    panels = [("wall", "wall time per sim second, s", True), ("cost_ratio", "cost / optimum", False),
              ("time_ratio", "completion time / lower bound", False), ("agree_time", "time to agree, s", False)]
    for ax, (key, label, per_sim) in zip(axes.flat, panels):
        for v in variants:
            pts = [(r["n"], r[key] / r["sim"] if per_sim else r[key]) for r in ok
                   if r["variant"] == v and r.get(key) is not None and r["sim"] > 0]
            if pts:
                xs, ys = zip(*sorted(pts))
                ax.plot(xs, ys, "o-", label=v)
        ax.set_xscale("log")
        if per_sim:
            ax.set_yscale("log")
        ax.set_xlabel("robots N")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes.flat[0].legend()
    fig.suptitle("formation bench (in-memory, one run per size and variant)")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
