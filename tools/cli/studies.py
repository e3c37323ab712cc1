"""``formation stress | campaign | bench | bench-floor | latency | sequencing-study``: many runs, measured."""

from __future__ import annotations

import argparse

from formation.tools.cli.main import UsageError, out_dir, positive_jobs, scenario_arg
from formation.tools.study.cluster import ClusterError

SCHEDULER_HELP = ("run every case as a task on this Dask cluster's workers, the files back under --out "
                  "(docs/cluster.md; pip install 'formation[cluster]')")


def cmd_stress(args: argparse.Namespace) -> int:
    from formation.tools.study.stress import parse_seeds, stress, table

    jobs = positive_jobs("stress", args.jobs)
    out = out_dir("stress", args.out)
    try:
        seeds = parse_seeds(args.seeds)
        report = stress([str(s) for s in args.scenarios], seeds, out, jobs=jobs, scheduler=args.scheduler)
    except (ValueError, ClusterError) as exc:
        raise UsageError(f"formation stress: {exc}") from None
    print(table(report["scenarios"]))
    print(f"{len(report['runs'])} runs ({len(seeds)} seeds, each also fault-free) in {report['wall_time']} s "
          f"on {report['jobs']} workers; results in {out / 'results.json'}")
    return 0 if all(r["errors"] == 0 for r in report["scenarios"]) else 1


def cmd_campaign(args: argparse.Namespace) -> int:
    from formation.tools.study.campaign import campaign, parse_cases

    jobs = positive_jobs("campaign", args.jobs)
    out = out_dir("campaign", args.out)
    try:
        cases = parse_cases(args.cases)
    except ValueError as exc:
        raise UsageError(f"formation campaign: {exc}") from None
    try:
        report = campaign(cases, out, faults=args.faults, jobs=jobs, path=args.path, scheduler=args.scheduler)
    except ClusterError as exc:
        raise UsageError(f"formation campaign: {exc}") from None
    failed = report["failed"]
    print(f"{report['passed']}/{len(cases)} cases passed in {report['wall_time']} s on {report['jobs']} workers"
          + (f"; failed: {', '.join(map(str, failed))}" if failed else "")
          + (f"; first formation complete at {report['first_completed_at_mean']} s, "
             f"{report['travel_to_first_mean']} m of travel, means" if args.path else "")
          + f"; results in {out / 'results.json'}")
    return 0 if not failed else 1


def cmd_bench(args: argparse.Namespace) -> int:
    from formation.tools.study import bench

    try:
        sizes = bench.parse_sizes(args.sizes) if args.sizes else list(bench.QUICK_SIZES if args.quick
                                                                      else bench.SIZES)
        variants = bench.parse_variants(args.variants) if args.variants else list(bench.VARIANTS)
        if args.paper_repeats is not None and args.paper_repeats < 0:
            raise ValueError("--paper-repeats must be at least 0")
    except ValueError as exc:
        raise UsageError(f"formation bench: {exc}") from None
    jobs = positive_jobs("bench", args.jobs)
    out = out_dir("bench", args.out)
    repeats = args.paper_repeats if args.paper_repeats is not None else (1 if args.quick else 3)
    print(f"formation bench: sizes {','.join(map(str, sizes))}, variants {','.join(variants)}, "
          + (f"on the cluster at {args.scheduler}" if args.scheduler else f"{jobs} side by side"), flush=True)
    every = bool(args.sizes) or args.quick        # the default command leaves the slow variants out at N = 250
    try:
        report = bench.bench(out, sizes, variants, seed=args.seed, jobs=jobs,
                             paper_repeats=repeats, duration=args.duration,
                             log=lambda line: print(line, flush=True), every=every, scheduler=args.scheduler)
    except ClusterError as exc:
        raise UsageError(f"formation bench: {exc}") from None
    print(bench.report_text(report))
    print(f"results in {out / 'results.json'}, plots in {out / 'bench.png'}")
    return 0 if all(r.get("completed") for r in report["rows"]) else 1


def _study(module: str):
    """A study whose body lives in its own module (``run(args)``), imported when it runs."""
    def cmd(args: argparse.Namespace) -> int:
        import importlib

        try:
            return int(importlib.import_module(module).run(args))
        except ValueError as exc:
            raise UsageError(f"formation {args.cmd}: {exc}") from None
    return cmd


