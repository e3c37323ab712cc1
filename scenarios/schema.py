"""The scenario schema (DESIGN.md, "Scenario file"): strict msgspec Structs, SI units.

Unknown keys and wrong types are rejected by msgspec; ``scenarios.load`` turns those
errors and the semantic checks below into one line naming the file, the key and what was
expected.  Sections beyond DESIGN.md's (``[placement]``, ``[control]``, ``[protocol]``)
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
    loss: float = 0.0                 # probability
    duplicate: float = 0.0            # probability


class Sensing(_Strict, kw_only=True):
    rate: float = 25.0                # Hz
    position_noise: float = 0.0       # m, std
    heading_noise: float = 0.0        # rad, std


class Sequencing(_Strict, kw_only=True):
    threshold: float = 0.1            # eq. 11: switch when z_i falls below
    forgetting: float = 0.5           # eq. 11: k_z
    tolerance: float = 0.05           # m: within this of its point a robot's task is done
    confirm: bool = True              # also require hop-by-hop word that every known robot is done


class Placement(_Strict, kw_only=True):
    method: Literal["power", "moments"] = "power"   # eqs. 7-8, or consensus on second moments
    max_iterations: int = 12          # power iterations at most
    angle_tolerance: float = 1e-3     # rad: stop iterating once q moves less than this


class Control(_Strict, kw_only=True):
    k_c: float = 1.0                  # eq. 10 heading gain, k_c > 0
    length_scale: float = 1.0         # m: eq. 10 uses tanh(e / length_scale); 1 m is the paper's


class Protocol(_Strict, kw_only=True):
    rate: float = 10.0                # Hz of State broadcasts while moving
    agree_rate: float = 20.0          # Hz of State broadcasts (consensus steps) while agreeing
    command_timeout: float = 0.5      # s: the world stops a robot it has not heard from


class Formation(_Strict, kw_only=True):
    name: str
    points: list[list[float]] | None = None    # template, m, any origin/orientation
    offsets: list[list[float]] | None = None   # path frame (Section V), reserved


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

    @property
    def omega_max(self) -> float:
        if self.robots.omega_max is not None:
            return self.robots.omega_max
        return self.control.k_c * math.pi + self.robots.v_max / 2.0
