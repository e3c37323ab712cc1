"""Load and check a scenario file; errors are one line naming the file and the key."""

from __future__ import annotations

import math
import re
import tomllib
from pathlib import Path

import msgspec
import numpy as np

from formation.scenarios.schema import PathSpec, Scenario


class ScenarioError(ValueError):
    """A user's scenario is malformed; the message is the one line to print."""


_PATH_RE = re.compile(r"at `\$\.?(.*)`")


def _key_of(msg: str) -> str:
    m = _PATH_RE.search(msg)
    if not m:
        return "(top level)"
    k = m.group(1)
    return re.sub(r"\[(\d+)\]", r"[\1]", k) or "(top level)"


def load(path: str | Path) -> Scenario:
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        hint = "" if path.exists() else " (nor a shipped scenario: formation scenarios lists them)"
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}{hint}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{path}: not valid TOML: {exc}") from None
    return from_dict(data, str(path))


def from_dict(data: dict, source: str = "<scenario>") -> Scenario:
    try:
        sc = msgspec.convert(data, Scenario, strict=True)
    except msgspec.ValidationError as exc:
        msg = str(exc)
        what = msg.split(" - at ")[0] if " - at " in msg else msg
        if what.startswith("Object contains unknown field"):
            field = what.split("`")[1] if "`" in what else "?"
            where = _key_of(msg)
            full = field if where == "(top level)" else f"{where}.{field}"
            raise ScenarioError(f"{source}: unknown key '{full}'") from None
        if what.startswith("Object missing required field"):
            field = what.split("`")[1] if "`" in what else "?"
            where = _key_of(msg)
            full = field if where == "(top level)" else f"{where}.{field}"
            raise ScenarioError(f"{source}: missing required key '{full}'") from None
        raise ScenarioError(f"{source}: key '{_key_of(msg)}': {what[0].lower() + what[1:]}") from None
    check(sc, source)
    return sc


def _fail(source: str, k: str, what: str) -> None:
    raise ScenarioError(f"{source}: key '{k}': {what}")


def _finite(v: float) -> bool:
    return isinstance(v, (int, float)) and math.isfinite(v)


