"""``formation verify RUN_DIR [--tol M] [--json]``: the check of a run from its files.

Exit 0 when every check of tools/view/verify.py holds, 1 when one fails, 2 when the
folder cannot be read (one line on stderr).  The report: one line per formation, a line
per failure, and a last one-line verdict.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from formation.tools.view.verify import Report


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``verify`` to the ``formation`` command's subparsers."""
    v = sub.add_parser("verify", help="judge a run from its summary.json and trace.jsonl alone")
    v.add_argument("run", metavar="RUN_DIR", help="run folder")
    v.add_argument("--tol", type=float, default=None, metavar="M",
                   help="metres a robot may stand off its point at a completion "
                        "(default: the scenario's tolerance + 0.02)")
    v.add_argument("--json", action="store_true", help="print the report as JSON")
    v.set_defaults(func=cmd_verify)


def cmd_verify(args: argparse.Namespace) -> int:
    # (imported here: main.py imports this module to register the command, and the check
    # needs scipy, which ``formation agent --help`` does not)
    from formation.tools.cli.main import UsageError
    from formation.tools.view.verify import RunError, verify

    if args.tol is not None and not (math.isfinite(args.tol) and args.tol > 0):
        raise UsageError(f"formation verify: --tol must be a positive number of metres, got {args.tol:g}")
    try:
        report = verify(Path(args.run), tol=args.tol)
    except RunError as exc:
        raise UsageError(f"formation verify: cannot read {args.run}: {exc}") from None
    print(report.to_json() if args.json else "\n".join(text(report)))
    return 0 if report.ok else 1


def text(r: Report) -> list[str]:
    """The human report: a line per formation, one per failure, the verdict last."""
    lines = [_switching_line(row) if r.kind == "switching" else _path_line(row) for row in r.formations]
    lines += [f"FAIL: {msg}" for msg in r.failures]
    return lines + [verdict(r)]


def verdict(r: Report) -> str:
    head = f"{'ok' if r.ok else 'FAIL'}: {len(r.formations)}/{r.formations_total} formations"
    sep = f"min separation {r.min_separation * 100:.1f} cm"
    if r.kind == "path":
        worst = {k: max((row[k] for row in r.formations), default=math.nan)
                 for k in ("distance_max", "coordination_max", "orientation_max_deg")}
        return (f"{head}; worst distance {worst['distance_max'] * 100:.2f} cm, coordination "
                f"{worst['coordination_max'] * 100:.2f} cm, orientation {worst['orientation_max_deg']:.2f} deg, "
                f"{sep}")
    worst_error = max((row["max_error"] for row in r.formations), default=math.nan)
    ratios = [row["cost_ratio"] for row in r.formations]
    mean = sum(ratios) / len(ratios) if ratios else math.nan
    return f"{head}, worst error {worst_error * 100:.1f} cm, {sep}, mean cost ratio {mean:.2f}"


def _switching_line(row: dict) -> str:
    bound = f", time {row['time_ratio']:.2f}x bound" if "time_ratio" in row else ""
    return (f"formation {row['formation']} {row['name']}: done at {row['completed_at']:.2f} s, "
            f"max error {row['max_error'] * 100:.1f} cm, cost {row['cost_ratio']:.2f}x optimum{bound}")


def _path_line(row: dict) -> str:
    return (f"formation {row['formation']} {row['name']}: distance {row['distance_max'] * 100:.2f} cm, "
            f"coordination {row['coordination_max'] * 100:.2f} cm, "
            f"orientation {row['orientation_max_deg']:.2f} deg (max)")
