"""The scenario schema (docs/design.md, "Scenario file"): strict msgspec Structs, SI units.

Unknown keys and wrong types are rejected by msgspec; ``scenarios.load`` turns those
errors and the semantic checks below into one line naming the file, the key and what was
expected.  Sections beyond docs/design.md's (``[placement]``, ``[control]``, ``[protocol]``)
are optional and keep defaults that reproduce the paper.
"""

from __future__ import annotations

import math
from typing import Literal

import msgspec


class _Strict(msgspec.Struct, forbid_unknown_fields=True, kw_only=True):
    pass


class Robots(_Strict, kw_only=True):
    count: int
    diameter: float = 0.12            # m
    v_max: float = 0.2                # m/s
    omega_max: float | None = None    # rad/s; default k_c * pi + v_max / 2 (Section IV-B)
    start: list[list[float]] | None = None    # [[x, y, theta], ...], one per robot
    spawn: list[list[float]] | None = None    # [[x_min, x_max], [y_min, y_max]]


class Radio(_Strict, kw_only=True):
    range: float = 1.2                # m


class Network(_Strict, kw_only=True):
    delay: float = 0.0                # s
    jitter: float = 0.0               # s
    loss: float = 0.0                 # probability that one frame is lost
    duplicate: float = 0.0            # probability
    frame_bytes: int = 1500           # bytes a frame carries: f = ceil(bytes / frame_bytes) frames
    capacity: float = 0.0             # bit/s of the channel shared within radio range; 0: unlimited
    queue: int = 32                   # messages a robot's queue holds waiting for the channel


class Sensing(_Strict, kw_only=True):
    rate: float = 25.0                # Hz
    position_noise: float = 0.0       # m, std
    heading_noise: float = 0.0        # rad, std
    proximity: float = 0.5            # m: a robot senses other robots this close (0: no sensor)


class Sequencing(_Strict, kw_only=True):
    threshold: float = 0.1            # eq. 11: switch when z_i falls below
    forgetting: float = 0.5           # eq. 11: k_z
    tolerance: float = 0.05           # m: within this of its point a robot's task is done
    confirm: bool = True              # also require hop-by-hop word that every known robot is done


class Placement(_Strict, kw_only=True):
    method: Literal["power", "moments", "gather"] = "power"   # eqs. 7-8, consensus on second moments,
                                      # or (with view = "team") computed from every robot's start
    candidates: int = 0               # 0: the paper's placement; K >= 2: the team picks the cheapest of
                                      # K turns of the agreed axis, shifted (agents/placement.py)
    rule: Literal["negotiate", "nearest", "optimal"] = "negotiate"   # roles: Algorithm 1; or the
                                      # baselines: nearest point, conflicts by id; a central planner
    view: Literal["neighbours", "team"] = "neighbours"   # whose positions a robot's Hungarian (and
                                      # its share of the candidates) uses: its radio neighbours' (the
                                      # paper's), or every robot's start, passed hop by hop on the board
    max_iterations: int = 30          # power iterations at most
    power_start: Literal["moments", "fixed"] = "moments"   # q(0) of the power method: the axis of
                                      # the second moments agreed with the centroid, or (1, 0)
    angle_tolerance: float = 1e-3     # rad: stop iterating once q moves less than this


class Control(_Strict, kw_only=True):
    k_c: float = 1.0                  # eq. 10 heading gain, k_c > 0
    length_scale: float = 1.0         # m: eq. 10 uses tanh(e / length_scale); 1 m is the paper's


POSE_PERIODS = 5.0     # pose periods: the default pose_timeout (0.2 s at 25 Hz; see Scenario.pose_timeout)


class Protocol(_Strict, kw_only=True):
    rate: float = 10.0                # Hz of State broadcasts while moving
    agree_rate: float = 20.0          # Hz of State broadcasts (consensus steps) while agreeing
    command_timeout: float = 0.5      # s: the world stops a robot it has not heard from
    pose_timeout: float | None = None  # s: a robot stops while its latest pose is older than this, or its
                                       # own loop runs this late; default POSE_PERIODS pose periods


class Formation(_Strict, kw_only=True):
    name: str
    points: list[list[float]] | None = None    # template, m, any origin/orientation
    offsets: list[list[float]] | None = None   # path frame (Section V): per role [along, lateral (left +)], m