def check(sc: Scenario, source: str) -> None:
    r = sc.robots
    if r.count < 1:
        _fail(source, "robots.count", f"expected at least 1 robot, got {r.count}")
    for k, v in (("robots.diameter", r.diameter), ("robots.v_max", r.v_max), ("radio.range", sc.radio.range),
                 ("sensing.rate", sc.sensing.rate), ("duration", sc.duration),
                 ("protocol.rate", sc.protocol.rate), ("protocol.agree_rate", sc.protocol.agree_rate),
                 ("protocol.command_timeout", sc.protocol.command_timeout), ("control.k_c", sc.control.k_c),
                 ("control.length_scale", sc.control.length_scale), ("sequencing.tolerance", sc.sequencing.tolerance)):
        if not _finite(v) or v <= 0:
            _fail(source, k, f"expected a positive number, got {v}")
    pt = sc.protocol.pose_timeout
    if pt is not None and (not _finite(pt) or pt < 2.0 / sc.sensing.rate):
        _fail(source, "protocol.pose_timeout", f"expected at least two pose periods (2 / sensing.rate = "
                                               f"{2.0 / sc.sensing.rate:g} s), got {pt}")
    if r.omega_max is not None and (not _finite(r.omega_max) or r.omega_max <= 0):
        _fail(source, "robots.omega_max", f"expected a positive number, got {r.omega_max}")
    for k, v in (("network.delay", sc.network.delay), ("network.jitter", sc.network.jitter),
                 ("sensing.position_noise", sc.sensing.position_noise),
                 ("sensing.heading_noise", sc.sensing.heading_noise),
                 ("sensing.proximity", sc.sensing.proximity),
                 ("sequencing.forgetting", sc.sequencing.forgetting)):
        if not _finite(v) or v < 0:
            _fail(source, k, f"expected a number >= 0, got {v}")
    for k, v in (("network.loss", sc.network.loss), ("network.duplicate", sc.network.duplicate)):
        if not _finite(v) or not 0 <= v < 1:
            _fail(source, k, f"expected a probability in [0, 1), got {v}")
    if sc.network.frame_bytes < 1:
        _fail(source, "network.frame_bytes", f"expected a whole number of bytes >= 1, got {sc.network.frame_bytes}")
    if not _finite(sc.network.capacity) or sc.network.capacity < 0:
        _fail(source, "network.capacity", f"expected bit/s >= 0 (0: unlimited), got {sc.network.capacity}")
    if sc.network.queue < 0:
        _fail(source, "network.queue", f"expected a number of messages >= 0, got {sc.network.queue}")
    if not _finite(sc.sequencing.threshold) or not 0 < sc.sequencing.threshold < 1:
        _fail(source, "sequencing.threshold", f"expected a number in (0, 1), got {sc.sequencing.threshold}")
    if sc.placement.max_iterations < 1:
        _fail(source, "placement.max_iterations", "expected at least 1")
    if sc.placement.candidates == 1 or not 0 <= sc.placement.candidates <= 64:
        _fail(source, "placement.candidates", f"expected 0 (the paper's placement) or 2..64, "
                                              f"got {sc.placement.candidates}")
    if sc.placement.rule != "negotiate" and sc.path is not None:
        _fail(source, "placement.rule", "the baselines are for formation switching, not path following")
    if sc.placement.method == "gather" and sc.placement.view != "team":
        _fail(source, "placement.method", "'gather' computes the placement from every robot's start: "
                                          "it needs view = \"team\"")
    if sc.placement.view != "neighbours" and sc.path is not None:
        _fail(source, "placement.view", "the team view is for formation switching, not path following")
    if not re.fullmatch(r"[A-Za-z0-9_-]+", sc.team):
        _fail(source, "team", f"expected letters, digits, '-' or '_', got {sc.team!r}")
    if (r.start is None) == (r.spawn is None):
        _fail(source, "robots", "expected exactly one of 'start' (poses) or 'spawn' (area)")
    if r.start is not None:
        if len(r.start) != r.count:
            _fail(source, "robots.start", f"expected {r.count} start poses (robots.count), got {len(r.start)}")
        for i, pose in enumerate(r.start):
            if len(pose) not in (2, 3) or not all(_finite(v) for v in pose):
                _fail(source, f"robots.start[{i}]", f"expected [x, y, theta] of finite numbers, got {pose}")
    if r.spawn is not None:
        ok = len(r.spawn) == 2 and all(len(a) == 2 and all(_finite(v) for v in a) and a[0] < a[1] for a in r.spawn)
        if not ok:
            _fail(source, "robots.spawn", f"expected [[x_min, x_max], [y_min, y_max]], got {r.spawn}")
    if not sc.formations:
        _fail(source, "formations", "expected at least one [[formations]] entry")
    _check_faults(sc, source)
    if sc.path is not None:
        _check_path(sc, source)
    if sc.ros2 is not None:
        _check_ros2(sc, source)
    for i, f in enumerate(sc.formations if sc.path is None else []):
        if f.points is None and f.offsets is not None:
            _fail(source, f"formations[{i}].offsets", f"formation '{f.name}' has offsets: they need a [path] section")
        pts = f.points if f.points is not None else f.offsets
        if pts is None:
            _fail(source, f"formations[{i}]", f"formation '{f.name}' needs 'points'")
        if not pts:
            _fail(source, f"formations[{i}].points", f"formation '{f.name}' has no points")
        _check_pairs(source, i, f.name, "points", "[x, y]", pts, r.diameter)


def cautions(sc: Scenario) -> list[str]:
    """What may keep a valid scenario from completing, one line each (the commands print
    them on stderr).  A formation whose points fall apart, at the radio range, in groups:
    distances are those of any placement, so robots standing on its points cannot all hear
    each other.  Robots left over may stand in the gap and relay; if none does, nobody can
    learn that the formation is complete — a robot cut off at its point looks dead, and its
    point is given to another (a random 12-robot scenario completed with a role held
    twice).  Not an error: with robots to spare such scenarios do complete."""
    out = []
    what = "points" if sc.path is None else "offsets"
    for i, f in enumerate(sc.formations):
        pts = f.points if sc.path is None else f.offsets
        if pts is None or len(pts) < 2:
            continue
        a = np.asarray(pts, dtype=float)
        if not connected(a, sc.radio.range):
            line = (f"formation '{f.name}' (formations[{i}]) is not connected within radio.range "
                    f"{sc.radio.range} m: its {what} fall apart in groups {_widest_gap(a, sc.radio.range):.3f} m "
                    f"or more apart")
            if sc.path is None:
                spare = sc.robots.count - len(a)
                line += (", so robots on them cannot all hear each other"
                         + (f"; {spare} robot(s) left over may bridge the gap" if spare > 0 else
                            "; with no robot left over to bridge it, the team may never learn that it is complete"))
            out.append(line)
    if sc.path is not None:
        out += _path_cautions(sc)
    return out


