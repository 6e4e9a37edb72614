"""An in-memory transport for tests: a key -> subscribers bus with programmable delays.

Runs on one event loop (typically :class:`~agents.clock.VirtualTimeLoop`): ``publish`` schedules
each delivery with ``loop.call_at(now + delay)``, where ``delay(key, payload)`` returns seconds
(default 0), so tests can make a given broadcast late on purpose. The same ``Publish`` /
``Inbox.put`` interfaces as the Zenoh transport, so the agent code is the same.
"""

from __future__ import annotations

import asyncio
from collections import defaultdict
from collections.abc import Callable

from .agent import Publish

__all__ = ["MemoryBus"]

Sink = Callable[[bytes, int, int], None]


class MemoryBus:
    """Exact-key publish/subscribe on one loop, with per-message delivery delays."""

    def __init__(self, loop: asyncio.AbstractEventLoop, *,
                 delay: Callable[[str, bytes], float] | None = None,
                 now_ns: Callable[[], int] | None = None):
        self._loop = loop
        self._subs: dict[str, list[Sink]] = defaultdict(list)
        self._delay = delay or (lambda key, payload: 0.0)
        self._now_ns = now_ns or (lambda: round(loop.time() * 1e9))
        self.sent: list[tuple[str, bytes]] = []

    def subscribe(self, key: str, sink: Sink) -> None:
        self._subs[key].append(sink)

    def publisher(self, key: str) -> Publish:
        def publish(payload: bytes, send_ns: int) -> None:
            self.sent.append((key, payload))
            d = float(self._delay(key, payload))
            for sink in self._subs.get(key, ()):
                self._loop.call_at(self._loop.time() + d, self._deliver, sink, payload, send_ns)
        return publish

    def _deliver(self, sink: Sink, payload: bytes, send_ns: int) -> None:
        sink(payload, send_ns, self._now_ns())
