"""From transport callbacks to the event loop: :class:`LoopBridge` and :class:`Presence`.

Transport sinks may run on Zenoh's threads, where they must neither block nor call the
transport. :class:`LoopBridge` hands a call to the loop (``call_soon_threadsafe``, tolerating a
loop that has already closed: callbacks can still fire after the loop or after an undeclare).
:class:`Presence` is the loop-side view of the liveliness tokens of one run — who has joined,
who is ready, who has left — used by the agents and by the runner alike.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import defaultdict
from collections.abc import Callable, Iterable
from typing import Any

from etswarm.protocol.wire.keys import parse_key

__all__ = ["LoopBridge", "Presence"]


class LoopBridge:
    """Hands calls from any thread to one event loop."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop

    def post(self, fn: Callable[..., Any], *args: Any) -> None:
        """Run ``fn(*args)`` on the loop soon (dropped silently if the loop has closed)."""
        with contextlib.suppress(RuntimeError):
            self.loop.call_soon_threadsafe(fn, *args)

    def sink(self, fn: Callable[..., Any]) -> Callable[..., None]:
        """A transport sink that calls ``fn`` with the same arguments on the loop."""
        return lambda *args: self.post(fn, *args)


class Presence:
    """Liveliness of one run's keys, by kind (``alive``, ``ready``) and agent (id or
    ``"runner"``); feed :meth:`on_change` from a presence sink (through the bridge)."""

    def __init__(self) -> None:
        self.members: dict[str, set[int | str]] = defaultdict(set)
        self.left: dict[str, set[int | str]] = defaultdict(set)
        self.changed = asyncio.Event()
        self._gone: dict[tuple[str, int | str], asyncio.Event] = {}

    def on_change(self, expr: str, alive: bool) -> None:
        try:
            pk = parse_key(expr)
        except ValueError:
            return
        if pk.who is None:
            return
        if alive:
            self.members[pk.kind].add(pk.who)
        else:
            self.members[pk.kind].discard(pk.who)
            self.left[pk.kind].add(pk.who)
            gone = self._gone.get((pk.kind, pk.who))
            if gone is not None:
                gone.set()
        self.changed.set()

    def gone(self, kind: str, who: int | str) -> asyncio.Event:
        """An event set when ``who``'s token of ``kind`` vanishes (after having been seen)."""
        return self._gone.setdefault((kind, who), asyncio.Event())

    def has(self, kind: str, who: int | str) -> bool:
        return who in self.members[kind]

    def missing(self, kind: str, needed: Iterable[int | str]) -> set[int | str]:
        return set(needed) - self.members[kind]

    async def wait_for(self, kind: str, needed: Iterable[int | str]) -> None:
        """Until every one of ``needed`` has a token of ``kind``."""
        want = set(needed)
        while not want <= self.members[kind]:
            self.changed.clear()
            await self.changed.wait()
