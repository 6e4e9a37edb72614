"""The two waits every process of a swarm needs: a graceful stop on signals, and "the first of".

:func:`run_until_signal` is ``asyncio.run`` where SIGINT and SIGTERM cancel the main task, so an
agent and the runner turn a signal into the same clean shutdown (every ``finally`` runs:
sessions closed, traces written, children ended). :func:`wait_first` waits for the first of
several events (the runner's start, its stop, its disappearance), with a timeout.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

__all__ = ["run_until_signal", "wait_first"]

T = TypeVar("T")


def run_until_signal(main: Callable[[], Awaitable[T]]) -> tuple[T | None, int | None]:
    """Run ``main()`` in a new event loop; ``(result, None)``, or ``(None, signum)`` when a
    SIGINT/SIGTERM cancelled it — or ``(result, signum)`` when ``main`` caught that cancellation
    and still returned (the runner does: it returns a partial run)."""
    received: list[int] = []

    async def guarded() -> T:
        task = asyncio.current_task()
        assert task is not None
        loop = asyncio.get_running_loop()

        def on_signal(sig: int) -> None:
            received.append(sig)
            task.cancel()

        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, on_signal, sig)
        return await main()

    # asyncio leaves SIGTERM at SIG_DFL when its loop closes: the handlers of before come back
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = asyncio.run(guarded())
        return result, (received[0] if received else None)
    except asyncio.CancelledError:
        return None, (received[0] if received else int(signal.SIGTERM))
    finally:
        for s, h in before.items():
            if h is not None:
                signal.signal(s, h)


async def wait_first(*events: asyncio.Event | asyncio.Future[Any],
                     timeout: float | None = None) -> int | None:
    """Wait until one of ``events`` (events or futures) is set/done; return its position, or
    ``None`` after ``timeout`` seconds. Nothing is left running."""
    for i, ev in enumerate(events):
        if ev.is_set() if isinstance(ev, asyncio.Event) else ev.done():
            return i
    waiters = [asyncio.ensure_future(ev.wait()) if isinstance(ev, asyncio.Event)
               else asyncio.ensure_future(asyncio.shield(ev)) for ev in events]
    try:
        done, _ = await asyncio.wait(waiters, timeout=timeout,
                                     return_when=asyncio.FIRST_COMPLETED)
    finally:
        for w in waiters:
            w.cancel()
    for i, w in enumerate(waiters):
        if w in done:
            return i
    return None
