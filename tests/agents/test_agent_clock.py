"""Clocks: the step schedule, the virtual-time loop, and the real timerfd clock (briefly)."""

import asyncio
import time

import pytest

from etswarm.agents.runtime.clock import (
    LoopClock,
    StepSchedule,
    TimerfdClock,
    VirtualTimeLoop,
    real_clock,
    timerfd_available,
)


def test_schedule():
    s = StepSchedule(1_000, 2_000_000.0, 0.5)
    assert s.tick(0) == 1_000 and s.tick(3) == 6_001_000
    assert s.deadline(3) == 7_001_000
    assert StepSchedule(0, 1e6).deadline(4) == StepSchedule(0, 1e6).tick(5)
    with pytest.raises(ValueError, match="window"):
        StepSchedule(0, 1e6, 0.0)
    with pytest.raises(ValueError, match="period"):
        StepSchedule(0, 0.0)


def test_virtual_loop_jumps_and_is_exact():
    async def main():
        c = LoopClock()
        t0 = c.now_ns()
        woke = [await c.wait_until(t0 + k * 10**9) - t0 for k in range(1, 4)]
        return woke, c.unix_now_ns() == c.now_ns(), c.from_unix(123) == 123

    t = time.perf_counter()
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        woke, same, mapped = r.run(main())
    assert woke == [10**9, 2 * 10**9, 3 * 10**9]  # 3 virtual seconds ...
    assert time.perf_counter() - t < 1.0            # ... in no real time
    assert same and mapped


def test_virtual_loop_refuses_to_block_forever():
    async def main():
        await asyncio.get_running_loop().create_future()

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r, \
            pytest.raises(RuntimeError, match="block forever"):
        r.run(main())


@pytest.mark.skipif(not timerfd_available(), reason="timerfd is Linux only")
def test_timerfd_clock_wakes_at_absolute_instants():
    async def main():
        c = TimerfdClock()
        try:
            t0 = c.now_ns() + 5_000_000
            late = []
            for k in range(20):
                t = t0 + k * 2_000_000
                late.append(await c.wait_until(t) - t)
            past = await c.wait_until(c.now_ns() - 10**9)  # in the past: returns at once
            return late, past, c.overruns
        finally:
            c.close()

    late, past, overruns = asyncio.run(main())
    # never early, a wake-up in the past returns at once, no timer overrun; how late it wakes is
    # the machine's scheduling (`make bench`: "tick jitter p50/p99" of the swarm rows); a loaded
    # machine (the suite on 2 cores) wakes it 10 ms late at times, so only a gross bound here
    assert min(late) >= 0
    assert sorted(late)[10] < 200_000_000
    assert past > 0 and overruns == 0


@pytest.mark.skipif(not timerfd_available(), reason="timerfd is Linux only")
def test_timerfd_unix_mapping():
    async def main():
        c = TimerfdClock()
        try:
            u = time.time_ns() + 50_000_000
            return c.from_unix(u) - time.monotonic_ns()
        finally:
            c.close()

    ahead = asyncio.run(main())
    assert 40_000_000 < ahead < 60_000_000


def test_real_clock_freezes_the_set_up_heap():
    import gc

    async def main():
        c = real_clock()
        c.close()

    before = gc.get_freeze_count()
    try:
        asyncio.run(main())
        assert gc.get_freeze_count() > before > -1
    finally:
        gc.unfreeze()


@pytest.mark.skipif(not timerfd_available(), reason="timerfd is Linux only")
def test_libc_is_loaded_by_name_not_by_ldconfig():
    from etswarm.agents.runtime import clock

    assert clock._LIBC is not None and clock._LIBC._name == "libc.so.6"
