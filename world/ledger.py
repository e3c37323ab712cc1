"""Who holds which role: the robots' reports, and the roles credited as a formation completes.

The world learns what the robots decide only from their reports (``role``, ``done`` and
``undone``).  As formation k completes, ``assignment`` says which robot held
which role (summary.json's ``assignment``, docs/design.md): a robot up holds the role it
last reported; a robot down or silent holds none — its body is no robot — except where
its body stands within the tolerance of a point nobody holds, for that point is filled
(agents/bodies.py: a body there blocks it, and nobody could take it).  Two ways:

* it died done on its point, and its body is still within the tolerance of it
  (``_still_on``: where it said it was done, plus how far it has gone since — a process
  stopped mid-move leaves its body going on for ``command_timeout``);
* it died on its way, or on another formation's point, and its body lies within the
  tolerance of one of formation k's points where the robots stand: the template fitted
  onto the robots holding its other roles (``kabsch``), as an observer sees it — and as
  the contract's verifier judges it.  With fewer than two such robots the formation's
  turn is unknown, and no body is credited so.

A robot up that holds no role is credited the same way where it stands within the
tolerance of a point nobody holds: a robot restarted where it died, on the point the team
counted its old body on, that has not claimed it yet (campaign case 9627: restarted 0.4 s
before the completion, 4.7 cm from the point).

In path following none is credited: the formation moves on, a body does not.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from formation.scenarios.schema import Scenario

Where = Callable[[int], tuple[float, float]]      # robot -> where its body stands
KINDS = frozenset({"role", "done", "undone"})    # the reports a ledger keeps


def kabsch(template: np.ndarray, src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The template moved by the rigid motion (no reflection) taking src (template rows)
    onto dst best in least squares."""
    ps, pd = src.mean(0), dst.mean(0)
    r = np.eye(2)
    if len(src) >= 2:
        u, _, vt = np.linalg.svd((src - ps).T @ (dst - pd))
        d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
        r = vt.T @ np.diag([1.0, d]) @ u.T
    return (template - ps) @ r.T + pd


class Ledger:
    """Formation by formation: the role each robot last reported, who is done, and where
    its body stood when it said so (the module docstring)."""

    def __init__(self, sc: Scenario) -> None:
        self.points = [f.points for f in sc.formations]
        self.tolerance = sc.sequencing.tolerance
        self.path = sc.path is not None
        forms = range(len(sc.formations))
        self.roles: list[dict[int, int | None]] = [{} for _ in forms]
        self.done_robots: list[set[int]] = [set() for _ in forms]     # ever said done
        # done and not undone since (a dead robot: when it died — its body holds that point)
        self._done_now: list[set[int]] = [set() for _ in forms]
        # where each robot's body stood when it said it was done, and how far off its point
        self._done_where: list[dict[int, tuple[float, float, float]]] = [{} for _ in forms]

    def reborn(self, robot: int) -> None:
        """A new incarnation of ``robot``: it holds nothing yet."""
        for k, roles in enumerate(self.roles):
            roles.pop(robot, None)
            self._done_now[k].discard(robot)

    def report(self, robot: int, kind: str, k: int, data: dict[str, Any], alive: bool,
               where: Where) -> None:
        """Robot ``robot`` (up: ``alive``; its body at ``where(robot)``) reported ``kind`` (one
        of KINDS) on formation ``k`` (a valid index).  A dead robot's last role and done stay as they
        were: see ``assignment``."""
        if kind == "done":
            self.done_robots[k].add(robot)
        if not alive:
            return
        if kind == "role":
            role = data.get("role")
            self.roles[k][robot] = role if isinstance(role, int) and role >= 0 else None
        elif kind == "done":
            self._done_now[k].add(robot)
            d = data.get("d")
            off = float(d) if isinstance(d, int | float) and math.isfinite(d) else 0.0
            self._done_where[k][robot] = (*where(robot), off)
        elif kind == "undone":
            self._done_now[k].discard(robot)

    def assignment(self, k: int, up: list[bool], where: Where) -> list[int | None]:
        """Robot -> role held as formation k completes (the module docstring): ``up[i]``,
        robot i is up and not silent; ``where(i)``, where its body stands now."""
        roles, n = self.roles[k], len(up)
        out = [roles.get(i) if up[i] else None for i in range(n)]
        if self.path:
            return out
        held = {r for r in out if r is not None}
        for i in sorted(self._done_now[k]):
            role = roles.get(i)
            if not up[i] and role is not None and role not in held and self._still_on(k, i, where(i)):
                out[i] = role
                held.add(role)
        bodies = [i for i in range(n) if out[i] is None]        # (down or silent, or up without a role)
        points = self.points[k]
        if bodies and points is not None and 2 <= len(held) < len(points):
            targets = self._stood(k, out, where)
            near = sorted((math.dist(where(i), q), i, r) for i in bodies
                          for r, q in enumerate(targets) if r not in held)
            for d, i, r in near:
                if d <= self.tolerance and out[i] is None and r not in held:
                    out[i] = r
                    held.add(r)
        return out

    def _stood(self, k: int, out: list[int | None], where: Where) -> list[tuple[float, float]]:
        """Formation k's points where its robots stand: the template fitted onto the robots
        holding its roles (``out``, two at least), as an observer sees it."""
        pairs = [(i, r) for i, r in enumerate(out) if r is not None]
        tpl = np.asarray(self.points[k], float)
        fitted = kabsch(tpl, tpl[[r for _, r in pairs]], np.asarray([where(i) for i, _ in pairs], float))
        return [(float(x), float(y)) for x, y in fitted]

    def _still_on(self, k: int, i: int, at: tuple[float, float]) -> bool:
        """Does robot i's body, at ``at``, still stand within the tolerance of the point it
        said it was done on (formation k)?  Off it by what it said then, plus how far it
        has gone since."""
        x0, y0, off = self._done_where[k].get(i, (math.nan, math.nan, 0.0))
        return math.hypot(at[0] - x0, at[1] - y0) + off <= self.tolerance
