"""Scale benchmark of the in-memory run: how wall time grows with the team size.

    python -m tools.bench [--sizes 6,25,100,250] [--shape grid|ring|random|mix] [--seed 1]
                          [--duration S] [--spacing M] [--in-process] [--json] [--profile FILE]

Each size runs once, in a fresh process of its own (so that its peak memory is its own),
on a generated scenario (``scale_scenario``): N robots spawned at a density that keeps
the radio graph connected, formations generated at that size.  Printed per size: wall
time, sim time, their ratio (times real time), whether every formation completed, peak
resident memory, robot-to-robot messages delivered per robot per sim second; and at the
end the exponent of wall time against N (least squares on log-log), and of wall time
per sim second (the cost of running the team, whatever time it takes to finish).
Timings are figures to read, never something a test asserts.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import subprocess
import sys
import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

SHAPES = ("grid", "ring", "random", "mix")
SPACING = 0.6               # m between neighbouring formation points.  At 0.4-0.45 m a
                            # big grid locks out a few late robots: they find no way in
                            # between the others (potential fields, agents/control.py)
DENSITY_SIDE = 0.45         # m: the spawn area is (this times sqrt(N)) squared ...
ASPECT = 2.0                # ... twice as wide as high (see grid_points)


# ---------------------------------------------------------------------- scenarios
def grid_points(m: int, spacing: float = SPACING) -> list[list[float]]:
    """M points on a grid about twice as wide as high, row by row (the last row may be
    short).  Not square: the next formation's placement takes its axis from the robots'
    spread (eqs. 7-8), and an isotropic spread has none — the power iteration would run
    to its limit of rounds."""
    cols = math.ceil(math.sqrt(ASPECT * m))
    return [[(k % cols) * spacing, (k // cols) * spacing] for k in range(m)]


def ring_points(m: int, spacing: float = SPACING) -> list[list[float]]:
    """M points on concentric rings ``spacing`` apart, about ``spacing`` apart along each
    ring, innermost first; the outermost ring takes what is left, spread evenly.  Up to
    six points this is one ring.  (A single ring of 100 robots would be 13 m across, a
    chain of radio hops: concentric rings keep the density of the other shapes.)"""
    pts: list[list[float]] = []
    ring = 1
    while len(pts) < m:
        r = ring * spacing
        cap = max(1, int(2 * math.pi * r / spacing))
        k = min(cap, m - len(pts))
        off = 0.5 * ring           # rotate each ring a little: no radial spokes
        pts.extend([r * math.cos(2 * math.pi * j / k + off), r * math.sin(2 * math.pi * j / k + off)]
                   for j in range(k))
        ring += 1
    return pts


def random_points(m: int, rng: np.random.Generator, spacing: float = SPACING) -> list[list[float]]:
    """M seeded random points, no two closer than 0.9 ``spacing`` (the other shapes have
    ``spacing``), in a 2:1 rectangle that holds them at about the grid's density."""
    min_d = 0.9 * spacing
    side = spacing * math.sqrt(m) * 1.15
    for _ in range(100):
        w, h = side * math.sqrt(ASPECT), side / math.sqrt(ASPECT)      # 2:1, as the grid
        pts: list[np.ndarray] = []
        for _ in range(500 * m):
            p = rng.uniform((0.0, 0.0), (w, h))
            if all(math.hypot(*(p - q)) >= min_d for q in pts):
                pts.append(p)
                if len(pts) == m:
                    return [[float(x), float(y)] for x, y in pts]
        side *= 1.1
    raise ValueError(f"cannot place {m} random points")      # not reached for sane sizes


def formations(n: int, shape: str, rng: np.random.Generator, spacing: float = SPACING) -> list[dict[str, Any]]:
    """The formations of a scale scenario: grid and ring with M = N, random with M < N
    (about 0.8 N: the surplus robots stand aside); ``mix`` switches grid -> random -> ring."""
    m_random = max(2, min(n - 1, round(0.8 * n))) if n > 2 else n
    make = {"grid": lambda: grid_points(n, spacing), "ring": lambda: ring_points(n, spacing),
            "random": lambda: random_points(m_random, rng, spacing)}
    order = ["grid", "random", "ring"] if shape == "mix" else [shape]
    return [{"name": s, "points": make[s]()} for s in order]


