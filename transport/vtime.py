"""A virtual-time event loop for in-process runs.

``time()`` returns a virtual clock.  When no callback is ready, the clock jumps to the
next timer instead of sleeping.  So sleep-driven actors run as fast as the CPU allows,
and the same program gives the same interleaving — hence the same trace — every run.

The loop keeps its own timer heap of ``(when, seq, handle)`` tuples: compared in C,
where asyncio's heap of ``TimerHandle`` objects compares them with a Python ``__lt__``
(tens of calls per timer in a run with hundreds of messages in flight); timers due at
the same instant fire in the order they were set.  ``post_at`` sets a timer without a
handle, for the in-memory bus's many deliveries.  Its iteration is asyncio's
``_run_once`` without the wait for I/O: the selector (the loop's self-pipe, nothing
else in a virtual-time run) is polled only every few hundred jumps of the clock, and
before reporting a deadlock; and when all that is left to do is the bus's next
delivery, one iteration goes on to it without returning to ``run_forever``.

Not for runs with real I/O from other threads (Zenoh): the loop cannot see those.
"""

from __future__ import annotations

import asyncio
import gc
import heapq
import selectors
from asyncio import events
from collections.abc import Callable

_POLL_EVERY = 256           # jumps of the clock between two polls of the selector
_MAX_JUMP = 24 * 3600.0     # asyncio's MAXIMUM_SELECT_TIMEOUT: the longest single jump
_MIN_CANCELLED = 100        # asyncio's rule for purging cancelled timers from the heap
_CANCELLED_FRACTION = 0.5


class _VirtualSelector(selectors.DefaultSelector):
    """Never blocks: a select with a timeout is a poll (virtual time does not wait)."""

    def select(self, timeout: float | None = None):  # type: ignore[override]
        return super().select(0)


class VirtualClockLoop(asyncio.SelectorEventLoop):
    def __init__(self, start: float = 0.0) -> None:
        super().__init__(selector=_VirtualSelector())
        self._now = float(start)
        # Timers whose deadline is within the resolution fire together; keep it tiny and
        # independent of the host's clock.
        self._clock_resolution = 1e-9
        self._timers: list[tuple[float, int, events.TimerHandle]] = []
        self._timer_seq = 0
        self._jumps = 0

    def time(self) -> float:
        return self._now

    def call_at(self, when, callback, *args, context=None):  # type: ignore[override]
        if when is None:
            raise TypeError("when cannot be None")
        self._check_closed()
        if self._debug:
            self._check_thread()
            self._check_callback(callback, "call_at")
        timer = events.TimerHandle(when, callback, args, self, context)
        if timer._source_traceback:
            del timer._source_traceback[-1]
        self._timer_seq += 1
        heapq.heappush(self._timers, (when, self._timer_seq, timer))
        timer._scheduled = True
        return timer

    def post_at(self, when: float, callback: Callable[..., object], *args: object) -> None:
        """``call_at`` without a handle: for the in-memory bus's deliveries (one per
        message), which are never cancelled and need no context of their own."""
        self._timer_seq += 1
        heapq.heappush(self._timers, (when, self._timer_seq, None, callback, args))

    def close(self) -> None:
        super().close()
        self._timers.clear()

    def _purge_cancelled(self) -> None:
        timers = self._timers
        if len(timers) > _MIN_CANCELLED and self._timer_cancelled_count / len(timers) > _CANCELLED_FRACTION:
            keep = []
            for entry in timers:
                if entry[2] is not None and entry[2]._cancelled:
                    entry[2]._scheduled = False
                else:
                    keep.append(entry)
            heapq.heapify(keep)
            self._timers = keep
            self._timer_cancelled_count = 0
            return
        while timers and timers[0][2] is not None and timers[0][2]._cancelled:
            self._timer_cancelled_count -= 1
            heapq.heappop(timers)[2]._scheduled = False

    def _poll(self) -> None:
        self._process_events(self._selector.select(0))

    def _take_due(self, timers: list, ready) -> None:
        """Move the timers due now (within the resolution) to the ready queue, in order."""
        end = self._now + self._clock_resolution
        while timers and timers[0][0] < end:
            entry = heapq.heappop(timers)
            handle = entry[2]
            if handle is None:
                ready.append(entry)               # posted: run as is
            else:
                handle._scheduled = False
                ready.append(handle)

    def _run_once(self) -> None:
        if self._timer_cancelled_count:
            self._purge_cancelled()
        timers, ready = self._timers, self._ready
        if not ready and not self._stopping:
            # nothing to run now: jump the clock to the next timer (asyncio would wait
            # for I/O until then)
            self._jumps += 1
            if self._jumps % _POLL_EVERY == 0 or not timers:
                self._poll()
            if not ready:
                if not timers:
                    # Nothing scheduled and nothing ready: every task waits forever.  In
                    # virtual time nothing can ever wake them, so fail loudly.
                    raise RuntimeError("virtual clock: every task is blocked with no timer pending (deadlock)")
                # the same arithmetic as asyncio's select timeout, so the clock reads the
                # same floats as it always has
                self._now += min(max(0.0, timers[0][0] - self._now), _MAX_JUMP)
        self._take_due(timers, ready)
        while True:
            # run what is ready now; callbacks scheduled by these run on the next iteration
            popleft = ready.popleft
            for _ in range(len(ready)):
                handle = popleft()
                if type(handle) is tuple:
                    try:                            # a posted callback (post_at): as Handle._run
                        handle[3](*handle[4])
                    except (SystemExit, KeyboardInterrupt):
                        raise
                    except BaseException as exc:
                        self.call_exception_handler({"message": f"Exception in callback {handle[3]!r}",
                                                     "exception": exc})
                elif not handle._cancelled:
                    handle._run()
            # Nothing became ready and the next timer is one of the bus's deliveries: jump to
            # it here rather than in the next iteration — the same steps, without the round
            # trip through run_forever (most of a large run is such deliveries, one by one).
            if ready or self._stopping or not timers or timers[0][2] is not None:
                return
            self._jumps += 1
            if self._jumps % _POLL_EVERY == 0:
                self._poll()
                if ready:
                    return
            self._now += min(max(0.0, timers[0][0] - self._now), _MAX_JUMP)
            self._take_due(timers, ready)


# A run allocates millions of short-lived objects (messages, timers) and makes hardly any
# reference cycles; the collector's default of a pass every 700 allocations spends a
# tenth of a large run walking them.  Collect less often while a run lasts.
_GC_THRESHOLD = (50_000, 20, 100)


def run_on(loop: asyncio.AbstractEventLoop, coro):
    """Run a coroutine to completion on ``loop`` (as asyncio.run does, for a loop of our
    own clock): async generators and the default executor shut down, the loop closed."""
    try:
        asyncio.set_event_loop(loop)
        return loop.run_until_complete(coro)
    finally:
        try:
            loop.run_until_complete(loop.shutdown_asyncgens())
            loop.run_until_complete(loop.shutdown_default_executor())
        finally:
            asyncio.set_event_loop(None)
            loop.close()


def run(coro, start: float = 0.0):
    """Run a coroutine to completion on a fresh virtual-time loop."""
    gc_was = gc.get_threshold()
    gc.set_threshold(*(max(a, b) for a, b in zip(_GC_THRESHOLD, gc_was)))
    try:
        return run_on(VirtualClockLoop(start), coro)
    finally:
        gc.set_threshold(*gc_was)
