"""The wall-clock event loop of multi-process runs, optionally K times faster.

``time()`` is ``speed`` times the wall clock (monotonic, aligned to the epoch at start),
so every process of a run — on one host or several with synchronised clocks — reads
comparable times, and a K-times-faster run sleeps 1/K of the real time.  The robots and
the world are the same code as in-process; only this loop differs from the virtual one.
"""

from __future__ import annotations

import asyncio
import selectors
import time


class _ScaledSelector(selectors.DefaultSelector):
    def __init__(self, speed: float) -> None:
        super().__init__()
        self.speed = speed

    def select(self, timeout: float | None = None):  # type: ignore[override]
        if timeout is not None and timeout > 0:
            timeout = timeout / self.speed
        return super().select(timeout)


class ScaledClockLoop(asyncio.SelectorEventLoop):
    def __init__(self, speed: float = 1.0) -> None:
        if not speed > 0:
            raise ValueError("speed must be positive")
        super().__init__(selector=_ScaledSelector(speed))
        self.speed = float(speed)
        self._m0 = time.monotonic()
        self._w0 = time.time()

    def time(self) -> float:
        return self.speed * (self._w0 + (time.monotonic() - self._m0))


def run(coro, speed: float = 1.0):
    """Run a coroutine to completion on a fresh wall-clock loop running ``speed`` x."""
    from formation.transport.vtime import run_on

    return run_on(ScaledClockLoop(speed), coro)
