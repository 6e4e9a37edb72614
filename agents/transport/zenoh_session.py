"""The :class:`~etswarm.agents.transport.base.Transport` over one Eclipse Zenoh session.

Publishers, subscribers, queryables and liveliness tokens are declared once and kept referenced
(Zenoh undeclares what is no longer referenced) until :meth:`ZenohTransport.close`, which
undeclares them newest first and closes the session — always, since an unclosed session with
Python callbacks hangs the interpreter at exit (``/work/shared/ZENOH_NOTES.md``). Zenoh calls
the sinks on its own threads; a sink only copies the bytes out and hands them on.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable
from typing import Any

import zenoh

from etswarm.agents.transport.base import PresenceSink, Query, Reply, Sink

__all__ = ["ZenohTransport", "lowlatency_of"]


def _bytes(z: Any) -> bytes | None:
    return None if z is None else z.to_bytes()


class _Publisher:
    """A declared Zenoh publisher with the :class:`~.transport.Publisher` signature."""

    __slots__ = ("_pub",)

    def __init__(self, pub: Any):
        self._pub = pub

    def put(self, payload: bytes, attachment: bytes | None = None) -> None:
        self._pub.put(payload, attachment=attachment)

    def warm(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._pub.matching_status  # noqa: B018 - resolves the publisher's route

    def undeclare(self) -> None:
        self._pub.undeclare()


class _Query:
    """A Zenoh query with the :class:`~.transport.Query` signature."""

    __slots__ = ("_q",)

    def __init__(self, q: Any):
        self._q = q

    def reply(self, key: str, payload: bytes, attachment: bytes | None = None) -> None:
        self._q.reply(key, payload, attachment=attachment)

    def reply_err(self, message: str) -> None:
        self._q.reply_err(message)

    def drop(self) -> None:
        self._q.drop()


def lowlatency_of(conf: zenoh.Config) -> bool:
    """Does ``conf`` use the lowlatency transport (``transport/unicast/lowlatency``)?"""
    try:
        return bool(json.loads(conf.get_json("transport/unicast/lowlatency")))
    except (zenoh.ZError, ValueError):
        return False


class ZenohTransport:
    """A :class:`~etswarm.agents.transport.base.Transport` that owns ``session`` (closes it).

    ``direct``: subscribers' sinks run on Zenoh's own thread (see :meth:`subscribe`), the
    default of a session on the lowlatency transport (:meth:`open` reads it from the config).
    """

    def __init__(self, session: zenoh.Session, *, direct: bool = False):
        self.session = session
        self.direct = direct
        self._decls: list[Any] = []

    @classmethod
    def open(cls, conf: zenoh.Config) -> ZenohTransport:
        return cls(zenoh.open(conf), direct=lowlatency_of(conf))

    def publisher(self, key: str, *, realtime: bool = False, reliable: bool = True,
                  batched: bool = False) -> _Publisher:
        """``realtime``: REAL_TIME priority, blocking, reliable, and ``express`` (each put its
        own write) unless ``batched``: a packed host's agents put several messages per tick,
        which Zenoh then writes together. Measured here (two processes, loopback, 30 puts per
        10 ms): 29-34 µs of the publisher's CPU per put with express, 5.7-6.0 µs batched;
        one-way p50 146-154 / 162-191 µs for single puts, 148-177 / 205-259 µs in the bursts
        (docs/swarm.md)."""
        if realtime:
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK,
                priority=zenoh.Priority.REAL_TIME, express=not batched,
                reliability=zenoh.Reliability.RELIABLE)
        elif reliable:
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        else:
            pub = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.DATA_LOW)
        out = _Publisher(pub)
        self._decls.append(out)
        return out

    def put(self, key: str, payload: bytes) -> None:
        self.session.put(key, payload)

    def subscribe(self, key_expr: str, sink: Sink) -> Any:
        """``sink`` runs on a Python callback thread of the subscriber, or, ``direct``, on
        Zenoh's own I/O thread (``Callback(indirect=False)``: one thread wake-up less per
        sample). Measured here (p50 one-way, two processes, UDP 83–93 µs): on the lowlatency
        transport direct sinks cut 114–138 µs to 78–120 µs at the same receiver CPU; on the
        default transport they gained nothing and cost ~30 µs more CPU per sample. A sink only
        appends or hands on (:class:`~etswarm.agents.runtime.agent.Inbox`,
        :class:`~etswarm.agents.runtime.bridge.LoopBridge`)."""
        def on_sample(s: zenoh.Sample) -> None:   # Zenoh's thread: copy out, hand on
            t = time.time_ns()
            sink(s.payload.to_bytes(), _bytes(s.attachment), t)

        handler = zenoh.handlers.Callback(on_sample, indirect=False) if self.direct \
            else on_sample
        return self._declared(self.session.declare_subscriber(key_expr, handler))

    def _declared(self, d: Any) -> Any:
        """Keep ``d`` referenced until :meth:`close`; the caller may undeclare it sooner."""
        self._decls.append(d)
        return d

    def token(self, key: str) -> Any:
        return self._declared(self.session.liveliness().declare_token(key))

    def watch_presence(self, key_expr: str, sink: PresenceSink) -> Any:
        def on_change(s: zenoh.Sample) -> None:
            sink(str(s.key_expr), s.kind == zenoh.SampleKind.PUT)

        return self._declared(self.session.liveliness().declare_subscriber(
            key_expr, on_change, history=True))

    def queryable(self, key: str, handler: Callable[[Query], None]) -> Any:
        return self._declared(self.session.declare_queryable(key,
                                                             lambda q: handler(_Query(q))))

    def _get(self, selector: str, timeout: float) -> list[Reply]:
        out = []
        for reply in self.session.get(selector, timeout=timeout,
                                      consolidation=zenoh.ConsolidationMode.NONE):
            ok = reply.ok
            if ok is not None:
                out.append(Reply(str(ok.key_expr), ok.payload.to_bytes(),
                                 _bytes(ok.attachment)))
        return out

    async def query(self, selector: str, timeout: float) -> list[Reply]:
        return await asyncio.to_thread(self._get, selector, timeout)

    def links(self) -> int:
        """How many Zenoh nodes (peers and routers) this session is linked to now."""
        info = self.session.info
        return len(list(info.peers_zid())) + len(list(info.routers_zid()))

    def close(self) -> None:
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):   # the session may already be closing
                d.undeclare()
        self._decls.clear()
        self.session.close()