def _path_cautions(sc: Scenario) -> list[str]:
    """A path-following formation that slows the team: a robot on the outside of a bend
    must go faster than v_d (by 1 - kappa l), and where that is above v_max the team
    slows down (agents/path_robot.py, the speed table); a path too short for the
    formations' hold times."""
    p, out = sc.path, []
    assert p is not None
    ref = build_path(p)
    lo, hi = ref.curvature_range()
    for i, f in enumerate(sc.formations):
        offs = np.asarray(f.offsets, dtype=float)
        g, lat = max((max(1.0 - lo * l, 1.0 - hi * l), l) for l in offs[:, 1])
        if p.speed * g > sc.robots.v_max:
            out.append(f"formation '{f.name}' (formations[{i}]) has a robot {abs(lat):.2f} m sideways: on the "
                       f"outside of the path's sharpest bend it would need {p.speed * g:.3f} m/s, more than "
                       f"robots.v_max ({sc.robots.v_max}): the team slows down there")
    n = len(sc.formations)
    need = n * p.hold + (n - 1) * p.transition
    if p.schedule is None and ref.length / p.speed < need:
        out.append(f"the path ends after {ref.length / p.speed:.0f} s at path.speed {p.speed} m/s, but its "
                   f"{n} formation(s) need at least {need:.0f} s (hold, and transition between them)")
    return out


def _check_pairs(source: str, i: int, name: str, what: str, shape: str, pairs: list[list[float]],
                 diameter: float) -> np.ndarray:
    """Formation i's points (or offsets): each a pair of finite numbers, no two closer
    than a robot's diameter.  Returned as an (M, 2) array."""
    for j, p in enumerate(pairs):
        if len(p) != 2 or not all(_finite(v) for v in p):
            _fail(source, f"formations[{i}].{what}[{j}]", f"expected {shape} of finite numbers, got {p}")
    a = np.asarray(pairs, dtype=float)
    if len(a) > 1:
        d = np.linalg.norm(a[:, None] - a[None], axis=-1)[np.triu_indices(len(a), 1)]
        if d.min() < diameter:
            _fail(source, f"formations[{i}].{what}", f"formation '{name}' has {what} {d.min():.3f} m apart, "
                                                     f"closer than the robot diameter {diameter} m")
    return a


def _check_faults(sc: Scenario, source: str) -> None:
    n = sc.robots.count
    for i, f in enumerate(sc.faults):
        k = f"faults[{i}]"
        if not _finite(f.at) or f.at < 0:
            _fail(source, f"{k}.at", f"expected a time >= 0, got {f.at}")
        if f.kind in ("crash", "restart", "stall"):
            if f.robot is None or not 0 <= f.robot < n:
                _fail(source, f"{k}.robot", f"expected a robot id in 0..{n - 1}, got {f.robot}")
            if f.groups is not None:
                _fail(source, f"{k}.groups", f"a {f.kind} takes 'robot', not 'groups'")
        if f.kind in ("crash", "restart"):
            if f.until is not None:
                _fail(source, k, f"a {f.kind} takes 'at' and 'robot' only")
        else:
            if f.until is None or not _finite(f.until) or f.until <= f.at:
                _fail(source, f"{k}.until", f"expected a time after 'at' ({f.at}), got {f.until}")
        if f.kind == "partition":
            g = f.groups or []
            ids = [r for grp in g for r in grp]
            if len(g) < 2 or any(not grp for grp in g) or len(set(ids)) != len(ids) \
                    or any(not 0 <= r < n for r in ids):
                _fail(source, f"{k}.groups", f"expected two or more disjoint, non-empty lists of robot ids "
                                             f"in 0..{n - 1}, got {g}")
            if f.robot is not None:
                _fail(source, f"{k}.robot", "a partition takes 'groups', not 'robot'")
    crashed: set[int] = set()
    stalls = {i: f for i, f in enumerate(sc.faults) if f.kind == "stall"}
    for i, f in sorted(enumerate(sc.faults), key=lambda x: x[1].at):
        for j, s in stalls.items():
            first = s.at < f.at or (s.at == f.at and (f.kind != "stall" or j < i))
            if j != i and s.robot == f.robot and first and f.at < s.until:  # type: ignore[operator]
                _fail(source, f"faults[{i}]", f"robot {f.robot} is stalled from {s.at} to {s.until} s "
                                              f"(faults[{j}]): a {f.kind} at {f.at} s overlaps it")
        if f.kind == "stall" and f.robot in crashed:
            _fail(source, f"faults[{i}]", f"robot {f.robot} stalls while crashed")
        if f.kind == "crash":
            if f.robot in crashed:
                _fail(source, f"faults[{i}]", f"robot {f.robot} crashes twice without a restart")
            crashed.add(f.robot)  # type: ignore[arg-type]
        elif f.kind == "restart":
            if f.robot not in crashed:
                _fail(source, f"faults[{i}]", f"robot {f.robot} restarts without having crashed")
            crashed.discard(f.robot)  # type: ignore[arg-type]


