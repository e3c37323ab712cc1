"""The ``formation`` command: the parser, the exit codes, and the flags commands share.

Exit codes: 0 success (a run: every formation completed; verify: every check holds), 1 the run
ended without completing (or a check failed), 2 bad input (one line on stderr, no traceback),
130 interrupted.  Each group of subcommands lives in a module of its own (runs, views, studies,
verify, wire) that registers its parsers here; they import what they run only when they run it, so
that ``formation agent --help`` starts without scipy or matplotlib.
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


def scenario_arg(text: str) -> Path:
    """A SCENARIO argument: a file, else the name of a shipped scenario (``formation scenarios``)."""
    from formation.scenarios.shipped import resolve

    return resolve(text)


def out_dir(cmd: str, path: str) -> Path:
    """An --out folder: created by the command; an existing file there is an error."""
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise UsageError(f"formation {cmd}: --out {out} exists and is not a folder")
    return out


def run_dir(cmd: str, path: str) -> Path:
    """A RUN_DIR argument: a folder holding the run's trace.jsonl."""
    folder = Path(path)
    if not folder.is_dir():
        raise UsageError(f"formation {cmd}: {folder} is not a run folder")
    if not (folder / "trace.jsonl").is_file():
        raise UsageError(f"formation {cmd}: {folder} holds no trace.jsonl")
    return folder


def positive_jobs(cmd: str, jobs: int | None) -> int | None:
    if jobs is not None and jobs < 1:
        raise UsageError(f"formation {cmd}: --jobs must be at least 1")
    return jobs


def build_parser() -> argparse.ArgumentParser:
    from formation.tools.cli import ros2, runs, studies, verify, views, wire

    p = _Parser(prog="formation", description="Distributed multi-robot formation switching "
                                              "(formation COMMAND --help for each command).")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser, metavar="COMMAND")
    for group in (runs, ros2, verify, views, studies, wire):
        group.register(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    from formation.scenarios.load import ScenarioError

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
