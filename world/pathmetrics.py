"""Steady-state errors of a path-following run, from the world's true poses (Section V).

Exactly what ``formation verify`` recomputes from the run's files, so that
summary.json and the checker agree: the reference path is the polyline of the trace
header (the C² path sampled every <= 1 cm), each robot is projected onto it (closest
point over all segments), and over the last ``TAIL`` of each formation's interval

    distance error      | l_i - lateral_i |
    coordination error  | (s_i - s_j) - (along_i - along_j) |     every pair
    orientation error   | wrap(theta_i - psi(s_i)) |

with the poses and times as the trace records them (rounded by world/trace.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from formation.scenarios.load import build_path
from formation.scenarios.schema import Scenario
from formation.world.trace import rounded_frame

TAIL = 0.3            # share of a formation's interval judged as its steady state
SAMPLE = 0.01         # m between the header's path points (docs/design.md: at most 1 cm)


class Polyline:
    """The sampled path, projected onto as verify_path does."""

    def __init__(self, pts: np.ndarray) -> None:
        self.p = pts
        seg = np.diff(pts, axis=0)
        length = np.linalg.norm(seg, axis=1)
        keep = length > 1e-12
        self.a, self.seg, self.len = pts[:-1][keep], seg[keep], length[keep]
        self.s0 = np.concatenate([[0.0], np.cumsum(self.len)[:-1]])
        self.psi = np.arctan2(self.seg[:, 1], self.seg[:, 0])

    def project(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Arc length, signed lateral offset and tangent angle of the closest points to q (K x 2)."""
        rel = q[:, None, :] - self.a[None, :, :]
        u = np.clip((rel * self.seg[None]).sum(-1) / (self.len ** 2)[None], 0.0, 1.0)
        foot = self.a[None] + u[..., None] * self.seg[None]
        d2 = ((q[:, None, :] - foot) ** 2).sum(-1)
        k = d2.argmin(1)
        idx = np.arange(len(q))
        s = self.s0[k] + u[idx, k] * self.len[k]
        t = self.seg[k] / self.len[k][:, None]
        r = q - foot[idx, k]
        lateral = t[:, 0] * r[:, 1] - t[:, 1] * r[:, 0]
        return s, lateral, self.psi[k]


def wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def frame_errors(path: Polyline, frame: np.ndarray, offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One frame's errors: distance (per robot), coordination (per pair i < j, m) and
    orientation (per robot, degrees); ``frame`` holds the robots' poses (M x 3) and
    ``offsets`` their roles' [along, lateral] (M x 2), row for row."""
    s, lat, psi = path.project(frame[:, :2])
    dist = np.abs(lat - offsets[:, 1])
    ds = s[:, None] - s[None, :]
    want = offsets[:, 0][:, None] - offsets[:, 0][None, :]
    coord = np.abs(ds - want)[np.triu_indices(len(s), 1)]
    orient = np.degrees(np.abs(wrap(frame[:, 2] - psi)))
    return dist, coord, orient


def steady_state(path: Polyline, times: np.ndarray, poses: np.ndarray, offsets: np.ndarray, start: float,
                 end: float, assignment: list[int | None], tail: float = TAIL) -> dict[str, float] | None:
    """Max and RMS of the three errors over the last ``tail`` of [start, end]; None with
    fewer than two frames there."""
    lo = end - tail * (end - start)
    sel = (times >= lo) & (times <= end)
    if sel.sum() < 2:
        return None
    robots = np.array([i for i, r in enumerate(assignment) if r is not None])
    mine = offsets[np.array([r for r in assignment if r is not None])]
    dist, coord, orient = [], [], []
    for frame in poses[sel][:, robots]:
        d, c, o = frame_errors(path, frame, mine)
        dist.append(d)
        coord.append(c)
        orient.append(o)
    d, c, o = map(np.concatenate, (dist, coord, orient))
    return {"distance_max": float(d.max()), "distance_rms": float(np.sqrt((d ** 2).mean())),
            "coordination_max": float(c.max()) if len(c) else 0.0,
            "coordination_rms": float(np.sqrt((c ** 2).mean())) if len(c) else 0.0,
            "orientation_max_deg": float(o.max()), "orientation_rms_deg": float(np.sqrt((o ** 2).mean()))}


class PathLog:
    """What the world keeps of a path-following run: the header's path and the frames."""

    def __init__(self, sc: Scenario) -> None:
        assert sc.path is not None
        self.sc = sc
        ref = build_path(sc.path)
        self.points = [[round(x, 6), round(y, 6)] for x, y in ref.sample(SAMPLE)]
        self.polyline = Polyline(np.asarray(self.points, dtype=float))
        self.offsets = [np.asarray(f.offsets, dtype=float) for f in sc.formations]
        self.times: list[float] = []
        self.poses: list[list[list[float]]] = []

    def header(self) -> dict[str, Any]:
        """The trace header's path-following keys (docs/design.md, "Path following")."""
        p = self.sc.path
        assert p is not None
        return {"path": {"points": self.points, "speed": p.speed, "transition": p.transition},
                "formations": [{"name": f.name, "points": None, "offsets": f.offsets} for f in self.sc.formations]}

    def frame(self, t: float, poses: np.ndarray) -> None:
        """Record a frame as the trace does (same rounding)."""
        rt, rp = rounded_frame(t, poses.tolist())
        self.times.append(rt)
        self.poses.append(rp)

    def annotate(self, formations: list[dict[str, Any]], sim_time: float) -> None:
        """Add ``started_at`` and ``steady_state`` to summary.json's formations, using the
        summary's own (rounded) times, so that verify_path reads the same windows."""
        if not self.times:
            return
        times = np.asarray(self.times)
        poses = np.asarray(self.poses, dtype=float)
        order = np.argsort(times, kind="stable")
        times, poses = times[order], poses[order]
        n = self.sc.robots.count
        for k, rec in enumerate(formations):
            prev = formations[k - 1]["completed_at"] if k else 0.0
            # never started: its interval is empty, at the end of the run
            start = float(prev) if prev is not None else round(sim_time, 6)
            rec["started_at"] = start
            end = rec["completed_at"] if rec["completed_at"] is not None else float(times[-1])
            roles = rec.get("assignment") or list(range(n))
            rec["steady_state"] = (steady_state(self.polyline, times, poses, self.offsets[k], start, float(end), roles)
                                   if prev is not None or k == 0 else None)
