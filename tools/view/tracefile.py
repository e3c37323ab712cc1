"""A run's trace.jsonl as the tools that show a run read it (docs/design.md, "Running").

``read_trace`` makes one pass: the header, the frames as arrays, every event.  ``Timeline``
answers what the trace says held at a time t: the formation in force (until the first
robot switched away from it), each robot's role in it, the target points (the formation's
points moved by the robots' agreed placement, agents/placement.py), which robots were up,
the partition in force and the radio links.  tools/view/plot.py, tools/view/animate.py and
tools/view/export.py all draw from here.
"""

from __future__ import annotations

import bisect
import math
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import numpy as np

from formation.agents.placement import place
from formation.world import radio
from formation.world.ledger import kabsch


class TraceError(ValueError):
    """A trace that cannot be read (missing, not JSON lines, no header or frames)."""


class Trace(NamedTuple):
    header: dict[str, Any]
    times: np.ndarray        # (F,)
    poses: np.ndarray        # (F, N, 3)
    placements: dict[int, dict[int, dict[str, Any]]]   # epoch -> robot -> last placement event
    events: list[dict[str, Any]]                        # every event, in trace order


def read_trace(path: Path) -> Trace:
    """One pass over trace.jsonl: header, frames as arrays, events (placements by epoch)."""
    dec = msgspec.json.Decoder()
    header: dict[str, Any] = {}
    times: list[float] = []
    poses: list[list[list[float]]] = []
    placements: dict[int, dict[int, dict[str, Any]]] = {}
    events: list[dict[str, Any]] = []
    with open(path, "rb") as fh:
        for no, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = dec.decode(line)
            except msgspec.DecodeError as exc:
                raise TraceError(f"{path}: line {no} is not JSON ({exc})") from None
            if not isinstance(rec, dict):
                raise TraceError(f"{path}: line {no} is not a JSON object")
            kind = rec.get("type")
            if kind == "frame":
                times.append(rec["t"])
                poses.append(rec["poses"])
            elif kind == "header":
                header = rec
            elif kind == "event":
                events.append(rec)
                if rec.get("kind") == "placement" and rec.get("epoch") is not None:
                    placements.setdefault(int(rec["epoch"]), {})[rec.get("robot")] = rec
    if not header:
        raise TraceError(f"{path}: no header line")
    if not times:
        raise TraceError(f"{path}: no frames")
    try:
        arr = np.asarray(poses, float).reshape(len(times), -1, 3)
    except ValueError:
        raise TraceError(f"{path}: frames do not all hold one [x, y, theta] per robot") from None
    return Trace(header, np.asarray(times, float), arr, placements, events)


def targets(tr: Trace, k: int, t: float, assignment: list[int | None], xy: np.ndarray) -> np.ndarray:
    """Formation k's target points in the world, (M, 2)."""
    pts = tr.header["formations"][k].get("points") or []    # path formations carry offsets only
    if not pts:
        return np.zeros((0, 2))
    events = [e for e in tr.placements.get(k, {}).values() if e["t"] <= t + 1e-9] or \
        list(tr.placements.get(k, {}).values())
    if events:   # robots agree to rounding; the median shrugs off a straggler
        c = np.median([[e["cx"], e["cy"], e["qx"], e["qy"]] for e in events], axis=0)
        return np.asarray(place(pts, (c[0], c[1]), (c[2], c[3])), float)
    pairs = [(r, i) for i, r in enumerate(assignment) if r is not None and 0 <= r < len(pts)]
    tpl = np.asarray(pts, float)
    if not pairs:
        return tpl[:0]
    roles, ids = zip(*pairs, strict=True)
    return kabsch(tpl, tpl[list(roles)], xy[list(ids)])


class Scene(NamedTuple):
    """What held at one time of the run."""
    t: float
    frame: int                       # index of the trace frame at or just before t
    epoch: int                       # formation in force
    completed: bool                  # every formation completed by t
    roles: dict[int, int | None]     # robot -> role it last took in this formation (None: surplus)
    targets: np.ndarray              # (M, 2), empty until the formation is placed
    alive: list[bool]
    links: np.ndarray                # (K, 2) robot pairs in radio range (cut links left out)


