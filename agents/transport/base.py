"""What an agent and the runner need from the network: the :class:`Transport` protocol.

Two implementations: :class:`~etswarm.agents.transport.zenoh_session.ZenohTransport` (a Zenoh
session) and :class:`~etswarm.agents.transport.memory.MemoryTransport` (an in-memory network on one
event loop, for tests and in-process swarms). The agent lifecycle (:mod:`.process`) and the runner
(:mod:`.runner`) are written against this protocol only, so readiness, start, abort and trace
collection run the same way over both.

The sinks a transport calls may run on another thread (Zenoh's); they must not block and must
not call the transport. Hand work to the event loop with
:class:`~etswarm.agents.runtime.bridge.LoopBridge`. Everything a transport declares stays declared
until :meth:`Transport.close`, which undoes it newest first.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Sink", "PresenceSink", "Reply", "Query", "Publisher", "Declared", "Transport"]

#: ``sink(payload, attachment, recv_unix_ns)``: one received publication
Sink = Callable[[bytes, "bytes | None", int], None]
#: ``sink(key, alive)``: a liveliness token appeared (``True``) or vanished (``False``)
PresenceSink = Callable[[str, bool], None]


@dataclass(frozen=True)
class Reply:
    """One reply to a query: the replying key, its payload and attachment."""

    key: str
    payload: bytes
    attachment: bytes | None = None


class Query(Protocol):
    """A query as a queryable's handler sees it; answer with :meth:`reply`, then :meth:`drop`."""

    def reply(self, key: str, payload: bytes, attachment: bytes | None = None) -> None: ...

    def reply_err(self, message: str) -> None: ...

    def drop(self) -> None: ...


class Publisher(Protocol):
    def put(self, payload: bytes, attachment: bytes | None = None) -> None: ...

    def warm(self) -> None:
        """Pay the first-use cost of the route now (before t0), sending nothing."""
        ...


class Declared(Protocol):
    """What a declaration returns: undone early by :meth:`undeclare` (else at ``close``)."""

    def undeclare(self) -> None: ...


class Transport(Protocol):
    """Publish/subscribe, liveliness and queries on key expressions
    (``etswarm.protocol.wire.keys``)."""

    def publisher(self, key: str, *, realtime: bool = False, reliable: bool = True,
                  batched: bool = False) -> Publisher:
        """A long-lived publisher on ``key``; ``realtime``: the event data path (highest
        priority; sent at once, unless ``batched``: a packed host's agents, whose broadcasts
        of one tick may then go out together); ``reliable=False``: may drop under congestion
        (telemetry)."""
        ...

    def put(self, key: str, payload: bytes) -> None:
        """A one-off publication (e.g. the runner's last-resort stop)."""
        ...

    def subscribe(self, key_expr: str, sink: Sink) -> Declared: ...

    def token(self, key: str) -> Declared:
        """Declare a liveliness token (presence) on ``key`` until :meth:`close`."""
        ...

    def watch_presence(self, key_expr: str, sink: PresenceSink) -> Declared:
        """Call ``sink`` for every token matching ``key_expr``: those already there (history)
        and each one that appears or vanishes later."""
        ...

    def queryable(self, key: str, handler: Callable[[Query], None]) -> Declared: ...

    async def query(self, selector: str, timeout: float) -> list[Reply]:
        """All replies to ``selector`` within ``timeout`` seconds (no consolidation)."""
        ...

    def close(self) -> None: ...
