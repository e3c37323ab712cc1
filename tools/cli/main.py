"""The ``formation`` command.

    formation run SCENARIO.toml --out DIR [--seed N] [--transport memory|zenoh] [--speed K]
    formation world SCENARIO.toml --listen tcp/0.0.0.0:7447 --out DIR [--speed K]
    formation agent SCENARIO.toml --id I --connect tcp/HOST:7447 [--speed K]
    formation plot RUN_DIR [--out FILE.png]
    formation animate RUN_DIR [--out run.gif|run.mp4] [--fps F] [--speed K]
    formation export RUN_DIR [--mcap run.mcap]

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


def _distributed_only(sc, command: str) -> None:
    if sc.placement.rule == "optimal":
        raise UsageError(f"formation {command}: placement.rule = \"optimal\" is a central planner's baseline "
                         "and runs in-process only (--transport memory)")


def _caution(sc, command: str) -> None:
    from formation.scenarios.load import cautions

    for line in cautions(sc):
        print(f"formation {command}: warning: {line}", file=sys.stderr)


def cmd_run(args: argparse.Namespace) -> int:
    from formation.scenarios.load import load

    sc = load(args.scenario)
    _caution(sc, "run")
    if args.transport == "zenoh":
        _distributed_only(sc, "run")
    if args.seed is not None and args.seed < 0:
        raise UsageError("formation run: --seed must be >= 0")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"formation run: --out {out} exists and is not a folder")
    key = _team_key(args)
    if args.transport == "zenoh":
        from formation.tools.launch.deploy import spawn_run

        _check_speed(args.speed)
        code = spawn_run(Path(args.scenario), out, args.seed, args.speed, wait=args.wait, key_file=args.key_file)
        summary_path = out / "summary.json"
        if not summary_path.is_file():
            raise UsageError(f"formation run: the world process wrote no summary (see {out / 'processes.log'})")
        summary = json.loads(summary_path.read_text())
        if not args.quiet:
            _print_table(summary)
        _record(out, args.record, "run")
        return code if code in (0, 1, 2) else 1
    from formation.tools.launch.run import run

    summary = run(sc, seed=args.seed, out=out, progress=True, key=key)
    if not args.quiet:
        _print_table(summary)
    _record(out, args.record, "run")
    return 0 if summary["completed"] else 1


def _record(out: Path, formats: list[str], cmd: str) -> None:
    """--record: the recordings asked for, made from the run's trace once it is written."""
    if "mcap" in formats:
        from formation.tools.view.export import export_mcap
        from formation.tools.view.tracefile import TraceError

        try:
            export_mcap(out, out / "run.mcap")
        except TraceError as exc:
            raise UsageError(f"formation {cmd}: --record mcap: {exc}") from None


def add_record_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", action="append", choices=["mcap"], default=[],
                   help="also write DIR/run.mcap (Foxglove's schemas; see formation export)")


def _check_speed(speed: float) -> None:
    if not speed > 0 or speed > 1000:
        raise UsageError(f"formation: --speed must be in (0, 1000], got {speed:g}")


def _team_key(args: argparse.Namespace) -> bytes | None:
    """--key-file, else $FORMATION_TEAM_KEY / $FORMATION_TEAM_KEY_FILE (transport/auth.py)."""
    from formation.transport.auth import TeamKeyError, load_team_key

    try:
        return load_team_key(args.key_file)
    except TeamKeyError as exc:
        raise UsageError(str(exc)) from None


def add_key_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--key-file", metavar="PATH", default=None,
                   help="team key (hex or text, >= 16 bytes): sign and check every message; "
                        "default $FORMATION_TEAM_KEY or $FORMATION_TEAM_KEY_FILE")


def _zenoh_options(args: argparse.Namespace):
    from formation.transport.zenoh import ZenohOptions

    if args.config is not None and not Path(args.config).is_file():
        raise UsageError(f"formation: --config {args.config}: no such file")
    return ZenohOptions(mode=args.mode, connect=args.connect or [], listen=args.listen or [], config=args.config,
                        multicast=args.multicast, lease_ms=args.lease)


