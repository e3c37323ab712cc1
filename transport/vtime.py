"""A virtual-time event loop for in-process runs.

``time()`` returns a virtual clock.  When no callback is ready, the selector is polled
without blocking and, if nothing arrived, the clock jumps by the loop's timeout to the
next timer instead of sleeping.  So sleep-driven actors run as fast as the CPU allows,
and the same program gives the same interleaving — hence the same trace — every run.

Not for runs with real I/O from other threads (Zenoh): the loop cannot see those.
"""

from __future__ import annotations

import asyncio
import selectors


class _VirtualSelector(selectors.DefaultSelector):
    def __init__(self) -> None:
        super().__init__()
        self.loop: VirtualClockLoop | None = None

    def select(self, timeout: float | None = None):  # type: ignore[override]
        if timeout == 0:
            # callbacks are ready: run them first.  Nothing else can be pending here but
            # the loop's own self-pipe, which is polled before every jump of the clock.
            return []
        events = super().select(0)
        if events:
            return events
        loop = self.loop
        assert loop is not None
        if timeout is None:
            # Nothing scheduled and nothing ready: every task waits forever.  In virtual
            # time nothing can ever wake them, so fail loudly instead of hanging.
            raise RuntimeError("virtual clock: every task is blocked with no timer pending (deadlock)")
        loop._now += timeout
        return events


class VirtualClockLoop(asyncio.SelectorEventLoop):
    def __init__(self, start: float = 0.0) -> None:
        sel = _VirtualSelector()
        super().__init__(selector=sel)
        sel.loop = self
        self._now = float(start)
        # Timers whose deadline is within the resolution fire together; keep it tiny and
        # independent of the host's clock.
        self._clock_resolution = 1e-9

    def time(self) -> float:
        return self._now


def run(coro, start: float = 0.0):
    """Run a coroutine to completion on a fresh virtual-time loop."""
    loop = VirtualClockLoop(start)
    try:
        asyncio.set_event_loop(loop)
        return loop.run_until_complete(coro)
    finally:
        try:
            loop.run_until_complete(loop.shutdown_asyncgens())
        finally:
            asyncio.set_event_loop(None)
            loop.close()
