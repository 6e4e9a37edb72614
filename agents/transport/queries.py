"""Asking a run over the transport: query replies gathered and read without trusting them.

Every candidate payload is taken separately (two sessions may answer on one key) and checked
to be what it claims before it counts; what is not is counted as a ``reply`` reject. Used by
the runner, the watcher and an agent that rejoins its run (so an agent imports nothing of the
runner's watcher).
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable
from typing import TypeVar

from etswarm.agents.transport.base import Reply, Transport
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.keys import key, parse_key
from etswarm.protocol.wire.messages import (
    ChunkHeader,
    Kind,
    MessageError,
    StartMessage,
    decode,
    join_chunks,
)
from etswarm.protocol.wire.rejects import Reason, RejectCounts
from etswarm.protocol.wire.status import StatusRecord

T = TypeVar("T")

__all__ = ["gather_chunks", "gather_payloads", "query_candidates", "status_of", "fetch_start"]


def gather_chunks(replies: list[Reply]) -> dict[str, bytes]:
    """Chunked replies joined, by replying key (incomplete payloads left out)."""
    parts: dict[str, dict[int, bytes]] = {}
    counts: dict[str, int] = {}
    for r in replies:
        with contextlib.suppress(MessageError):
            head = ChunkHeader.decode(r.attachment)
            parts.setdefault(r.key, {})[head.index] = r.payload
            counts[r.key] = head.count
    out = {}
    for k, p in parts.items():
        data = join_chunks(p, counts[k])
        if data is not None:
            out[k] = data
    return out


#: ``verify(reply_key, payload, attachment)``: the reply's chunk header if its tag verifies,
#: else raises ``MessageError`` (:func:`~etswarm.protocol.wire.control.verify_reply`)
Verify = Callable[[str, bytes, "bytes | None"], bytes]


def gather_payloads(replies: list[Reply], *, verify: Verify | None = None,
                    counts: RejectCounts | None = None) -> dict[str, list[bytes]]:
    """Like :func:`gather_chunks`, but every complete payload by replying key, in arrival
    order: replies from two sessions on one key are not merged into one (a part goes to the
    first payload of its key and count that lacks it). Replies whose attachment is not a chunk
    header are left out; with ``verify``, so is every part whose tag does not verify (counted in
    ``counts`` by its reason: a part from anyone but the runner's own agents never joins
    theirs)."""
    open_: dict[str, list[tuple[int, dict[int, bytes]]]] = {}
    out: dict[str, list[bytes]] = {}
    for r in replies:
        try:
            att = verify(r.key, r.payload, r.attachment) if verify is not None else r.attachment
            head = ChunkHeader.decode(att)
        except MessageError as exc:
            if counts is not None and verify is not None:
                counts.add(exc.reason)
            continue
        slots = open_.setdefault(r.key, [])
        slot = next((p for c, p in slots if c == head.count and head.index not in p), None)
        if slot is None:
            slot = {}
            slots.append((head.count, slot))
        slot[head.index] = r.payload
        data = join_chunks(slot, head.count)
        if data is not None:
            slots.remove((head.count, slot))
            out.setdefault(r.key, []).append(data)
    return out


async def query_candidates(transport: Transport, selector: str, timeout: float,
                           parse: Callable[[int, bytes], T | None], counts: RejectCounts, *,
                           verify: Verify | None = None) -> dict[int, list[T]]:
    """What answers ``selector``, by agent id (the replying key's): ``parse(agent, payload)``
    of each payload it accepts (not ``None``); the others are counted in ``counts``
    (``reply``; with ``verify``, a part whose tag fails as ``reply_signature``)."""
    out: dict[int, list[T]] = {}
    got = gather_payloads(await transport.query(selector, timeout), verify=verify, counts=counts)
    for k, payloads in got.items():
        try:
            who = parse_key(k).who
        except ValueError:
            who = None
        for data in payloads:
            got_ = parse(who, data) if isinstance(who, int) else None
            if got_ is not None:
                out.setdefault(who, []).append(got_)  # type: ignore[arg-type]
            else:
                counts.add(Reason.REPLY)
    return out


def status_of(agent: int, raw: bytes) -> StatusRecord | None:
    """``raw`` as agent ``agent``'s status record, or ``None`` if it is not one."""
    try:
        st = StatusRecord.decode(raw)
    except (MessageError, RecursionError):       # RecursionError: JSON nested beyond reason
        return None
    return st if st.id == agent else None


async def fetch_start(transport: Transport, run_id: str, *,
                      inbound: InboundFilter | None = None) -> StartMessage | None:
    """The run's start message from its runner, or ``None`` before the start. With
    ``inbound`` (holding the run's control key) only a start with the runner's tag counts, as on
    ``ctl``; the others are refused there. Without, it is taken as the runner says (a watcher
    only shows it)."""
    for r in await transport.query(key(run_id, "start"), 2.0):
        if inbound is not None:
            msg: object = inbound.control(r.payload, r.attachment)
        else:
            try:
                msg = decode(r.payload, kinds=(Kind.START,))
            except MessageError:
                continue
        if isinstance(msg, StartMessage):
            return msg
    return None