def build_path(spec: PathSpec):
    """The reference path of a [path] section (scenarios/path.py); ValueError if degenerate."""
    from formation.scenarios.path import Path as RefPath

    if spec.kind == "waypoints":
        return RefPath.through(spec.waypoints or [])
    if spec.kind == "sine":
        return RefPath.sine(spec.amplitude, spec.wavelength, spec.length, spec.origin, spec.heading)
    return RefPath.figure8(spec.size, spec.laps, spec.origin, spec.heading)


POSE_TYPES = ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped")
CMD_TYPES = ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/Twist")


def ros_topic(namespace: str, topic: str, robot: int) -> str:
    """A robot's fully qualified ROS 2 topic: ``topic`` in ``namespace``, "{id}" in either its
    robot id (an absolute topic, "/...", ignores the namespace); ValueError if not a ROS name."""
    from formation.transport.rmw import fq_topic

    return fq_topic(namespace.replace("{id}", str(robot)), topic.replace("{id}", str(robot)))


def _check_ros2(sc: Scenario, source: str) -> None:
    r = sc.ros2
    if not 0 <= r.domain_id <= 232:
        _fail(source, "ros2.domain_id", f"expected a ROS_DOMAIN_ID in 0..232, got {r.domain_id}")
    for k, t, kinds in (("ros2.pose", r.pose, POSE_TYPES), ("ros2.cmd", r.cmd, CMD_TYPES)):
        if t.type not in kinds:
            _fail(source, f"{k}.type", f"expected one of {', '.join(kinds)}, got {t.type!r}")
        try:
            names = {ros_topic(r.namespace, t.topic, i) for i in range(sc.robots.count)}
        except ValueError as exc:
            _fail(source, f"{k}.topic", f"expected ROS 2 names (letters, digits, '_', '/'): {exc}")
        if len(names) < sc.robots.count:
            _fail(source, "ros2.namespace", f"every robot needs topics of its own: put \"{{id}}\" in the "
                                            f"namespace or the topic (got {r.namespace!r}, topic {t.topic!r})")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_/]*", r.frame_id):
        _fail(source, "ros2.frame_id", f"expected a frame name, got {r.frame_id!r}")
    if not re.fullmatch(r"(tcp|udp|tls|quic|ws|unixsock-stream)/\S+", r.router):
        _fail(source, "ros2.router", f"expected a zenoh endpoint like tcp/127.0.0.1:7447, got {r.router!r}")
    if not _finite(r.command_timeout) or r.command_timeout <= 0:
        _fail(source, "ros2.command_timeout", f"expected a positive number, got {r.command_timeout}")