class PathSpec(_Strict, kw_only=True):
    """[path]: coordinated path following (Section V, docs/design.md "Path following")."""

    kind: Literal["waypoints", "sine", "figure8"] = "waypoints"
    waypoints: list[list[float]] | None = None     # waypoints: a C² cubic spline through them, m
    amplitude: float = 0.5            # sine: m
    wavelength: float = 4.0           # sine: m
    length: float = 10.0              # sine: extent along its axis, m
    size: float = 1.5                 # figure8: half-width, m
    laps: float = 1.0                 # figure8: turns
    origin: list[float] = msgspec.field(default_factory=lambda: [0.0, 0.0])   # sine / figure8: start, m
    heading: float = 0.0              # sine / figure8: direction of the axis, rad
    speed: float = 0.1                # v_d, m/s along the path
    k1: float = 200.0                 # eqs. 13-17 (agents/pathfollow.py)
    k2: float = 0.5
    k3: float = 1.0
    k4: float = 2.0
    k5: float = 3.0
    k6: float = 1.0
    transition: float = 10.0          # s: a switch moves the offsets over this long
    hold: float = 20.0                # s: errors within tolerance this long = a robot's task done
    tolerance: float = 0.02           # m: distance and coordination errors counted as settled
    heading_tolerance: float = 0.087  # rad: heading error counted as settled (5 deg)
    schedule: list[float] | None = None   # s after the start at which each formation is complete
                                          # (instead of eq. 11 + the board)


class Fault(_Strict, kw_only=True):
    """Something that happens to the run (issue: stress scenarios)."""

    at: float                                      # s of sim time
    kind: Literal["partition", "crash", "restart", "stall"]
    until: float | None = None                     # partition: healed at this time; stall: continued then
    robot: int | None = None                       # crash / restart / stall: which robot
    groups: list[list[int]] | None = None          # partition: links between groups are cut


class RosTopic(_Strict, kw_only=True):
    topic: str                        # relative to the robot's namespace, or absolute ("/...")
    type: str                         # "pkg/msg/Type" (transport/rmw.py, TYPES)


class Ros2(_Strict, kw_only=True):
    """[ros2]: a robot's pose source and command sink as ROS 2 topics (transport/ros2.py,
    docs/ros2.md), over Zenoh with rmw_zenoh's conventions."""

    domain_id: int = 0                # ROS_DOMAIN_ID
    namespace: str = "/robot{id}"     # each robot's namespace, "{id}" its robot id
    pose: RosTopic = msgspec.field(default_factory=lambda: RosTopic(topic="odom", type="nav_msgs/msg/Odometry"))
    cmd: RosTopic = msgspec.field(default_factory=lambda: RosTopic(topic="cmd_vel",
                                                                   type="geometry_msgs/msg/TwistStamped"))
    frame_id: str = "odom"            # the header frame of the commands we send (TwistStamped)
    router: str = "tcp/127.0.0.1:7447"   # the rmw_zenohd endpoint the ROS 2 side is reached at
    distro: Literal["humble", "jazzy", "kilted"] = "jazzy"   # humble: no type hashes in the keys
    origin: Literal["start", "world"] | None = None   # where a pose's (0, 0, 0) is: the robot's start
                                      # in the scenario (odometry) or the world's origin (motion
                                      # capture); default "start" for Odometry, "world" for PoseStamped
    radio: Literal["range", "all"] = "range"   # the recorder's topology: radio.range over the poses,
                                      # or every robot in range (the real radio is the filter)
    command_timeout: float = 0.5      # s: the emulator's robot stops when its cmd_vel is this silent

    @property
    def pose_origin(self) -> str:
        if self.origin is not None:
            return self.origin
        return "start" if self.pose.type == "nav_msgs/msg/Odometry" else "world"


class Scenario(_Strict, kw_only=True):
    name: str
    seed: int = 0
    duration: float = 600.0           # s of sim time allowed
    team: str = "team"
    robots: Robots
    radio: Radio = msgspec.field(default_factory=Radio)
    network: Network = msgspec.field(default_factory=Network)
    sensing: Sensing = msgspec.field(default_factory=Sensing)
    sequencing: Sequencing = msgspec.field(default_factory=Sequencing)
    placement: Placement = msgspec.field(default_factory=Placement)
    control: Control = msgspec.field(default_factory=Control)
    protocol: Protocol = msgspec.field(default_factory=Protocol)
    formations: list[Formation]
    faults: list[Fault] = msgspec.field(default_factory=list)
    path: PathSpec | None = None      # present: a path-following scenario (offsets, not points)
    ros2: Ros2 | None = None          # present: the robots' pose and commands as ROS 2 topics (--ros2)

    @property
    def omega_max(self) -> float:
        if self.robots.omega_max is not None:
            return self.robots.omega_max
        return self.control.k_c * math.pi + self.robots.v_max / 2.0

    @property
    def pose_timeout(self) -> float:
        """s: how old a robot's view of itself may get before it stops (agents/freshness.py),
        and twice the lag at which the world reports that it falls behind (world/overload.py).
        Default POSE_PERIODS pose periods: at 25 Hz, 0.2 s, in which a robot at v_max = 0.2 m/s
        drives 4 cm (a third of its diameter) on an old pose."""
        if self.protocol.pose_timeout is not None:
            return self.protocol.pose_timeout
        return POSE_PERIODS / self.sensing.rate