def _deploy(fn, *fargs) -> int:
    from formation.tools.launch.deploy import DeployError
    from formation.transport.zenoh import ZenohError

    try:
        return fn(*fargs)
    except DeployError as exc:
        print(str(exc), file=sys.stderr)
        return exc.code
    except ZenohError as exc:
        print(f"formation: {exc}", file=sys.stderr)
        return 2


def cmd_world(args: argparse.Namespace) -> int:
    from formation.scenarios.load import load
    from formation.tools.launch.deploy import world_main

    sc = load(args.scenario)
    _caution(sc, "world")
    _distributed_only(sc, "world")
    _check_speed(args.speed)
    seed = sc.seed if args.seed is None else args.seed
    code = _deploy(world_main, sc, seed, _zenoh_options(args), Path(args.out), args.speed, args.wait,
                   _team_key(args))
    if (Path(args.out) / "trace.jsonl").is_file():
        _record(Path(args.out), args.record, "world")
    return code


def cmd_agent(args: argparse.Namespace) -> int:
    from formation.scenarios.load import load
    from formation.tools.launch.deploy import agent_main

    sc = load(args.scenario)
    _distributed_only(sc, "agent")
    _check_speed(args.speed)
    return _deploy(agent_main, sc, args.id, _zenoh_options(args), args.speed, args.wait, _team_key(args))


def add_zenoh_flags(p: argparse.ArgumentParser) -> None:
    """The transport flags of zenoh's own tools, shared by every process command."""
    p.add_argument("--mode", choices=["peer", "client", "router"], default="peer", help="zenoh session mode")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/10.0.0.5:7447")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on, e.g. tcp/0.0.0.0:7447")
    p.add_argument("--config", metavar="FILE.json5", default=None, help="a full zenoh configuration (router, TLS, ACL)")
    p.add_argument("--multicast", action="store_true", help="turn multicast scouting on (off by default)")
    p.add_argument("--lease", type=int, default=None, metavar="MS", help="zenoh transport lease in ms")


def cmd_stress(args: argparse.Namespace) -> int:
    from formation.tools.study.stress import parse_seeds, stress, table

    try:
        seeds = parse_seeds(args.seeds)
        if args.jobs is not None and args.jobs < 1:
            raise ValueError("--jobs must be at least 1")
        report = stress(args.scenarios, seeds, Path(args.out), jobs=args.jobs)
    except ValueError as exc:
        raise UsageError(f"formation stress: {exc}") from None
    print(table(report["scenarios"]))
    print(f"{len(report['runs'])} runs ({len(seeds)} seeds, each also fault-free) in {report['wall_time']} s "
          f"on {report['jobs']} workers; results in {Path(args.out) / 'results.json'}")
    return 0 if all(r["errors"] == 0 for r in report["scenarios"]) else 1


def cmd_campaign(args: argparse.Namespace) -> int:
    from formation.tools.study.campaign import campaign, parse_cases

    try:
        cases = parse_cases(args.cases)
        if args.jobs is not None and args.jobs < 1:
            raise ValueError("--jobs must be at least 1")
        out = Path(args.out)
        if out.exists() and not out.is_dir():
            raise ValueError(f"--out {out} exists and is not a folder")
    except ValueError as exc:
        raise UsageError(f"formation campaign: {exc}") from None
    report = campaign(cases, out, faults=args.faults, jobs=args.jobs, path=args.path)
    failed = report["failed"]
    print(f"{report['passed']}/{len(cases)} cases passed in {report['wall_time']} s on {report['jobs']} workers"
          + (f"; failed: {', '.join(map(str, failed))}" if failed else "")
          + f"; results in {out / 'results.json'}")
    return 0 if not failed else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from formation.tools.study import bench

    try:
        sizes = bench.parse_sizes(args.sizes) if args.sizes else list(bench.QUICK_SIZES if args.quick
                                                                      else bench.SIZES)
        variants = bench.parse_variants(args.variants) if args.variants else list(bench.VARIANTS)
        if args.jobs < 1:
            raise ValueError("--jobs must be at least 1")
        if args.paper_repeats is not None and args.paper_repeats < 0:
            raise ValueError("--paper-repeats must be at least 0")
    except ValueError as exc:
        raise UsageError(f"formation bench: {exc}") from None
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"formation bench: --out {out} exists and is not a folder")
    repeats = args.paper_repeats if args.paper_repeats is not None else (1 if args.quick else 3)
    print(f"formation bench: sizes {','.join(map(str, sizes))}, variants {','.join(variants)}, "
          f"{args.jobs} side by side", flush=True)
    every = bool(args.sizes) or args.quick        # the default command leaves the slow variants out at N = 250
    report = bench.bench(out, sizes, variants, seed=args.seed, jobs=args.jobs,
                         paper_repeats=repeats, duration=args.duration,
                         log=lambda line: print(line, flush=True), every=every)
    print(bench.report_text(report))
    print(f"results in {out / 'results.json'}, plots in {out / 'bench.png'}")
    return 0 if all(r.get("completed") for r in report["rows"]) else 1


