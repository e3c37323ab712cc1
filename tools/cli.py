"""The ``formation`` command.

    formation run SCENARIO.toml --out DIR [--seed N] [--transport memory|zenoh]
    formation plot RUN_DIR [--out FILE.png]

Exit codes: 0 every formation completed, 1 the run ended without completing, 2 bad input
(one line on stderr, no traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


class UsageError(Exception):
    """Bad input from the user: printed as one line, exit code 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse prints usage too)
        raise UsageError(f"{self.prog}: {message}")


def _print_table(summary: dict) -> None:
    print(f"{summary['scenario']} (seed {summary['seed']}, {summary['transport']}): "
          f"{'completed' if summary['completed'] else 'NOT completed'} in {summary['sim_time']:.1f} s sim, "
          f"{summary['wall_time']:.2f} s wall ({summary.get('speedup') or 0:.0f}x real time)")
    print(f"  {'formation':<12} {'completed at':>12}  assignment (robot -> role)")
    for f in summary["formations"]:
        at = "-" if f["completed_at"] is None else f"{f['completed_at']:.2f} s"
        roles = " ".join("-" if r is None else str(r) for r in (f["assignment"] or []))
        print(f"  {f['name']:<12} {at:>12}  {roles}")
    msg = summary["messages"]
    sep = summary.get("min_separation")
    print(f"  min separation {'-' if sep is None else f'{sep * 100:.1f} cm'}, collisions {summary['collisions']}, "
          f"messages sent {msg['sent']} delivered {msg['delivered']} dropped {msg['dropped']} "
          f"rejected {msg['rejected']}")


def cmd_run(args: argparse.Namespace) -> int:
    from scenarios.load import load

    sc = load(args.scenario)
    if args.seed is not None and args.seed < 0:
        raise UsageError("formation run: --seed must be >= 0")
    if args.transport == "zenoh":
        raise UsageError("formation run: --transport zenoh is not available in this version "
                         "(use --transport memory)")
    from tools.run import run

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"formation run: --out {out} exists and is not a folder")
    summary = run(sc, seed=args.seed, out=out, progress=True)
    if not args.quiet:
        _print_table(summary)
    return 0 if summary["completed"] else 1


def cmd_plot(args: argparse.Namespace) -> int:
    from tools.plot import plot_run

    run_dir = Path(args.run)
    if not (run_dir / "trace.jsonl").is_file() or not (run_dir / "summary.json").is_file():
        raise UsageError(f"formation plot: {run_dir} holds no summary.json and trace.jsonl")
    path = plot_run(run_dir, Path(args.out) if args.out else None)
    print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="formation", description="Distributed multi-robot formation switching.")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a scenario and write summary.json and trace.jsonl")
    r.add_argument("scenario", help="scenario file (TOML)")
    r.add_argument("--out", required=True, help="folder for summary.json and trace.jsonl")
    r.add_argument("--seed", type=int, default=None, help="overrides the scenario's seed")
    r.add_argument("--transport", choices=["memory", "zenoh"], default="memory")
    r.add_argument("--quiet", action="store_true", help="no table on stdout")
    r.set_defaults(func=cmd_run)
    pl = sub.add_parser("plot", help="draw a run like the paper's Fig. 3")
    pl.add_argument("run", help="run folder")
    pl.add_argument("--out", default=None, help="PNG file (default RUN/snapshots.png)")
    pl.set_defaults(func=cmd_plot)
    return p


def main(argv: list[str] | None = None) -> int:
    from scenarios.load import ScenarioError

    try:
        args = build_parser().parse_args(argv)
        return int(args.func(args))
    except (UsageError, ScenarioError) as exc:
        print(str(exc), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("formation: interrupted", file=sys.stderr)
        return 130
    except (OSError, json.JSONDecodeError) as exc:
        print(f"formation: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
