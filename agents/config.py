"""What a robot is told before it starts: the mission and its own limits — not N."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RobotConfig:
    team: str
    formations: tuple[tuple[str, tuple[tuple[float, float], ...]], ...]   # (name, template points)
    diameter: float = 0.12          # m
    v_max: float = 0.2              # m/s, gamma of eq. 10
    omega_max: float = 3.24         # rad/s
    tolerance: float = 0.05         # m: task done within this of the point
    threshold: float = 0.1          # eq. 11 switch threshold
    k_z: float = 0.5                # eq. 11 forgetting factor
    confirm: bool = True            # switch also needs word that every known robot is done
    method: str = "power"           # placement: "power" (eqs. 7-8), "moments" or "gather" (team view)
    max_iterations: int = 30        # power iterations at most
    candidates: int = 0             # placement: 0 = the paper's; K = best of K turns (agents/placement.py)
    rule: str = "negotiate"         # roles: "negotiate" (Algorithm 1), "nearest" (baseline), "optimal"
                                    # (baseline: a central planner's placement and roles, in-process only)
    view: str = "neighbours"        # the Hungarian's view: radio neighbours (the paper's) or "team":
                                    # every robot's start position, from the board (agents/robot.py)
    angle_tolerance: float = 1e-3   # rad
    k_c: float = 1.0                # eq. 10
    length_scale: float = 1.0       # m, eq. 10's tanh(e / L)
    rate: float = 10.0              # Hz of broadcasts while moving
    agree_rate: float = 20.0        # Hz of broadcasts while agreeing
    peer_timeout: float = 1.0       # s: a neighbour not heard for this long is not counted
    proximity: float = 0.5          # m: range of the proximity sensor (0: none); radio-reported
                                    # robots within it are left to the sensor
    command_refresh: float = 0.2    # s: an unchanged command is repeated this often (world timeout 0.5 s)
    stale_after: float = 4.0        # s: a robot whose board line has not advanced for this long
                                    # (it beats once a second) is no longer waited for

    @property
    def clearance(self) -> float:
        """How far a robot without a role keeps from every target point, m."""
        return 2.5 * self.diameter
