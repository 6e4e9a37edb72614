"""``asyncio.run`` with a graceful stop: SIGINT and SIGTERM cancel the main task.

Shared by the agent process and the swarm runner, so both turn a signal into the same clean
shutdown (every ``finally`` runs: sessions closed, traces written, children ended).
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Awaitable, Callable
from typing import TypeVar

__all__ = ["run_until_signal"]

T = TypeVar("T")


def run_until_signal(main: Callable[[], Awaitable[T]]) -> tuple[T | None, int | None]:
    """Run ``main()`` in a new event loop; ``(result, None)``, or ``(None, signum)`` when a
    SIGINT/SIGTERM cancelled it."""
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

    try:
        return asyncio.run(guarded()), None
    except asyncio.CancelledError:
        return None, (received[0] if received else int(signal.SIGTERM))