def register(sub) -> None:
    st = sub.add_parser("stress", help="run scenarios x seeds (and their fault-free twins), tabulate")
    st.add_argument("scenarios", nargs="+", type=scenario_arg,
                    help="scenario files or folders of them (a folder: its scenarios of up to 30 robots), "
                         "or shipped names (e.g. stress)")
    st.add_argument("--seeds", default="1-20", help="e.g. 1-20 or 1,4,9 (default 1-20)")
    st.add_argument("--out", required=True, help="folder for every run, results.json and stress.png")
    st.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core, at most 2)")
    st.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None, help=SCHEDULER_HELP)
    st.set_defaults(func=cmd_stress)
    ca = sub.add_parser("campaign", help="random scenarios nobody tuned for: run, check, list the failures")
    ca.add_argument("--cases", default="1-100", help="case numbers, e.g. 1-100 or 5,17 (each seeds one scenario)")
    ca.add_argument("--faults", action="store_true", help="4-30 robots, with crashes, restarts and partitions")
    ca.add_argument("--path", action="store_true", help="coordinated path following (Section V) instead")
    ca.add_argument("--out", required=True, help="folder for every run and results.json")
    ca.add_argument("--jobs", type=int, default=None, help="worker processes (default: up to 2)")
    ca.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None, help=SCHEDULER_HELP)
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
    b.add_argument("--scheduler", metavar="tcp://HOST:8786", default=None, help=SCHEDULER_HELP)
    b.set_defaults(func=cmd_bench)
    fl = sub.add_parser("bench-floor", help="the speed floor: the same run with robots that think nothing")
    fl.add_argument("scenario", nargs="?", default="paper_switching",
                    help="a scenario file or shipped name, or N:VARIANT (a bench scenario); default paper_switching")
    fl.add_argument("--repeats", type=int, default=3, help="timed runs of each (median; default 3)")
    fl.set_defaults(func=_study("formation.tools.study.bench_floor"))
    la = sub.add_parser("latency", help="one radio message through our Zenoh bus against raw zenoh, on loopback")
    la.add_argument("--count", type=int, default=2000, help="recorded pings per path (default 2000)")
    la.add_argument("--warmup", type=int, default=200, help="unrecorded pings per path first (default 200)")
    la.add_argument("--block", type=int, default=100, help="pings per block; blocks alternate ours/raw")
    la.add_argument("--timeout", type=float, default=1.0, help="s to wait for one reply before counting it lost")
    la.add_argument("--wall", type=float, default=60.0, help="s: stop measuring after this long (default 60)")
    la.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    la.add_argument("--echo", type=int, metavar="PORT", help=argparse.SUPPRESS)  # the echoing child
    la.set_defaults(func=_study("formation.tools.study.bench_latency"))
    sq = sub.add_parser("sequencing-study", help="how often eq. 11 alone would switch early (Monte Carlo)")
    sq.add_argument("--trials", type=int, default=500)
    sq.add_argument("--n", type=int, default=6, help="robots")
    sq.add_argument("--range", dest="radio_range", type=float, default=1.2, help="radio range, m")
    sq.add_argument("--side", type=float, default=2.0, help="side of the square, m")
    sq.add_argument("--rate", type=float, default=25.0, help="Hz")
    sq.add_argument("--kz", type=float, default=0.5, help="eq. 11 forgetting gain k_z")
    sq.add_argument("--threshold", type=float, default=0.1)
    sq.add_argument("--done-window", type=float, nargs=2, default=(5.0, 30.0), metavar=("LO", "HI"))
    sq.add_argument("--loss", type=float, nargs="+", default=[0.0], help="one run per value")
    sq.add_argument("--seed", type=int, default=0)
    sq.add_argument("--margin", type=float, default=20.0, help="s simulated after the last done time")
    g = sq.add_mutually_exclusive_group()
    g.add_argument("--euler", action="store_true", help="plain forward Euler, one step per tick")
    g.add_argument("--both", action="store_true", help="run the sub-stepped estimator and --euler")
    sq.add_argument("--json", metavar="FILE", help="write the results (with per-trial records) here")
    sq.set_defaults(func=_study("formation.tools.study.sequencing_study"))