def default_duration(n: int, shape: str) -> float:
    """Sim seconds allowed: generous for the size (agreement, travel and gossip grow with
    sqrt(N)), and bounded, so that a run that cannot finish still ends."""
    per = 60.0 + 20.0 * math.sqrt(n)
    return round(per * (3 if shape == "mix" else 1), 1)


def scale_scenario(n: int, seed: int = 1, shape: str = "grid", duration: float | None = None,
                   spacing: float = SPACING) -> dict[str, Any]:
    """A scenario dict (``scenarios.load.from_dict``) with ``n`` robots.

    They spawn in a rectangle of the area of a square of side 0.45 sqrt(N) m, twice as
    wide as high (about 5 robots per m²: with a 1.2 m radio range each has some twenty
    neighbours, so ``scenarios.load.starts`` finds a connected placement with two
    diameters between robots at once).  The network is the paper scenario's (20 ms
    delay, 5 ms jitter) and so is sensing."""
    if shape not in SHAPES:
        raise ValueError(f"shape: expected one of {', '.join(SHAPES)}, got {shape!r}")
    if n < 2:
        raise ValueError(f"n: expected at least 2 robots, got {n}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, n, 0xBE7C]))
    side = DENSITY_SIDE * math.sqrt(n)
    hw, hh = 0.5 * side * math.sqrt(ASPECT), 0.5 * side / math.sqrt(ASPECT)
    return {
        "name": f"scale-{shape}-{n}",
        "seed": seed,
        "duration": float(duration if duration is not None else default_duration(n, shape)),
        "robots": {"count": n, "diameter": 0.12, "v_max": 0.2, "spawn": [[-hw, hw], [-hh, hh]]},
        "radio": {"range": 1.2},
        "network": {"delay": 0.02, "jitter": 0.005},
        "sensing": {"rate": 25.0, "position_noise": 0.003, "heading_noise": 0.01},
        "formations": formations(n, shape, rng, spacing),
    }


# ---------------------------------------------------------------------- running
@dataclass
class Result:
    n: int
    shape: str
    seed: int
    wall: float            # s
    sim: float             # s
    ratio: float           # sim / wall: times real time
    completed: bool
    formations_done: int
    formations: int
    peak_mb: float         # peak resident memory of the process that ran it, MB
    msgs_per_robot_s: float    # r2r messages delivered (what a robot hears) per robot per sim s
    collisions: int


def _peak_mb() -> float:
    kb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss      # kB on Linux
    return kb / 1024.0


def run_one(n: int, seed: int = 1, shape: str = "grid", duration: float | None = None,
            profile: str | None = None, spacing: float = SPACING) -> Result:
    """Run one scale scenario in this process (no files written) and measure it.

    ``profile``: write cProfile statistics of the run to this file."""
    from scenarios.load import from_dict
    from tools.run import run

    sc = from_dict(scale_scenario(n, seed, shape, duration, spacing), f"<scale {shape} {n}>")
    t0 = time.perf_counter()
    if profile:
        import cProfile

        prof = cProfile.Profile()
        s = prof.runcall(run, sc, seed=seed, out=None)
        prof.dump_stats(profile)
    else:
        s = run(sc, seed=seed, out=None)
    wall = time.perf_counter() - t0
    sim = float(s["sim_time"])
    done = sum(f["completed_at"] is not None for f in s["formations"])
    return Result(n=n, shape=shape, seed=seed, wall=round(wall, 3), sim=sim,
                  ratio=round(sim / wall, 2) if wall > 0 else math.inf, completed=bool(s["completed"]),
                  formations_done=done, formations=len(s["formations"]), peak_mb=round(_peak_mb(), 1),
                  msgs_per_robot_s=round(s["messages"]["delivered"] / (n * sim), 1) if sim > 0 else 0.0,
                  collisions=int(s["collisions"]))


def run_isolated(n: int, seed: int, shape: str, duration: float | None, spacing: float = SPACING,
                 timeout: float | None = None) -> Result:
    """``run_one`` in a fresh interpreter: its peak memory is the run's alone."""
    cmd = [sys.executable, "-m", "tools.bench", "--one", str(n), "--seed", str(seed), "--shape", shape,
           "--spacing", str(spacing)]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    if res.returncode != 0:
        raise RuntimeError(f"bench run N={n} failed:\n{res.stderr.strip()}")
    return Result(**json.loads(res.stdout.strip().splitlines()[-1]))


def fit_exponent(ns: list[int], walls: list[float]) -> float | None:
    """The slope of log(wall) against log(N), least squares (None with < 2 sizes)."""
    pts = [(math.log(n), math.log(w)) for n, w in zip(ns, walls) if n > 0 and w > 0]
    if len({x for x, _ in pts}) < 2:
        return None
    slope, _ = np.polyfit([x for x, _ in pts], [y for _, y in pts], 1)
    return float(slope)


def table(rows: list[Result]) -> str:
    head = f"{'N':>5} {'wall s':>8} {'sim s':>8} {'x real':>8} {'done':>6} {'peak MB':>8} {'msg/robot/s':>12}"
    lines = [head]
    for r in rows:
        lines.append(f"{r.n:>5} {r.wall:>8.2f} {r.sim:>8.1f} {r.ratio:>8.1f} "
                     f"{f'{r.formations_done}/{r.formations}':>6} {r.peak_mb:>8.1f} {r.msgs_per_robot_s:>12.1f}")
    return "\n".join(lines)


def parse_sizes(text: str) -> list[int]:
    try:
        sizes = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"--sizes: expected e.g. 6,25,100, got {text!r}") from None
    if not sizes or any(s < 2 for s in sizes):
        raise ValueError(f"--sizes: expected sizes of at least 2, got {text!r}")
    return sizes


