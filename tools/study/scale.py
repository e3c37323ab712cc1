"""Generated scale scenarios for the benchmark (tools/study/bench.py): N robots spawned at a
density that keeps the radio graph connected, and formations generated at that size —
grid and concentric rings with M = N, seeded random point sets with M < N.  ``to_toml``
writes one as a scenario file (scenarios/stress/channel100.toml is ``channel_file()``).
"""

from __future__ import annotations

import json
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




def channel_scenario(n: int = 100, capacity: float = 1e6, loss: float = 0.1, queue: int = 32,
                     seed: int = 1) -> dict[str, Any]:
    """The bench's ``mix`` scenario of ``n`` robots (the paper's placement) on a radio
    channel of ``capacity`` bit/s shared within radio range, at ``loss`` per frame of
    1500 bytes, with a queue of ``queue`` messages per robot: scenarios/stress/channel100.toml."""
    data = scale_scenario(n, seed, "mix")
    data["name"] = f"channel{n}"
    data["network"].update(loss=loss, frame_bytes=1500, capacity=capacity, queue=queue)
    return data


CHANNEL_FILE_NOTE = """\
The bench's mix on a {mbit:g} Mbit/s radio channel shared within radio range, at {pct:g} % frame loss.
{n} robots, grid -> random points -> rings, the paper's placement, 20 +- 5 ms delay.
Made by tools/study/scale.py, not by hand:
  python -c "from formation.tools.study.scale import channel_file; print(channel_file(), end='')"
Too slow for the default stress matrix: formation stress runs it when named (docs/stress.md)."""


def channel_file(n: int = 100, capacity: float = 1e6, loss: float = 0.1) -> str:
    """``channel_scenario`` as the TOML file scenarios/stress/channel100.toml (with the
    defaults), its opening comment saying how it was made."""
    note = CHANNEL_FILE_NOTE.format(n=n, mbit=capacity / 1e6, pct=100 * loss)
    return to_toml(channel_scenario(n, capacity, loss), note)


# ---------------------------------------------------------------------- as a file
def to_toml(data: dict[str, Any], comment: str = "") -> str:
    """A scenario dict (as ``scale_scenario`` makes) as a TOML scenario file: top-level keys,
    then its tables, then its arrays of tables (``[[formations]]``), each ``comment`` line
    as a ``#`` line at the top.  Floats by their shortest repr, so the file loads back to
    the same numbers."""

    def value(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v)
        if isinstance(v, float):
            if not math.isfinite(v):
                raise ValueError(f"to_toml: {v} has no TOML spelling in a scenario")
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)           # a TOML basic string: JSON's escapes are TOML's
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"to_toml: cannot write {type(v).__name__}")

    def pairs(d: dict[str, Any]) -> list[str]:
        out = []
        for k, v in d.items():
            if isinstance(v, list) and len(v) > 8 and all(isinstance(x, list) for x in v):
                rows = [", ".join(value(x) for x in v[i:i + 4]) for i in range(0, len(v), 4)]
                out.append(f"{k} = [\n" + ",\n".join(f"  {r}" for r in rows) + ",\n]")
            else:
                out.append(f"{k} = {value(v)}")
        return out

    lines = [f"# {c}".rstrip() for c in comment.splitlines()]
    plain = {k: v for k, v in data.items() if not isinstance(v, dict) and not _tables(v)}
    lines += pairs(plain)
    for k, v in data.items():
        if isinstance(v, dict):
            lines += ["", f"[{k}]", *pairs(v)]
    for k, v in data.items():
        if _tables(v):
            for t in v:
                lines += ["", f"[[{k}]]", *pairs(t)]
    return "\n".join(lines) + "\n"


def _tables(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, dict) for x in v)
