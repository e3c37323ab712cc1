"""How far the world's fixed-step loop falls behind its clock: no bus, no clock.

The world wakes on a grid of due times (world/world.py).  On a wall clock (Zenoh runs,
``--speed K``) an overloaded machine wakes it late: poses go out late and far apart, the
robots drive on old ones, and contacts are checked late.  At every wake-up the world
hands ``observe`` the lag — how late it woke against the due time of the step it woke
for, in sim seconds (K times the wall-clock lateness).  On the virtual clock of
in-process runs every step wakes at its due time, so the lag is zero by construction.

An episode of overload begins when the lag exceeds ``threshold`` and ends at the first
wake-up back within half of it (the hysteresis keeps a lag hovering at the threshold
from counting as many episodes).  The world sets the threshold to half the robots'
``pose_timeout`` (scenarios/schema.py, ``Scenario.pose_timeout``: 0.2 s at 25 Hz, so
0.1 s): it reports falling behind before its lag alone makes robots stop for want of a
fresh pose (agents/freshness.py).
"""

from __future__ import annotations

Event = tuple[str, dict[str, float]]        # a trace event: its kind and data


class Overload:
    """The lag's record over a run: ``max_lag``, ``time_behind`` (sim seconds spent in
    episodes), ``episodes``, and whether one is under way (``behind_since``)."""

    __slots__ = ("threshold", "max_lag", "time_behind", "episodes", "behind_since", "worst")

    def __init__(self, threshold: float) -> None:
        self.threshold = threshold
        self.max_lag = 0.0
        self.time_behind = 0.0
        self.episodes = 0
        self.behind_since: float | None = None     # sim time the current episode began
        self.worst = 0.0                           # the current episode's largest lag

    def observe(self, t: float, lag: float) -> Event | None:
        """A wake-up at sim time ``t``, ``lag`` s after its due time.  The trace event it
        makes, if any: ``overload`` (an episode begins; ``lag``) or ``overload_end`` (it
        ends: its largest lag ``max_lag`` and its length ``behind``, s)."""
        if lag > self.max_lag:
            self.max_lag = lag
        if self.behind_since is None:
            if lag > self.threshold:
                self.behind_since, self.worst = t, lag
                self.episodes += 1
                return "overload", {"lag": round(lag, 6)}
            return None
        self.worst = max(self.worst, lag)
        return self.end(t) if lag < 0.5 * self.threshold else None

    def end(self, t: float) -> Event | None:
        """Close the episode under way, if any, at ``t`` (the lag is back, or the run ends)."""
        if self.behind_since is None:
            return None
        length = max(0.0, t - self.behind_since)
        self.time_behind += length
        self.behind_since = None
        return "overload_end", {"max_lag": round(self.worst, 6), "behind": round(length, 6)}

    def advice(self, lag: float, speed: float) -> str:
        """The line for the operator, at the first episode."""
        return (f"formation world: falling behind the clock: a step ran {lag:.3g} s late (sim time; "
                f"{lag / speed:.3g} s of wall time at --speed {speed:g}); lower --speed, or spread the robots "
                "over more processes or machines")

    def summary(self) -> dict[str, float | int]:
        """summary.json's ``overload`` lag fields (docs/design.md, "Running")."""
        return {"lag_threshold_s": round(self.threshold, 6), "max_lag_s": round(self.max_lag, 6),
                "time_behind_s": round(self.time_behind, 6), "events": self.episodes}