def bench(sizes: list[int], seed: int = 1, shape: str = "grid", duration: float | None = None,
          isolated: bool = True, spacing: float = SPACING) -> dict[str, Any]:
    rows = [run_isolated(n, seed, shape, duration, spacing) if isolated
            else run_one(n, seed, shape, duration, spacing=spacing) for n in sizes]
    ran = [r for r in rows if r.sim > 0]
    return {"rows": rows, "exponent": fit_exponent([r.n for r in rows], [r.wall for r in rows]),
            "exponent_per_sim_s": fit_exponent([r.n for r in ran], [r.wall / r.sim for r in ran])}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.bench", description=__doc__.split("\n\n")[0])
    p.add_argument("--sizes", default="6,25,100,250", help="team sizes, e.g. 6,25,100,250")
    p.add_argument("--shape", choices=SHAPES, default="grid", help="formations (mix: grid -> random -> ring)")
    p.add_argument("--spacing", type=float, default=SPACING, help=f"m between formation points ({SPACING})")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--duration", type=float, default=None, help="sim seconds allowed (default grows with N)")
    p.add_argument("--in-process", action="store_true", help="run every size in this process (peak memory is "
                                                              "then the largest so far)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")
    p.add_argument("--one", type=int, default=None, help=argparse.SUPPRESS)       # a child of run_isolated
    p.add_argument("--profile", default=None, metavar="FILE", help="with one size: cProfile statistics to FILE")
    args = p.parse_args(argv)
    if args.one is not None:
        print(json.dumps(asdict(run_one(args.one, args.seed, args.shape, args.duration, spacing=args.spacing))))
        return 0
    try:
        sizes = parse_sizes(args.sizes)
    except ValueError as exc:
        print(str(exc), file=sys.stderr)
        return 2
    if args.profile:
        if len(sizes) != 1:
            print("--profile: give one size", file=sys.stderr)
            return 2
        r = run_one(sizes[0], args.seed, args.shape, args.duration, profile=args.profile, spacing=args.spacing)
        print(table([r]))
        return 0
    report = bench(sizes, args.seed, args.shape, args.duration, isolated=not args.in_process, spacing=args.spacing)
    rows = report["rows"]
    if args.json:
        print(json.dumps({**report, "rows": [asdict(r) for r in rows]}))
        return 0
    print(table(rows))
    exp, per = report["exponent"], report["exponent_per_sim_s"]
    if exp is None or per is None:
        print("exponents: need two sizes or more")
    else:
        print(f"wall time ~ N^{exp:.2f}; wall time per sim second ~ N^{per:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
