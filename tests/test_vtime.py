"""The virtual-time event loop (transport/vtime.py)."""

from __future__ import annotations

import asyncio
import random

import pytest

from formation.transport import vtime


def test_sleeps_advance_virtual_time_exactly() -> None:
    async def main() -> list[float]:
        loop = asyncio.get_running_loop()
        seen = [loop.time()]
        for d in (1.5, 2.25, 0.125, 1000.0):
            await asyncio.sleep(d)
            seen.append(loop.time())
        return seen

    assert vtime.run(main()) == [0.0, 1.5, 3.75, 3.875, 1003.875]


def test_start_time() -> None:
    async def main() -> float:
        await asyncio.sleep(2.0)
        return asyncio.get_running_loop().time()

    assert vtime.run(main(), start=100.0) == 102.0


def test_a_long_experiment_needs_no_waiting() -> None:
    """Hours of sim time in 1 s ticks: only possible if the clock jumps."""
    async def main() -> float:
        for _ in range(10_000):
            await asyncio.sleep(1.0)
        return asyncio.get_running_loop().time()

    assert vtime.run(main()) == 10_000.0


def test_timeouts_fire_at_their_virtual_deadline() -> None:
    async def main() -> float:
        loop = asyncio.get_running_loop()
        with pytest.raises(TimeoutError):
            await asyncio.wait_for(asyncio.sleep(10.0), timeout=3.0)
        return loop.time()

    assert vtime.run(main()) == 3.0


def trace_of_many_tasks(seed: int) -> list[tuple[float, int, int]]:
    async def worker(i: int, rng: random.Random, out: list[tuple[float, int, int]]) -> None:
        loop = asyncio.get_running_loop()
        for k in range(20):
            await asyncio.sleep(rng.choice([0.0, 0.01, 0.05, 0.1, rng.random()]))
            out.append((loop.time(), i, k))

    async def main() -> list[tuple[float, int, int]]:
        rng = random.Random(seed)
        out: list[tuple[float, int, int]] = []
        await asyncio.gather(*(worker(i, random.Random(rng.random()), out) for i in range(40)))
        return out

    return vtime.run(main())


def test_many_tasks_give_one_trace() -> None:
    first = trace_of_many_tasks(1)
    assert len(first) == 40 * 20
    for _ in range(3):
        assert trace_of_many_tasks(1) == first
    times = [t for t, _, _ in first]
    assert times == sorted(times)                 # the clock never goes back
    assert trace_of_many_tasks(2) != first


def test_deadlock_raises_instead_of_hanging() -> None:
    async def main() -> None:
        await asyncio.get_running_loop().create_future()    # nobody will ever set it

    with pytest.raises(RuntimeError, match="deadlock"):
        vtime.run(main())


def test_deadlock_between_tasks_raises() -> None:
    async def main() -> None:
        a, b = asyncio.Event(), asyncio.Event()

        async def one() -> None:
            await a.wait()
            b.set()

        async def two() -> None:
            await b.wait()
            a.set()

        await asyncio.gather(one(), two())

    with pytest.raises(RuntimeError, match="deadlock"):
        vtime.run(main())


def test_run_leaves_no_loop_behind() -> None:
    async def main() -> asyncio.AbstractEventLoop:
        return asyncio.get_running_loop()

    loop = vtime.run(main())
    assert isinstance(loop, vtime.VirtualClockLoop)
    assert loop.is_closed()
    with pytest.raises(RuntimeError):
        asyncio.get_running_loop()
