"""Generated scale scenarios for the benchmark (tools/study/bench.py): N robots spawned at a
density that keeps the radio graph connected, and formations generated at that size —
grid and concentric rings with M = N, seeded random point sets with M < N.
"""

from __future__ import annotations

import math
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