class Timeline:
    """The trace's events turned into answers at a time (see the module docstring)."""

    def __init__(self, tr: Trace) -> None:
        self.tr = tr
        h = tr.header
        self.n = tr.poses.shape[1]
        self.names = [f.get("name", f"#{k}") for k, f in enumerate(h.get("formations") or [])] or ["-"]
        self.radio_range = float(h.get("radio_range", math.inf))
        # completed_at of each formation: its first switch away (docs/design.md); in trace order
        self.switched: list[float | None] = [None] * len(self.names)
        self.roles: list[list[tuple[float, int, int | None]]] = [[] for _ in self.names]
        self.downs: list[tuple[float, int, bool]] = []                     # (t, robot, up)
        self.silences: list[tuple[float, int, bool]] = []                  # (t, robot, heard): world/world.py
        self.cuts: list[tuple[float, float, dict[int, int] | None]] = []   # (from, until, robot -> group)
        self.estimates: dict[int, tuple[list[float], list[float]]] = {}    # robot -> (t, z_i)
        for e in tr.events:
            kind, k, t, r = e.get("kind"), e.get("epoch"), float(e.get("t", 0.0)), e.get("robot")
            if kind == "estimate" and isinstance(r, int) and isinstance(e.get("z"), int | float):
                ts, zs = self.estimates.setdefault(r, ([], []))
                ts.append(t)
                zs.append(float(e["z"]))
            elif kind == "switch" and isinstance(k, int) and 0 <= k < len(self.switched):
                if self.switched[k] is None:
                    self.switched[k] = t
            elif kind == "role" and isinstance(k, int) and 0 <= k < len(self.roles) and isinstance(r, int):
                role = e.get("role")
                self.roles[k].append((t, r, role if isinstance(role, int) and role >= 0 else None))
            elif kind in ("silent", "heard") and isinstance(r, int):
                since = e.get("since")
                self.silences.append((float(since) if kind == "silent" and isinstance(since, int | float) else t,
                                      r, kind == "heard"))
            elif kind == "fault":
                f = e.get("fault")
                if f in ("robot_down", "robot_up") and isinstance(r, int):
                    self.downs.append((t, r, f == "robot_up"))
                elif f == "partition":
                    groups = {m: g for g, grp in enumerate(e.get("groups") or []) for m in grp}
                    self.cuts.append((t, float(e.get("until", math.inf)), groups))
                elif f == "partition_healed":
                    self.cuts.append((t, math.inf, None))
        self._role_t = [[t for t, _, _ in lst] for lst in self.roles]
        self._targets: dict[int, tuple[float, np.ndarray]] = {}

    @property
    def threshold(self) -> float | None:
        """eq. 11's switching threshold: from the header (older traces have none)."""
        th = self.tr.header.get("threshold")
        return float(th) if isinstance(th, int | float) else None

    def frame_at(self, t: float) -> int:
        return max(0, int(np.searchsorted(self.tr.times, t + 1e-9, side="right")) - 1)

    def epoch_at(self, t: float) -> tuple[int, bool]:
        """The formation in force at t, and whether every formation was completed by then."""
        done = 0
        while done < len(self.switched) and self.switched[done] is not None and self.switched[done] <= t:
            done += 1
        return min(done, len(self.names) - 1), done == len(self.names)

    def roles_at(self, k: int, t: float) -> dict[int, int | None]:
        out: dict[int, int | None] = {}
        for _, r, role in self.roles[k][: bisect.bisect_right(self._role_t[k], t)]:
            out[r] = role
        return out

    def alive_at(self, t: float) -> list[bool]:
        alive = [True] * self.n
        for te, r, up in self.downs:
            if te <= t and 0 <= r < self.n:
                alive[r] = up
        return alive

    def up_at(self, t: float) -> list[bool]:
        """Alive and not silent at ``t``: a robot whose process lives but has sent the world
        no command for its command timeout (stopped, hung) is stopped by the world, and
        holds no role but a body's (world/ledger.py)."""
        silent = [False] * self.n
        for te, r, heard in self.silences:
            if te <= t and 0 <= r < self.n:
                silent[r] = not heard
        return [a and not s for a, s in zip(self.alive_at(t), silent)]

    def cut_at(self, t: float) -> dict[int, int] | None:
        cut = None
        for at, until, groups in self.cuts:
            if at <= t:
                cut = groups if t < until else None
        return cut

    def targets_of(self, k: int) -> tuple[float, np.ndarray]:
        """Formation k's targets and from when they are known: its first placement event,
        or — no placement in the trace — fitted to the robots at its completion."""
        got = self._targets.get(k)
        if got is None and k >= len(self.tr.header.get("formations") or []):
            got = self._targets[k] = (0.0, np.zeros((0, 2)))
        if got is None:
            placed = self.tr.placements.get(k)
            if placed:
                since = min(float(e["t"]) for e in placed.values())
                got = (since, targets(self.tr, k, math.inf, [], np.zeros((0, 2))))
            else:
                end = self.switched[k] if self.switched[k] is not None else float(self.tr.times[-1])
                roles = self.roles_at(k, end)
                asg = [roles.get(i) for i in range(self.n)]
                start = self.switched[k - 1] if k > 0 and self.switched[k - 1] is not None else 0.0
                got = (start, targets(self.tr, k, end, asg, self.tr.poses[self.frame_at(end), :, :2]))
            self._targets[k] = got
        return got

    def links_at(self, xy: np.ndarray, alive: list[bool], cut: dict[int, int] | None) -> np.ndarray:
        keep = [(a, b) for a, b in radio.pairs_within(xy, self.radio_range).tolist() if alive[a] and alive[b]
                and not (cut is not None and a in cut and b in cut and cut[a] != cut[b])]
        return np.asarray(keep, dtype=int).reshape(-1, 2)

    def at(self, t: float) -> Scene:
        fi = self.frame_at(t)
        k, completed = self.epoch_at(t)
        since, tgt = self.targets_of(k)
        alive = self.alive_at(t)
        links = self.links_at(self.tr.poses[fi, :, :2], alive, self.cut_at(t))
        return Scene(t, fi, k, completed, self.roles_at(k, t), tgt if since <= t + 1e-9 else tgt[:0], alive, links)
