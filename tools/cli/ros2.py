"""``formation record --ros2 | ros2-sim | estop``: the processes of a run on ROS 2 robots
(docs/ros2.md); ``formation agent --ros2`` is with the other agents (tools/cli/runs.py)."""

from __future__ import annotations

import argparse
from pathlib import Path

from formation.tools.cli.main import UsageError, scenario_arg
from formation.tools.cli.runs import (
    SCENARIO_HELP,
    _add_key_flag,
    _add_record_flag,
    _add_zenoh_flags,
    _check_speed,
    _deploy,
    _team_key,
    _zenoh_options,
    add_ros2_router,
    cmd_world,
)


def cmd_record(args: argparse.Namespace) -> int:
    if not args.ros2:
        raise UsageError("formation record: say where the poses come from: --ros2 (the robots' pose topics); "
                         "a simulated run's world is `formation world`")
    return cmd_world(args, "record", args.ros2_router or "")


def cmd_ros2_sim(args: argparse.Namespace) -> int:
    from formation.scenarios.load import load
    from formation.tools.launch.ros2sim import emulate_main

    sc = load(args.scenario)
    _check_speed(args.speed)
    if args.duration is not None and not args.duration > 0:
        raise UsageError("formation ros2-sim: --duration must be > 0")
    if not args.listen and not args.connect:
        from formation.tools.launch.ros2 import config

        args.connect = [config(sc).router]
    seed = sc.seed if args.seed is None else args.seed
    log = Path(args.log) if args.log is not None else None
    return _deploy(emulate_main, sc, seed, args.listen or [], args.connect or [], args.speed, log, args.duration)


def cmd_estop(args: argparse.Namespace) -> int:
    from formation.scenarios.load import load
    from formation.tools.launch.ros2 import estop_main

    sc = load(args.scenario)
    return _deploy(estop_main, sc, _zenoh_options(args), args.ros2_router, _team_key(args))


def register(sub) -> None:
    r = sub.add_parser("record", help="the recorder of a run on ROS 2 robots: trace.jsonl and summary.json "
                                      "from their pose topics (stands in for `formation world`)")
    r.add_argument("scenario", type=scenario_arg, help=SCENARIO_HELP)
    r.add_argument("--ros2", action="store_true", help="poses from the robots' ROS 2 topics ([ros2] section)")
    r.add_argument("--out", required=True)
    r.add_argument("--seed", type=int, default=None, help="the seed of the start poses odometry counts from")
    r.add_argument("--speed", type=float, default=1.0, help="1 on real robots; K with the emulator at K")
    r.add_argument("--wait", type=float, default=60.0, help="seconds to wait for every robot and its pose")
    add_ros2_router(r)
    _add_zenoh_flags(r)
    _add_key_flag(r)
    _add_record_flag(r)
    r.set_defaults(func=cmd_record)
    s = sub.add_parser("ros2-sim", help="emulated ROS 2 robots: poses on their topics, obeying cmd_vel")
    s.add_argument("scenario", type=scenario_arg, help=SCENARIO_HELP)
    s.add_argument("--seed", type=int, default=None, help="the seed of the start poses (default the scenario's)")
    s.add_argument("--speed", type=float, default=1.0, help="run the clock K times faster (the agents' --speed)")
    s.add_argument("--listen", action="append", metavar="ENDPOINT", help="listen here, as the robots' router")
    s.add_argument("--connect", action="append", metavar="ENDPOINT",
                   help="connect to the robots' router (default [ros2] router)")
    s.add_argument("--duration", type=float, default=None, help="seconds to run (default until Ctrl-C)")
    s.add_argument("--log", metavar="FILE", default=None, help="write what the robots got, as JSON, at exit")
    s.set_defaults(func=cmd_ros2_sim)
    e = sub.add_parser("estop", help="stop every robot of the team now (our control key and every cmd_vel)")
    e.add_argument("scenario", type=scenario_arg, help=SCENARIO_HELP)
    add_ros2_router(e)
    _add_zenoh_flags(e)
    _add_key_flag(e)
    e.set_defaults(func=cmd_estop)
