"""``formation run | world | agent | scenarios``: running a scenario, in process or as processes
(the ROS 2 processes: tools/cli/ros2.py)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from formation.tools.cli.main import UsageError, out_dir, scenario_arg


def print_table(summary: dict) -> None:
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
    if args.transport != "memory":
        _distributed_only(sc, "run")
    if args.seed is not None and args.seed < 0:
        raise UsageError("formation run: --seed must be >= 0")
    if args.procs is not None and args.transport == "memory":
        raise UsageError("formation run: --procs is for --transport zenoh or ros2 (agent processes)")
    out = out_dir("run", args.out)
    key = _team_key(args)
    if args.transport != "memory":
        from formation.tools.launch.ids import process_groups
        from formation.tools.launch.spawn import spawn_run

        try:
            groups = process_groups(sc, args.seed, args.procs)
        except ValueError as exc:
            raise UsageError(f"formation run: {exc}") from None
        speed, why = _pace(args.speed, sc.robots.count, len(groups))
        code = spawn_run(Path(args.scenario), out, args.seed, speed, wait=args.wait, key_file=args.key_file,
                         groups=groups, ros2=args.transport == "ros2")
        summary_path = out / "summary.json"
        if not summary_path.is_file():
            raise UsageError(f"formation run: the {'recorder' if args.transport == 'ros2' else 'world'} process "
                             f"wrote no summary (see {out / 'processes.log'})")
        summary = json.loads(summary_path.read_text())
        if why is not None:
            from formation.world.trace import write_summary

            summary["speed_auto"] = why
            write_summary(summary_path, summary)
        if not args.quiet:
            print_table(summary)
        _record(out, args.record, "run")
        return code if code in (0, 1, 2) else 1
    from formation.tools.launch.run import run

    summary = run(sc, seed=args.seed, out=out, progress=True, key=key)
    if not args.quiet:
        print_table(summary)
    _record(out, args.record, "run")
    return 0 if summary["completed"] else 1


def _record(out: Path, formats: list[str], cmd: str) -> None:
    """--record: the recordings asked for, made from the run's trace once it is written."""
    if "mcap" in formats:
        from formation.tools.cli.views import needs_viz, trace_errors

        with needs_viz(f"formation {cmd} --record mcap"):
            from formation.tools.view.export import export_mcap
        with trace_errors(f"formation {cmd}: --record mcap"):
            export_mcap(out, out / "run.mcap")


def _add_record_flag(p: argparse.ArgumentParser) -> None:
    p.add_argument("--record", action="append", choices=["mcap"], default=[],
                   help="also write DIR/run.mcap (Foxglove's schemas; see formation export)")


def _speed_arg(text: str) -> float | str:
    if text == "auto":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or auto, got {text!r}") from None


def _pace(given: float | str, n: int, processes: int) -> tuple[float, str | None]:
    """``run --transport zenoh --speed``: a number, or ``auto`` (tools/launch/pace.py) — the
    speed and, for auto, why; a speed the machine cannot hold is warned about."""
    from formation.tools.launch import pace

    ncores = pace.cores()
    if given == "auto":
        speed, why = pace.auto_speed(n, processes, ncores)
        print(f"formation run: --speed auto: {speed:g}: {why}", file=sys.stderr)
        return speed, why
    speed = float(given)
    _check_speed(speed)
    if (warning := pace.overload(n, processes, speed, ncores)) is not None:
        print(f"formation run: warning: {warning}", file=sys.stderr)
    return speed, None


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


def _add_key_flag(p: argparse.ArgumentParser) -> None:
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


def cmd_world(args: argparse.Namespace, command: str = "world", ros2: str | None = None) -> int:
    """The world process; ``formation record --ros2`` runs it with ``ros2`` (its router,
    "" for the scenario's): the recorder of a run on ROS 2 robots."""
    from formation.scenarios.load import load
    from formation.tools.launch.deploy import world_main

    sc = load(args.scenario)
    _caution(sc, command)
    _distributed_only(sc, command)
    _check_speed(args.speed)
    seed = sc.seed if args.seed is None else args.seed
    out = out_dir(command, args.out)
    code = _deploy(world_main, sc, seed, _zenoh_options(args), out, args.speed, args.wait, _team_key(args), ros2)
    if (out / "trace.jsonl").is_file():
        _record(out, args.record, command)
    return code


def cmd_agent(args: argparse.Namespace) -> int:
    from formation.scenarios.load import load
    from formation.tools.launch.deploy import agent_main
    from formation.tools.launch.ids import parse_ids

    sc = load(args.scenario)
    _distributed_only(sc, "agent")
    _check_speed(args.speed)
    if args.ids is not None:
        try:
            ids = parse_ids(args.ids, sc.robots.count, sc.name)
        except ValueError as exc:
            raise UsageError(f"formation agent: {exc}") from None
    else:
        ids = [args.id]
    ros2 = (args.ros2_router or "") if args.ros2 else None
    if args.ros2_router is not None and not args.ros2:
        raise UsageError("formation agent: --ros2-router goes with --ros2")
    return _deploy(agent_main, sc, ids, _zenoh_options(args), args.speed, args.wait, _team_key(args), ros2,
                   args.seed)


def cmd_scenarios(args: argparse.Namespace) -> int:
    from formation.scenarios.shipped import describe, shipped

    if args.bench is not None:
        return _bench_scenario(args.bench, args.seed)
    found = shipped()
    width = max(map(len, found))
    for name, path in found.items():
        print(f"{name:<{width}}  {describe(path)}" + (f"  {path}" if args.paths else ""))
    return 0


