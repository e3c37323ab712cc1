"""A run as an MCAP recording: ``formation export RUN_DIR --mcap run.mcap``.

JSON messages with Foxglove's own schemas (tools/view/foxglove_schemas.py), so that the file
opens in Foxglove as a 3D scene with nothing to set up:

    /tf       foxglove.FrameTransforms  world -> robot<i>, one message per trace frame
    /robots   foxglove.SceneUpdate      per frame: a disc per robot (colour: its own;
                                        grey: surplus or down), a heading arrow, its id
    /links    foxglove.SceneUpdate      per frame: radio links (tools/view/tracefile.py)
    /targets  foxglove.SceneUpdate      when they change: the formation's target points,
                                        in the colour of the robot holding each role
    /path     foxglove.SceneUpdate      once (path-following runs only): the reference path
    /log      foxglove.Log              every event but the z_i samples, as a log line
    /events   formation.Event           every trace event as it stands (z_i: kind "estimate")

Times are the run's sim time (t = 0 at the epoch).  The trace header (and summary.json,
when there is one) go in as the metadata record "formation".
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, NamedTuple

import msgspec
import numpy as np
from mcap.writer import Writer

from formation.tools.view import foxglove_schemas as fs
from formation.tools.view.plot import robot_colours
from formation.tools.view.tracefile import Scene, Timeline, read_trace

FRAME = "world"
HEIGHT = 0.04            # m: a robot's disc, drawn as a flat cylinder
WARN = {"fault", "contact", "peer_down", "undone", "overload", "stale_pose", "late_loop"}
TOPICS: dict[str, tuple[str, Any]] = {     # topic -> (schema name, schema)
    "/tf": ("foxglove.FrameTransforms", fs.frame_transforms),
    "/robots": ("foxglove.SceneUpdate", fs.scene_update),
    "/links": ("foxglove.SceneUpdate", fs.scene_update),
    "/targets": ("foxglove.SceneUpdate", fs.scene_update),
    "/path": ("foxglove.SceneUpdate", fs.scene_update),
    "/log": ("foxglove.Log", fs.log),
    "/events": ("formation.Event", fs.trace_event),
}

_enc = msgspec.json.Encoder()


class Exported(NamedTuple):
    path: Path
    messages: dict[str, int]      # topic -> messages written
    size: int                     # bytes


def _stamp(t: float) -> dict[str, int]:
    sec, nsec = divmod(max(0, round(t * 1e9)), 1_000_000_000)
    return {"sec": sec, "nsec": nsec}


def _rgba(c: Any, alpha: float | None = None) -> dict[str, float]:
    r, g, b, a = (float(v) for v in c)
    return {"r": round(r, 4), "g": round(g, 4), "b": round(b, 4), "a": a if alpha is None else alpha}


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> dict[str, Any]:
    return {"position": {"x": x, "y": y, "z": z},
            "orientation": {"x": 0.0, "y": 0.0, "z": round(math.sin(yaw / 2), 6), "w": round(math.cos(yaw / 2), 6)}}


def _entity(t: float, eid: str, **prims: Any) -> dict[str, Any]:
    """A foxglove.SceneEntity in the world frame that stays until replaced."""
    out: dict[str, Any] = {"timestamp": _stamp(t), "frame_id": FRAME, "id": eid, "lifetime": {"sec": 0, "nsec": 0},
                           "frame_locked": False, "metadata": prims.pop("metadata", [])}
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        out[kind] = prims.pop(kind, [])
    assert not prims, prims
    return out


def _text(x: float, y: float, z: float, text: str, size: float = 14.0) -> dict[str, Any]:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": size, "scale_invariant": True,
            "color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 1.0}, "text": text}


def _lines(kind: int, pts: list[tuple[float, float]], colour: dict[str, float], width: float) -> dict[str, Any]:
    return {"type": kind, "pose": _pose(0.0, 0.0, 0.0), "thickness": width, "scale_invariant": False,
            "points": [{"x": x, "y": y, "z": 0.002} for x, y in pts], "color": colour, "colors": [], "indices": []}


class _Scenes:
    """The messages of one trace frame (and the targets' when they changed)."""

    def __init__(self, tl: Timeline) -> None:
        self.tl = tl
        self.n = tl.n
        self.d = float(tl.tr.header.get("diameter", 0.12))
        self.colours = [_rgba(c) for c in robot_colours(self.n)]
        self.grey = {"r": 0.55, "g": 0.55, "b": 0.55, "a": 0.5}
        self.dead = {"r": 0.3, "g": 0.3, "b": 0.3, "a": 1.0}
        self._targets_key: Any = None

    def tf(self, t: float, pose: np.ndarray) -> dict[str, Any]:
        st = _stamp(t)
        return {"transforms": [{"timestamp": st, "parent_frame_id": FRAME, "child_frame_id": f"robot{i}",
                                "translation": {"x": x, "y": y, "z": 0.0},
                                "rotation": _pose(0.0, 0.0, 0.0, th)["orientation"]}
                               for i, (x, y, th) in enumerate(pose.tolist())]}

    def robots(self, t: float, pose: np.ndarray, sc: Scene) -> dict[str, Any]:
        d, ents = self.d, []
        name = self.tl.names[sc.epoch]
        for i, (x, y, th) in enumerate(pose.tolist()):
            role = sc.roles.get(i, -1)
            colour = self.dead if not sc.alive[i] else self.grey if role is None else self.colours[i]
            state = "down" if not sc.alive[i] else "surplus" if role is None else "-" if role == -1 else str(role)
            ents.append(_entity(
                t, f"robot{i}",
                metadata=[{"key": "formation", "value": name}, {"key": "role", "value": state}],
                cylinders=[{"pose": _pose(x, y, HEIGHT / 2, th), "size": {"x": d, "y": d, "z": HEIGHT},
                            "bottom_scale": 1.0, "top_scale": 1.0, "color": colour}],
                arrows=[{"pose": _pose(x, y, HEIGHT + 0.005, th), "shaft_length": 0.45 * d,
                         "shaft_diameter": 0.12 * d, "head_length": 0.3 * d, "head_diameter": 0.3 * d,
                         "color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 1.0}}],
                texts=[_text(x, y, HEIGHT + 0.06, f"R{i}")]))
        return {"deletions": [], "entities": ents}

    def links(self, t: float, pose: np.ndarray, sc: Scene) -> dict[str, Any]:
        pts = [(float(pose[i, 0]), float(pose[i, 1])) for pair in sc.links.tolist() for i in pair]
        lines = [_lines(2, pts, {"r": 0.45, "g": 0.65, "b": 0.9, "a": 0.8}, 0.006)] if pts else []
        return {"deletions": [], "entities": [_entity(t, "links", lines=lines)]}

    def targets(self, t: float, sc: Scene) -> dict[str, Any] | None:
        """The targets' SceneUpdate if they (or who holds them) changed since the last one."""
        key = (sc.epoch, sc.completed, len(sc.targets), tuple(sorted(sc.roles.items())))
        if key == self._targets_key:
            return None
        self._targets_key = key
        owner = {r: i for i, r in sc.roles.items() if r is not None}
        a = 1.5 * self.d
        cubes = [{"pose": _pose(float(x), float(y), 0.001), "size": {"x": a, "y": a, "z": 0.002},
                  "color": {**self.colours[owner[k]], "a": 0.45} if k in owner
                  else {"r": 0.1, "g": 0.1, "b": 0.1, "a": 0.35}}
                 for k, (x, y) in enumerate(sc.targets.tolist())]
        texts = [_text(float(x), float(y), 0.02, str(k), 11.0) for k, (x, y) in enumerate(sc.targets.tolist())]
        if len(sc.targets):
            cx, cy = sc.targets.mean(0).tolist()
            texts.append(_text(cx, cy, 0.05, self.tl.names[sc.epoch] + (" (completed)" if sc.completed else ""), 16.0))
        return {"deletions": [], "entities": [_entity(t, "targets", cubes=cubes, texts=texts)]}

    def path(self) -> dict[str, Any] | None:
        pts = (self.tl.tr.header.get("path") or {}).get("points")
        if not pts:
            return None
        line = _lines(0, [(float(p[0]), float(p[1])) for p in pts], {"r": 0.2, "g": 0.2, "b": 0.2, "a": 1.0}, 0.01)
        return {"deletions": [], "entities": [_entity(0.0, "path", lines=[line])]}


def _log(e: dict[str, Any]) -> dict[str, Any]:
    rest = " ".join(f"{k}={json.dumps(v)}" for k, v in e.items() if k not in ("type", "t", "robot", "kind"))
    r = e.get("robot")
    return {"timestamp": _stamp(float(e["t"])), "level": 3 if e.get("kind") in WARN else 2,
            "message": f"{e.get('kind')} {rest}".strip(), "name": "world" if r is None else f"robot{r}",
            "file": "trace.jsonl", "line": 0}


def export_mcap(run_dir: Path, out: Path) -> Exported:
    """Write the run in ``run_dir`` (its trace.jsonl; summary.json if there) to ``out``."""
    run_dir, out = Path(run_dir), Path(out)
    tr = read_trace(run_dir / "trace.jsonl")
    tl = Timeline(tr)
    scenes = _Scenes(tl)
    meta = {"header": json.dumps(tr.header)}
    if (run_dir / "summary.json").is_file():
        meta["summary"] = (run_dir / "summary.json").read_text()
    counts: dict[str, int] = {}
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="formation (tools/view/export.py)")
        schema_ids: dict[str, int] = {}
        channels: dict[str, int] = {}
        path = scenes.path()
        for topic, (name, schema) in TOPICS.items():
            if topic == "/path" and path is None:
                continue
            if name not in schema_ids:
                schema_ids[name] = w.register_schema(name=name, encoding="jsonschema",
                                                     data=json.dumps(schema()).encode())
            channels[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=schema_ids[name])
        w.add_metadata("formation", meta)

        def put(topic: str, t: float, msg: dict[str, Any]) -> None:
            ns = max(0, round(t * 1e9))
            seq = counts[topic] = counts.get(topic, 0) + 1
            w.add_message(channels[topic], log_time=ns, publish_time=ns, data=_enc.encode(msg), sequence=seq)

        if path is not None:
            put("/path", 0.0, path)
        events, j = tr.events, 0
        for fi, t in enumerate(tr.times.tolist()):
            while j < len(events) and float(events[j]["t"]) <= t:
                _put_event(put, events[j])
                j += 1
            pose = tr.poses[fi]
            sc = tl.at(t)
            put("/tf", t, scenes.tf(t, pose))
            put("/robots", t, scenes.robots(t, pose, sc))
            put("/links", t, scenes.links(t, pose, sc))
            tg = scenes.targets(t, sc)
            if tg is not None:
                put("/targets", t, tg)
        for e in events[j:]:
            _put_event(put, e)
        w.finish()
    tmp.replace(out)
    return Exported(out, counts, out.stat().st_size)


def _put_event(put, e: dict[str, Any]) -> None:
    t = float(e["t"])
    put("/events", t, {k: v for k, v in e.items() if k != "type"})
    if e.get("kind") != "estimate":        # samples of z_i: data for Plot, not lines for Log
        put("/log", t, _log(e))
