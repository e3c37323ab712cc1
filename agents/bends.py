"""The team's speed along the path: v_d, or less in bends where a place on the outside
would need more than v_max (docs/path-following.md, Limits).  The same table for every
robot of a team, so robots apart (a partition, a robot left behind: agents/ghosts.py)
can tell where the others are."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable

from formation.agents.config import PathConfig

BEND_MARGIN = 0.9       # the team slows so that no place needs more than this share of v_max
BEND_LOOK = 2.0         # s: ... looking this far ahead at v_d (the virtual vehicle's lag is 1 / k6)
BEND_STEP = 0.05        # m of formation centre between the entries of the speed table

Tables = list[tuple[float, list[float]] | None]


@functools.lru_cache(maxsize=8)     # (a process runs one team; tests and benches run many)
def speed_tables(cfg: PathConfig) -> Tables:
    """Per formation, the team's speed along the path at each formation centre s^ (from
    s0, every BEND_STEP m), as (s0, speeds): v_d, or less where a place on the outside of
    a bend — reference speed (1 - kappa l) v — would need more than BEND_MARGIN v_max,
    looking BEND_LOOK s ahead.  None: v_d everywhere (every place keeps within v_max).
    The same for every robot of a team: computed once per configuration."""
    path, cap = cfg.path, BEND_MARGIN * cfg.v_max
    out: Tables = []
    for _, offs in cfg.formations:
        lo = -1.0 - max(abs(a) for a, _ in offs)
        k = int((path.length + 1.0 - lo) / BEND_STEP) + 1
        lim = []
        for i in range(k):
            g = max(1.0 - path.frame(lo + i * BEND_STEP + a).kappa * la for a, la in offs)
            lim.append(cfg.speed if g * cfg.speed <= cap else cap / g)
        if min(lim) >= cfg.speed:
            out.append(None)
            continue
        ahead = max(1, math.ceil(cfg.speed * BEND_LOOK / BEND_STEP))
        out.append((lo, [min(lim[i:i + ahead + 1]) for i in range(k)]))
    return out


def speed(tables: Tables, formations: Iterable[int], v_d: float, s_hat: float) -> float:
    """v_d with the formation centre at ``s_hat``, for the formations in force (two during
    a switch: the slower)."""
    v = v_d
    for k in formations:
        if (entry := tables[k]) is not None:
            lo, table = entry
            v = min(v, table[min(max(int((s_hat - lo) / BEND_STEP), 0), len(table) - 1)])
    return v
