"""An in-memory network of transports on one event loop, with programmable delays.

:class:`MemoryNetwork` plays Zenoh's part for tests and in-process swarms: every
:meth:`MemoryNetwork.session` is a :class:`MemoryTransport` (the same
:class:`~etswarm.agents.transport.base.Transport` protocol as a Zenoh session), with key expressions
matched by :func:`~etswarm.protocol.wire.keys.key_matches`, liveliness tokens whose watchers see
history, appearance and — when a session closes — disappearance, queryables and queries.
Deliveries are scheduled with ``loop.call_at(now + delay(key, payload))``; under
:class:`~etswarm.agents.runtime.clock.VirtualTimeLoop` a whole swarm of thousands of steps runs in
milliseconds, exactly reproducibly, and a test can make any publication late on purpose.
``tap(key, session, payload, attachment)`` sees every delivery just before the subscriber's sink
does (a test's oracle of what each receiver got, in its order).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field

from etswarm.agents.transport.base import PresenceSink, Query, Reply, Sink
from etswarm.protocol.wire.keys import key_matches

__all__ = ["MemoryNetwork", "MemoryTransport"]

Delay = Callable[[str, bytes], float]
#: ``tap(key, receiving session's name, payload, attachment)``
Tap = Callable[[str, str, bytes, "bytes | None"], None]


@dataclass(eq=False)
class _Query:
    replies: list[Reply] = field(default_factory=list)
    done: asyncio.Event = field(default_factory=asyncio.Event)

    def reply(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        self.replies.append(Reply(key, bytes(payload), attachment))

    def reply_err(self, message: str) -> None:
        pass

    def drop(self) -> None:
        self.done.set()


class MemoryNetwork:
    """The shared medium of several :class:`MemoryTransport` sessions on one loop.

    ``delay(key, payload)`` is the delivery delay in seconds (default 0); ``sent`` records
    every publication ``(key, payload)`` in order.
    """

    def __init__(self, loop: asyncio.AbstractEventLoop, *, delay: Delay | None = None,
                 now_ns: Callable[[], int] | None = None, tap: Tap | None = None):
        self.loop = loop
        self.tap = tap
        self.delay: Delay = delay or (lambda key, payload: 0.0)
        self.now_ns = now_ns or (lambda: round(loop.time() * 1e9))
        self.sent: list[tuple[str, bytes]] = []
        self._subs: list[tuple[str, Sink, MemoryTransport]] = []
        self._watchers: list[tuple[str, PresenceSink, MemoryTransport]] = []
        self._tokens: list[tuple[str, MemoryTransport]] = []
        self._queryables: list[tuple[str, Callable[[Query], None], MemoryTransport]] = []

    def session(self, name: str = "") -> MemoryTransport:
        return MemoryTransport(self, name)

    # -- used by the sessions ----------------------------------------------------------------
    def publish(self, key: str, payload: bytes, attachment: bytes | None) -> None:
        self.sent.append((key, payload))
        d = float(self.delay(key, payload))
        for expr, sink, owner in list(self._subs):
            if key_matches(expr, key):
                self.loop.call_at(self.loop.time() + d, self._deliver, key, sink, owner,
                                  payload, attachment)

    def _deliver(self, key: str, sink: Sink, owner: MemoryTransport, payload: bytes,
                 attachment: bytes | None) -> None:
        if not owner.closed:
            if self.tap is not None:
                self.tap(key, owner.name, payload, attachment)
            sink(payload, attachment, self.now_ns())

    def presence(self, key: str, alive: bool) -> None:
        for expr, sink, owner in list(self._watchers):
            if key_matches(expr, key):
                self.loop.call_soon(self._notify, sink, owner, key, alive)

    @staticmethod
    def _notify(sink: PresenceSink, owner: MemoryTransport, key: str, alive: bool) -> None:
        if not owner.closed:
            sink(key, alive)

    def drop_session(self, s: MemoryTransport) -> None:
        self._subs[:] = [x for x in self._subs if x[2] is not s]
        self._watchers[:] = [x for x in self._watchers if x[2] is not s]
        self._queryables[:] = [x for x in self._queryables if x[2] is not s]
        gone = [k for k, owner in self._tokens if owner is s]
        self._tokens[:] = [x for x in self._tokens if x[1] is not s]
        for k in gone:
            if not any(k2 == k for k2, _ in self._tokens):
                self.presence(k, False)


class _Publisher:
    def __init__(self, net: MemoryNetwork, key: str):
        self.net, self.key = net, key

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self.net.publish(self.key, bytes(payload), attachment)

    def warm(self) -> None:
        pass


class _Declared:
    """One declaration, undone by :meth:`undeclare` (a token's watchers then see it go)."""

    def __init__(self, table: list, entry: tuple, net: MemoryNetwork | None = None):  # type: ignore[type-arg]
        self.table, self.entry, self.net = table, entry, net

    def undeclare(self) -> None:
        table = self.table
        for j, x in enumerate(table):
            if x is self.entry:
                del table[j]
                break
        else:
            return
        if self.net is not None and not any(k == self.entry[0] for k, _ in self.net._tokens):
            self.net.presence(self.entry[0], False)


class MemoryTransport:
    """One session on a :class:`MemoryNetwork` (a :class:`~.transport.Transport`)."""

    def __init__(self, net: MemoryNetwork, name: str = ""):
        self.net, self.name = net, name
        self.closed = False

    def publisher(self, key: str, *, realtime: bool = False, reliable: bool = True,
                  batched: bool = False) -> _Publisher:
        return _Publisher(self.net, key)

    def put(self, key: str, payload: bytes) -> None:
        self.net.publish(key, bytes(payload), None)

    def subscribe(self, key_expr: str, sink: Sink) -> _Declared:
        entry = (key_expr, sink, self)
        self.net._subs.append(entry)
        return _Declared(self.net._subs, entry)

    def token(self, key: str) -> _Declared:
        fresh = not any(k == key for k, _ in self.net._tokens)
        entry = (key, self)
        self.net._tokens.append(entry)
        if fresh:
            self.net.presence(key, True)
        return _Declared(self.net._tokens, entry, self.net)

    def watch_presence(self, key_expr: str, sink: PresenceSink) -> _Declared:
        entry = (key_expr, sink, self)
        self.net._watchers.append(entry)
        for k in sorted({k for k, _ in self.net._tokens if key_matches(key_expr, k)}):
            self.net.loop.call_soon(self.net._notify, sink, self, k, True)
        return _Declared(self.net._watchers, entry)

    def queryable(self, key: str, handler: Callable[[Query], None]) -> _Declared:
        entry = (key, handler, self)
        self.net._queryables.append(entry)
        return _Declared(self.net._queryables, entry)

    async def query(self, selector: str, timeout: float) -> list[Reply]:
        queries = []
        for key, handler, owner in list(self.net._queryables):
            if key_matches(selector, key) and not owner.closed:
                q = _Query()
                queries.append(q)
                handler(q)
        if queries:
            waits = [asyncio.ensure_future(q.done.wait()) for q in queries]
            try:
                await asyncio.wait(waits, timeout=timeout)
            finally:
                for w in waits:
                    w.cancel()
        return [r for q in queries for r in q.replies]

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.net.drop_session(self)