def cmd_plot(args: argparse.Namespace) -> int:
    from formation.tools.view.plot import plot_run

    run_dir = Path(args.run)
    if not (run_dir / "trace.jsonl").is_file() or not (run_dir / "summary.json").is_file():
        raise UsageError(f"formation plot: {run_dir} holds no summary.json and trace.jsonl")
    path = plot_run(run_dir, Path(args.out) if args.out else None)
    print(f"wrote {path}")
    return 0


def _run_dir(cmd: str, path: str) -> Path:
    run_dir = Path(path)
    if not run_dir.is_dir():
        raise UsageError(f"formation {cmd}: {run_dir} is not a run folder")
    if not (run_dir / "trace.jsonl").is_file():
        raise UsageError(f"formation {cmd}: {run_dir} holds no trace.jsonl")
    return run_dir


def cmd_animate(args: argparse.Namespace) -> int:
    from formation.tools.view.animate import SUFFIXES, animate, video_support
    from formation.tools.view.tracefile import TraceError

    run_dir = _run_dir("animate", args.run)
    out = Path(args.out) if args.out else run_dir / "run.gif"
    if out.suffix.lower() not in SUFFIXES:
        raise UsageError(f"formation animate: --out {out}: write a .gif or an .mp4")
    if out.suffix.lower() == ".mp4" and not video_support():
        raise UsageError("formation animate: .mp4 needs imageio-ffmpeg: pip install 'formation[video]' "
                         "(or write a .gif)")
    if not 0 < args.fps <= 60:
        raise UsageError(f"formation animate: --fps must be in (0, 60], got {args.fps:g}")
    if not 0 < args.speed <= 1000:
        raise UsageError(f"formation animate: --speed must be in (0, 1000], got {args.speed:g}")
    try:
        r = animate(run_dir, out, fps=args.fps, speed=args.speed, progress=not args.quiet)
    except TraceError as exc:
        raise UsageError(f"formation animate: {exc}") from None
    print(f"wrote {r.path}: {r.frames} frames at {args.fps:g} fps, {r.size / 1e6:.2f} MB, in {r.seconds:.1f} s")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from formation.tools.view.export import export_mcap
    from formation.tools.view.tracefile import TraceError

    run_dir = _run_dir("export", args.run)
    out = Path(args.mcap) if args.mcap else run_dir / "run.mcap"
    try:
        r = export_mcap(run_dir, out)
    except TraceError as exc:
        raise UsageError(f"formation export: {exc}") from None
    print(f"wrote {r.path}: {sum(r.messages.values())} messages on {sum(1 for v in r.messages.values() if v)} "
          f"channels, {r.size / 1e6:.2f} MB")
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
    r.add_argument("--speed", type=float, default=1.0, help="zenoh: run the wall clock K times faster")
    r.add_argument("--wait", type=float, default=60.0, help="zenoh: seconds to wait for every process")
    add_key_flag(r)
    add_record_flag(r)
    r.set_defaults(func=cmd_run)
    w = sub.add_parser("world", help="the physics process of a multi-process run (zenoh)")
    w.add_argument("scenario")
    w.add_argument("--out", required=True)
    w.add_argument("--seed", type=int, default=None)
    w.add_argument("--speed", type=float, default=1.0)
    w.add_argument("--wait", type=float, default=60.0, help="seconds to wait for every robot to come up")
    add_zenoh_flags(w)
    add_key_flag(w)
    add_record_flag(w)
    w.set_defaults(func=cmd_world)
    a = sub.add_parser("agent", help="one robot of a multi-process run (zenoh)")
    a.add_argument("scenario")
    a.add_argument("--id", type=int, required=True, help="robot id, 0..count-1")
    a.add_argument("--speed", type=float, default=1.0)
    a.add_argument("--wait", type=float, default=60.0, help="seconds to wait for the world")
    add_zenoh_flags(a)
    add_key_flag(a)
    a.set_defaults(func=cmd_agent)
    st = sub.add_parser("stress", help="run scenarios x seeds (and their fault-free twins), tabulate")
    st.add_argument("scenarios", nargs="+", help="scenario files or folders of them")
    st.add_argument("--seeds", default="1-20", help="e.g. 1-20 or 1,4,9 (default 1-20)")
    st.add_argument("--out", required=True, help="folder for every run, results.json and stress.png")
    st.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core, at most 2)")
    st.set_defaults(func=cmd_stress)

    ca = sub.add_parser("campaign", help="random scenarios nobody tuned for: run, check, list the failures")
    ca.add_argument("--cases", default="1-100", help="case numbers, e.g. 1-100 or 5,17 (each seeds one scenario)")
    ca.add_argument("--faults", action="store_true", help="4-30 robots, with crashes, restarts and partitions")
    ca.add_argument("--path", action="store_true", help="coordinated path following (Section V) instead")
    ca.add_argument("--out", required=True, help="folder for every run and results.json")
    ca.add_argument("--jobs", type=int, default=None, help="worker processes (default: up to 2)")
    ca.set_defaults(func=cmd_campaign)
    b = sub.add_parser("bench", help="scale and quality: sizes x variants against the optimum and the bound")
    b.add_argument("--out", required=True, help="folder for every run, results.json and bench.png")
    b.add_argument("--quick", action="store_true", help="small sizes (6, 12), one paper-scenario repeat")
    b.add_argument("--sizes", default=None, help="team sizes, every variant at each (default 6,25,100 for "
                                                 "all, and 250 for team, choice, optimal)")
    b.add_argument("--variants", default=None, help="some of paper,moments,team,choice,optimal,nearest (default all)")
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--jobs", type=int, default=2, help="runs side by side (default 2)")
    b.add_argument("--duration", type=float, default=None, help="sim seconds allowed (default grows with N)")
    b.add_argument("--paper-repeats", type=int, default=None,
                   help="paper scenario runs timed (median; 0: none; default 3, 1 with --quick)")
    b.set_defaults(func=cmd_bench)
    pl = sub.add_parser("plot", help="draw a run like the paper's Fig. 3")
    pl.add_argument("run", help="run folder")
    pl.add_argument("--out", default=None, help="PNG file (default RUN/snapshots.png)")
    pl.set_defaults(func=cmd_plot)
    an = sub.add_parser("animate", help="render a run as a GIF (or MP4, with the video extra)")
    an.add_argument("run", help="run folder")
    an.add_argument("--out", default=None, help="FILE.gif or FILE.mp4 (default RUN/run.gif)")
    an.add_argument("--fps", type=float, default=10.0, help="frames per second of the animation (default 10)")
    an.add_argument("--speed", type=float, default=4.0, help="sim seconds per animation second (default 4)")
    an.add_argument("--quiet", action="store_true", help="no progress bar")
    an.set_defaults(func=cmd_animate)
    ex = sub.add_parser("export", help="write a run as an MCAP recording for Foxglove")
    ex.add_argument("run", help="run folder")
    ex.add_argument("--mcap", default=None, help="FILE.mcap (default RUN/run.mcap)")
    ex.set_defaults(func=cmd_export)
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


if __name__ == "__main__":
    sys.exit(main())
