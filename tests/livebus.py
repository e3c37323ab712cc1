"""Helpers for the tests that talk over real sessions (zenoh, processes): bounded waits
(a condition holds within the bound, or the test fails saying what it waited for), a pair
of connected zenoh sessions, and a barrier for subscriptions to reach the other side."""

from __future__ import annotations

import asyncio
import contextlib
import itertools
from collections.abc import AsyncIterator, Callable

from formation.tools.launch.spawn import free_port
from formation.transport.bus import Bus, Inbox
from formation.transport.zenoh import ZenohBus, ZenohOptions, open_session

BOUND = 5.0          # s: failure bound of every wait (never reached by a passing test)

_probe_ids = itertools.count()


async def wait_until(cond: Callable[[], bool], what: str, bound: float = BOUND) -> None:
    loop = asyncio.get_running_loop()
    deadline = loop.time() + bound
    while not cond():
        if loop.time() > deadline:
            raise AssertionError(f"not within {bound} s: {what}")
        await asyncio.sleep(0.002)


async def sync(pub: Bus, sub: Bus, prefix: str = "formation/sync") -> None:
    """Return once ``pub``'s session knows every subscription declared on ``sub`` so far:
    declarations travel in order on the one link, so a probe subscribed now and heard
    means the earlier ones arrived too.  ``prefix``: where the probe may travel (an ACL)."""
    if pub is sub:
        return
    k = f"{prefix}/{next(_probe_ids)}"
    probe = Inbox()
    s = sub.subscribe(k, probe)
    try:
        loop = asyncio.get_running_loop()
        deadline = loop.time() + BOUND
        while not len(probe):
            if loop.time() > deadline:
                raise AssertionError(f"probe {k} not delivered within {BOUND} s")
            pub.publish(k, b"probe")
            await asyncio.sleep(0.01)
    finally:
        s.close()


@contextlib.asynccontextmanager
async def zenoh_pair() -> AsyncIterator[tuple[ZenohBus, ZenohBus]]:
    """Two sessions in this process, B connected to A on loopback; both closed on exit."""
    loop = asyncio.get_running_loop()
    port = free_port()
    async with contextlib.AsyncExitStack() as stack:
        a = ZenohBus(await loop.run_in_executor(None, open_session, ZenohOptions(
            mode="peer", listen=[f"tcp/127.0.0.1:{port}"], multicast=False)), loop)
        stack.push_async_callback(a.close)
        b = ZenohBus(await loop.run_in_executor(None, open_session, ZenohOptions(
            mode="peer", connect=[f"tcp/127.0.0.1:{port}"], listen=["tcp/127.0.0.1:0"], multicast=False)), loop)
        stack.push_async_callback(b.close)
        await wait_until(lambda: a.peers() >= 1 and b.peers() >= 1, "the two zenoh sessions see each other")
        yield a, b
