"""What a robot is told before it starts: the mission and its own limits — not N.

``TeamConfig`` holds what both robots take (the team layer: agents/actor.py,
agents/team.py); ``RobotConfig`` adds the formation-switching robot's (agents/robot.py),
``PathConfig`` the path follower's (agents/path_robot.py).  Built from a scenario in one
place: tools/launch/run.py, ``agent_config``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from formation.agents.pathfollow import Gains
from formation.scenarios.path import Path


@dataclass(frozen=True, kw_only=True)
class TeamConfig:
    team: str
    formations: tuple[tuple[str, tuple[tuple[float, float], ...]], ...]   # (name, a point per role)
    diameter: float = 0.12          # m
    v_max: float = 0.2              # m/s, gamma of eq. 10
    omega_max: float = 3.24         # rad/s
    tolerance: float = 0.05         # m: task done within this of the point
    threshold: float = 0.1          # eq. 11 switch threshold
    k_z: float = 0.5                # eq. 11 forgetting factor
    confirm: bool = True            # switch also needs word that every known robot is done
    rate: float = 10.0              # Hz of broadcasts (while moving)
    peer_timeout: float = 1.0       # s: a neighbour not heard for this long is not counted
    command_refresh: float = 0.2    # s: an unchanged command is repeated this often (at most 0.4 of the
                                    # world's command timeout: tools/launch/run.py, agent_config)
    stale_after: float = 4.0        # s: a robot whose board line has not advanced for this long
                                    # (it beats once a second) is no longer waited for
    pose_timeout: float = 0.2       # s: a pose this old, or my loop this late, halts me until fresh
                                    # poses come in (agents/freshness.py; five pose periods at 25 Hz)


@dataclass(frozen=True, kw_only=True)
class RobotConfig(TeamConfig):
    """The formation-switching robot: ``formations`` holds each formation's template points."""

    method: str = "power"           # placement: "power" (eqs. 7-8), "moments" or "gather" (team view)
    max_iterations: int = 30        # power iterations at most
    power_start: str = "moments"    # the power method's q(0): "moments" (agents/agreement.py) or "fixed"
    candidates: int = 0             # placement: 0 = the paper's; K = best of K turns (agents/placement.py)
    rule: str = "negotiate"         # roles: "negotiate" (Algorithm 1), "nearest" (baseline), "optimal"
                                    # (baseline: a central planner's placement and roles, in-process only)
    view: str = "neighbours"        # the Hungarian's view: radio neighbours (the paper's) or "team":
                                    # every robot's start position, from the board (agents/agreement.py)
    angle_tolerance: float = 1e-3   # rad
    k_c: float = 1.0                # eq. 10
    length_scale: float = 1.0       # m, eq. 10's tanh(e / L)
    agree_rate: float = 20.0        # Hz of broadcasts while agreeing
    proximity: float = 0.5          # m: range of the proximity sensor (0: none); radio-reported
                                    # robots within it are left to the sensor

    @property
    def clearance(self) -> float:
        """How far a robot without a role keeps from every target point, m."""
        return 2.5 * self.diameter


@dataclass(frozen=True, kw_only=True)
class PathConfig(TeamConfig):
    """The path-following robot: ``formations`` holds each formation's (along, lateral)
    offset per role, m."""

    path: Path
    speed: float = 0.1                  # v_d, m/s along the path
    gains: Gains = field(default_factory=Gains)
    transition: float = 10.0            # s: offsets move to the next formation's over this time
    hold: float = 20.0                  # s: errors within tolerance this long = task done
    schedule: tuple[float, ...] | None = None   # s after the start at which formation k is complete
    heading_tolerance: float = 0.087    # rad (5 deg); ``tolerance`` here is [path] tolerance's
    command_refresh: float = 0.0        # every observation's command goes out (the law's changes at each)

    @property
    def reach(self) -> float:
        """Neighbours closer than this to a robot's reference point push it away, m."""
        return 1.6 * self.diameter
