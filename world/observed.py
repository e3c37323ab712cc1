"""The world of a run on real robots, or on their emulator: it moves no body, it watches them.

``Recorder`` is the physics process with the physics taken out.  The bodies are where
their pose topics last said (``observe``, fed by tools/launch/ros2.py from every robot's
topic, in the world's frame), and everything else is the world's own (world/world.py):
the trace's frames and events, contacts (closest approach between two observations,
as if each body had moved straight between them), ``silent`` robots (their commands,
which the agents also send to our command key), completion judged from the robots'
reports, summary.json.  So ``formation plot``, ``animate``, ``export`` and ``verify`` work
on a real run as on a simulated one.

The robots read their own pose topics (transport/ros2_robot.py), so the recorder sends
no poses.  It sends the radio topology as the world does: radio.range over the observed
poses, or — when the real radio is the filter (``[ros2] radio = "all"``) — every robot in
range of every other, and the robots' own radio decides what arrives.
"""

from __future__ import annotations

from formation.world.world import World


class Recorder(World):
    def __init__(self, *args, all_in_range: bool = False, **kw) -> None:
        super().__init__(*args, **kw)
        self._obs = self.poses.copy()
        self.all_in_range = all_in_range
        self.observations = 0

    def observe(self, i: int, x: float, y: float, theta: float) -> None:
        """Robot i's body is at (x, y, theta) now (the world's frame)."""
        if 0 <= i < self.n:
            self._obs[i] = (x, y, theta)
            self.observations += 1

    def _advance(self, now: float) -> None:
        if now > self._t:
            self._place(self._obs.copy(), now, self.poses[:, :2])

    def position_at(self, i: int, now: float) -> tuple[float, float]:
        return float(self._obs[i, 0]), float(self._obs[i, 1])

    def _sense(self, now: float) -> None:
        """Nothing: each robot reads its own pose topic."""

    def _neighbour_lists(self) -> list[list[int]]:
        if self.all_in_range:
            return [[j for j in range(self.n) if j != i] for i in range(self.n)]
        return super()._neighbour_lists()

    def _header(self) -> dict:
        return {**super()._header(), "observed": True}