def _check_path(sc: Scenario, source: str) -> None:
    """[path] and the path-frame formations (docs/design.md, "Path following")."""
    p, r = sc.path, sc.robots
    assert p is not None
    if p.kind == "waypoints":
        w = p.waypoints
        if w is None or len(w) < 2:
            _fail(source, "path.waypoints", "expected at least two [x, y] waypoints")
        for j, q in enumerate(w):  # type: ignore[arg-type]
            if len(q) != 2 or not all(_finite(v) for v in q):
                _fail(source, f"path.waypoints[{j}]", f"expected [x, y] of finite numbers, got {q}")
    elif p.waypoints is not None:
        _fail(source, "path.waypoints", f"a '{p.kind}' path takes no waypoints")
    if len(p.origin) != 2 or not all(_finite(v) for v in p.origin):
        _fail(source, "path.origin", f"expected [x, y] of finite numbers, got {p.origin}")
    positive = [("path.speed", p.speed), ("path.tolerance", p.tolerance),
                ("path.heading_tolerance", p.heading_tolerance),
                *((f"path.k{i}", getattr(p, f"k{i}")) for i in range(1, 7))]
    if p.kind == "sine":
        positive += [("path.wavelength", p.wavelength), ("path.length", p.length)]
    if p.kind == "figure8":
        positive += [("path.size", p.size), ("path.laps", p.laps)]
    for k, v in positive:
        if not _finite(v) or v <= 0:
            _fail(source, k, f"expected a positive number, got {v}")
    for k, v in (("path.transition", p.transition), ("path.hold", p.hold), ("path.amplitude", abs(p.amplitude)),
                 ("path.heading", abs(p.heading))):
        if not _finite(v) or v < 0:
            _fail(source, k, f"expected a number >= 0, got {v}")
    if p.speed >= r.v_max:
        _fail(source, "path.speed", f"expected less than robots.v_max ({r.v_max}), got {p.speed}")
    if p.schedule is not None:
        s = p.schedule
        if len(s) != len(sc.formations) or not all(_finite(v) for v in s) or s[0] <= 0 \
                or any(b <= a for a, b in zip(s, s[1:])):
            _fail(source, "path.schedule", f"expected {len(sc.formations)} increasing times > 0 "
                                           f"(one per formation), got {s}")
    try:
        ref = build_path(p)
    except ValueError as exc:
        _fail(source, "path", str(exc))
    kmax = ref.max_curvature()
    for i, f in enumerate(sc.formations):
        if f.points is not None or f.offsets is None:
            _fail(source, f"formations[{i}].offsets", f"formation '{f.name}' of a path scenario needs 'offsets' "
                                                      "(per role [along, lateral], m) and no 'points'")
        offs = f.offsets
        if len(offs) != r.count:
            _fail(source, f"formations[{i}].offsets", f"expected one offset per robot ({r.count}), got {len(offs)}")
        a = _check_pairs(source, i, f.name, "offsets", "[along, lateral]", offs, r.diameter)
        lat = float(np.abs(a[:, 1]).max())
        if lat * kmax >= 0.9:
            _fail(source, f"formations[{i}].offsets", f"formation '{f.name}' reaches {lat:.2f} m sideways, too far "
                                                      f"for the path's sharpest bend (radius {1 / kmax:.2f} m)")


def starts(sc: Scenario, seed: int) -> np.ndarray:
    """Start poses (N x 3).  ``spawn`` draws them from the seed: no two robots closer than
    two diameters, radio graph connected, heading uniform."""
    r = sc.robots
    if r.start is not None:
        return np.array([[p[0], p[1], p[2] if len(p) == 3 else 0.0] for p in r.start], dtype=float)
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x5A17]))
    (x0, x1), (y0, y1) = r.spawn  # type: ignore[misc]
    n, sep, rng_r = r.count, 2.0 * r.diameter, sc.radio.range
    for _ in range(2000):
        pts: list[np.ndarray] = []
        for _ in range(200 * n):
            p = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
            if all(np.hypot(*(p - q)) >= sep for q in pts):
                pts.append(p)
                if len(pts) == n:
                    break
        if len(pts) < n:
            continue
        xy = np.array(pts)
        if connected(xy, rng_r):
            th = rng.uniform(-math.pi, math.pi, n)
            return np.column_stack([xy, th])
    raise ScenarioError(f"{sc.name}: cannot place {n} robots in robots.spawn {r.spawn} "
                        f"with a connected radio graph (range {rng_r} m)")


def _component(xy: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """(which points are radio-connected to point 0, the matrix of distances)."""
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    seen = np.zeros(len(xy), bool)
    seen[0] = True
    frontier = [0]
    while frontier:
        i = frontier.pop()
        for j in np.flatnonzero((d[i] < radius) & ~seen):
            seen[j] = True
            frontier.append(int(j))
    return seen, d


def _widest_gap(xy: np.ndarray, radius: float) -> float:
    """The shortest distance from the points radio-connected to point 0 to the others."""
    seen, d = _component(xy, radius)
    return float(d[seen][:, ~seen].min())


def connected(xy: np.ndarray, radius: float) -> bool:
    return len(xy) <= 1 or bool(_component(xy, radius)[0].all())
