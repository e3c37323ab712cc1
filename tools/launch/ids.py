"""Which robots a process hosts: ``--ids`` read and written (``0-24``, ``0,3,5-7``), and the
team spread over the agent processes of ``formation run --transport zenoh --procs K``."""

from __future__ import annotations

import re

import numpy as np

from formation.scenarios.load import starts
from formation.scenarios.schema import Scenario

_PART = re.compile(r"\s*(\d+)\s*(?:-\s*(\d+)\s*)?")


def parse_ids(text: str, n: int, name: str = "the scenario") -> list[int]:
    """The robot ids ``text`` names, in increasing order; ValueError (one line) for an
    empty list, anything but ids and ranges, a range that runs backwards, an id given
    twice or one outside 0..n-1."""
    if not text.strip():
        raise ValueError("--ids is empty: give robot ids and ranges, e.g. 0-24 or 0,3,5-7")
    ids: list[int] = []
    for part in text.split(","):
        mt = _PART.fullmatch(part)
        if mt is None:
            raise ValueError(f"--ids {text!r}: {part.strip()!r} is not an id or a range (e.g. 0-24 or 0,3,5-7)")
        lo = int(mt.group(1))
        hi = int(mt.group(2)) if mt.group(2) is not None else lo
        if hi < lo:
            raise ValueError(f"--ids {text!r}: the range {lo}-{hi} runs backwards")
        if hi >= n:
            raise ValueError(f"--ids {text!r}: robot {hi} is not a robot of {name} (0..{n - 1})")
        ids.extend(range(lo, hi + 1))
    seen: set[int] = set()
    for i in ids:
        if i in seen:
            raise ValueError(f"--ids {text!r}: robot {i} is given twice")
        seen.add(i)
    return sorted(ids)


def ids_text(ids: list[int]) -> str:
    """``parse_ids``' inverse: ``[0, 1, 2, 5]`` -> ``"0-2,5"``."""
    parts: list[str] = []
    run: list[int] = []
    for i in sorted(ids):
        if run and i == run[-1] + 1:
            run.append(i)
            continue
        if run:
            parts.append(str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}")
        run = [i]
    if run:
        parts.append(str(run[0]) if len(run) == 1 else f"{run[0]}-{run[-1]}")
    return ",".join(parts)


def spread(xy: np.ndarray, procs: int, alone: set[int] = frozenset()) -> list[list[int]]:
    """The robots (start positions ``xy``, N x 2) in ``procs`` groups, one per process.

    A robot in ``alone`` (one that a scenario's fault crashes, restarts or stalls: that
    kills, starts or stops its process) gets a process of its own.  The others are cut, in the order of
    where they start along the longer side of the team's spread, into groups of sizes
    differing by at most one: a process's robots start near each other, so its radio
    subscriptions (their neighbours' keys, transport/hosted.py) overlap.  Deterministic."""
    n = len(xy)
    rest = [i for i in range(n) if i not in alone]
    k = procs - len(alone)
    if not 1 <= procs <= n or (rest and k < 1):
        raise ValueError(f"--procs {procs}: expected 1..{n}"
                         + (f" and at least {len(alone) + 1}: robots {ids_text(sorted(alone))} crash, restart or stall "
                            "in the scenario and need a process each" if alone else ""))
    groups = [[i] for i in sorted(alone)]
    if rest:
        pts = np.asarray(xy, dtype=float)[rest]
        axis = int(np.argmax(np.ptp(pts, axis=0))) if len(pts) > 1 else 0
        order = [rest[j] for j in np.lexsort((np.asarray(rest), pts[:, 1 - axis], pts[:, axis]))]
        k = min(k, len(order))
        for g in range(k):
            groups.append(sorted(order[g * len(order) // k:(g + 1) * len(order) // k]))
    return groups


def process_groups(sc: Scenario, seed: int | None, procs: int | None) -> list[list[int]]:
    """The robots of each agent process of a launch: ``spread`` over ``procs`` processes
    (None: one process per robot), by where the run's seed starts them."""
    n = sc.robots.count
    if procs is None:
        return [[i] for i in range(n)]
    faulty = {f.robot for f in sc.faults if f.kind in ("crash", "restart", "stall") and f.robot is not None}
    return spread(starts(sc, sc.seed if seed is None else seed)[:, :2], procs, faulty)