def _bench_scenario(spec: str, seed: int) -> int:
    """``formation scenarios --bench N:VARIANT``: the bench's generated scenario, as TOML."""
    from formation.scenarios.load import from_dict
    from formation.scenarios.write import dumps
    from formation.tools.study.bench import VARIANTS, variant_scenario

    n, _, variant = spec.partition(":")
    if not n.isdigit() or int(n) < 2 or variant not in VARIANTS:
        raise UsageError(f"formation scenarios: --bench {spec}: want N:VARIANT with N >= 2 and VARIANT one of "
                         f"{', '.join(VARIANTS)}")
    data = variant_scenario(int(n), variant, seed)
    from_dict(data, f"<bench {spec}>")           # (it loads: the file will)
    print(dumps(data, f"formation scenarios --bench {spec} --seed {seed}: tools/study/bench.py's "
                      f"{variant} variant of tools/study/scale.py's {n}-robot mix (grid -> random -> ring)."),
          end="")
    return 0


def _add_zenoh_flags(p: argparse.ArgumentParser) -> None:
    """The transport flags of zenoh's own tools, shared by every process command."""
    p.add_argument("--mode", choices=["peer", "client", "router"], default="peer", help="zenoh session mode")
    p.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="endpoint to connect to, e.g. tcp/10.0.0.5:7447")
    p.add_argument("--listen", action="append", metavar="ENDPOINT", help="endpoint to listen on, e.g. tcp/0.0.0.0:7447")
    p.add_argument("--config", metavar="FILE.json5", default=None, help="a full zenoh configuration (router, TLS, ACL)")
    p.add_argument("--multicast", action="store_true", help="turn multicast scouting on (off by default)")
    p.add_argument("--lease", type=int, default=None, metavar="MS", help="zenoh transport lease in ms")


def add_ros2_router(p: argparse.ArgumentParser) -> None:
    p.add_argument("--ros2-router", metavar="ENDPOINT", default=None,
                   help="the ROS 2 side's zenoh endpoint (rmw_zenohd); default [ros2] router")


SCENARIO_HELP = "scenario file (TOML), or a shipped scenario's name (formation scenarios)"


def register(sub) -> None:
    r = sub.add_parser("run", help="run a scenario and write summary.json and trace.jsonl")
    r.add_argument("scenario", type=scenario_arg, help=SCENARIO_HELP)
    r.add_argument("--out", required=True, help="folder for summary.json and trace.jsonl")
    r.add_argument("--seed", type=int, default=None, help="overrides the scenario's seed")
    r.add_argument("--transport", choices=["memory", "zenoh", "ros2"], default="memory",
                   help="ros2: the agents drive the ROS 2 robot emulator (formation ros2-sim) through "
                        "their ROS 2 adapter, and the recorder writes the run (docs/ros2.md)")
    r.add_argument("--quiet", action="store_true", help="no table on stdout")
    r.add_argument("--speed", type=_speed_arg, default=1.0, metavar="K|auto",
                   help="zenoh: run the wall clock K times faster; auto: as fast as this machine holds, "
                        "at most real time (default 1)")
    r.add_argument("--wait", type=float, default=60.0, help="zenoh: seconds to wait for every process")
    r.add_argument("--procs", type=int, default=None, metavar="K",
                   help="zenoh: spread the robots over K agent processes (default: one per robot)")
    _add_key_flag(r)
    _add_record_flag(r)
    r.set_defaults(func=cmd_run)
    w = sub.add_parser("world", help="the physics process of a multi-process run (zenoh)")
    w.add_argument("scenario", type=scenario_arg, help=SCENARIO_HELP)
    w.add_argument("--out", required=True)
    w.add_argument("--seed", type=int, default=None)
    w.add_argument("--speed", type=float, default=1.0)
    w.add_argument("--wait", type=float, default=60.0, help="seconds to wait for every robot to come up")
    _add_zenoh_flags(w)
    _add_key_flag(w)
    _add_record_flag(w)
    w.set_defaults(func=cmd_world)
    a = sub.add_parser("agent", help="one robot, or several, of a multi-process run (zenoh)")
    a.add_argument("scenario", type=scenario_arg, help=SCENARIO_HELP)
    which = a.add_mutually_exclusive_group(required=True)
    which.add_argument("--id", type=int, help="robot id, 0..count-1")
    which.add_argument("--ids", metavar="IDS", help="robot ids hosted by this process, e.g. 0-24 or 0,3,5-7 "
                                                    "(each its own actor; one zenoh session)")
    a.add_argument("--speed", type=float, default=1.0)
    a.add_argument("--wait", type=float, default=60.0, help="seconds to wait for the world")
    a.add_argument("--ros2", action="store_true",
                   help="the robots' poses and commands are ROS 2 topics ([ros2] section, docs/ros2.md)")
    add_ros2_router(a)
    a.add_argument("--seed", type=int, default=None,
                   help="with --ros2: the seed of the start poses odometry counts from (default the scenario's)")
    _add_zenoh_flags(a)
    _add_key_flag(a)
    a.set_defaults(func=cmd_agent)
    s = sub.add_parser("scenarios", help="list the shipped scenarios (run one by its name)")
    s.add_argument("--paths", action="store_true", help="also print where each file is")
    s.add_argument("--bench", metavar="N:VARIANT", default=None,
                   help="instead print a bench scenario as TOML (e.g. 100:paper; formation bench's sizes and variants)")
    s.add_argument("--seed", type=int, default=1, help="with --bench: the scenario's seed (default 1)")
    s.set_defaults(func=cmd_scenarios)
