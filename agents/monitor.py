"""A passive view of one run: :class:`SwarmMonitor`, fed by transport sinks.

The runner watches its run through one (to know when everyone is ready, who left, when all are
done); ``etswarm watch`` attaches one to a run started elsewhere (:func:`join_run`): it only
subscribes — to every event broadcast, the telemetry and the liveliness tokens — and asks the
runner once for the plan and the start, so the run does not notice it (it declares no token
and publishes nothing). What it holds:

* ``presence`` — the ``alive`` / ``ready`` tokens (who joined, who is ready, who left);
* ``telemetry`` — the latest :class:`~etswarm.protocol.messages.TelemetryMessage` of each agent,
  and ``telemetry_log``, every one with its receive time (``telemetry.csv`` of a run);
* ``events`` — every event broadcast heard, decoded: ``(sender, step, index, send_ns, recv_ns)``;
* ``rejects`` — what it refused, by reason: telemetry and broadcasts pass an
  :class:`~etswarm.protocol.inbound.InboundFilter` (with the run's size known, one subscription
  per agent's key, so a sender that is not the key's agent is refused too).

:func:`gather_payloads`, :func:`status_of` and :func:`trace_of` read query replies without
trusting them: every candidate payload separately, each checked to be what it claims.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

from etswarm.protocol.inbound import InboundFilter
from etswarm.protocol.keys import key, parse_key
from etswarm.protocol.messages import (
    MAX_FOLLOWERS,
    ChunkHeader,
    Kind,
    MessageError,
    StartMessage,
    TelemetryMessage,
    decode,
    decode_send_time,
    join_chunks,
)
from etswarm.protocol.problem import Problem
from etswarm.protocol.rejects import Reason, RejectCounts
from etswarm.protocol.status import StatusRecord

from .bridge import LoopBridge, Presence
from .trace import load_trace
from .transport import Reply, Transport

T = TypeVar("T")

__all__ = ["EventRecord", "SwarmMonitor", "join_run", "gather_chunks", "gather_payloads",
           "query_candidates", "status_of", "trace_of"]


@dataclass(frozen=True)
class EventRecord:
    """An event broadcast as heard: follower ``sender``'s ``index``-th event, at ``step``."""

    sender: int
    step: int
    index: int
    send_ns: int
    recv_ns: int
    size: int


class SwarmMonitor:
    """The state of one run as seen from its telemetry, broadcasts and liveliness.

    ``agents`` (N) and ``n``: the run's size, when known (then :meth:`attach` subscribes per
    agent and the filter checks senders and dimensions); ``counts``: where rejects are counted.
    """

    def __init__(self, run_id: str, endpoint: str = "", *, agents: int | None = None,
                 n: int | None = None, counts: RejectCounts | None = None):
        self.run_id = run_id
        self.endpoint = endpoint      # where the run can be joined (the runner's rendezvous)
        self.agents = agents
        self.presence = Presence()
        self.telemetry: dict[int, TelemetryMessage] = {}
        self.telemetry_log: list[tuple[int, TelemetryMessage]] = []
        self.events: list[EventRecord] = []
        self._raw: collections.deque[tuple[int | None, bytes, bytes | None, int]] = \
            collections.deque()
        self.heard = 0            # event broadcasts received (any thread increments)
        self.rejects = counts if counts is not None else RejectCounts()
        self.inbound = InboundFilter(n=n, max_sender=MAX_FOLLOWERS if agents is None
                                     else agents, counts=self.rejects)
        self.start: StartMessage | None = None
        #: set by a live view once it is up: the runner waits for it (a while) before it
        #: launches the agents, so the view sees the run from t0
        self.viewer_ready = asyncio.Event()

    @property
    def changed(self) -> asyncio.Event:
        return self.presence.changed

    @property
    def invalid(self) -> int:
        """Messages refused, all reasons together."""
        return self.rejects.total()

    # -- sinks ----------------------------------------------------------------------------------
    def on_event(self, payload: bytes, attachment: bytes | None, recv_ns: int,
                 sender: int | None = None) -> None:
        """An event broadcast (any thread: append only); ``sender``: the key's agent."""
        self.heard += 1
        self._raw.append((sender, payload, attachment, recv_ns))

    def on_telemetry(self, payload: bytes, attachment: bytes | None, recv_ns: int,
                     sender: int | None = None) -> None:
        """A telemetry message (on the loop); ``sender``: the key's agent."""
        msg = self.inbound.telemetry(payload, sender)
        if msg is None:
            return
        self.telemetry[msg.sender] = msg
        self.telemetry_log.append((recv_ns, msg))
        self.changed.set()

    def poll(self) -> list[EventRecord]:
        """Filter the broadcasts heard since the last call (on the loop); the new ones."""
        new = []
        q = self._raw
        inbound = self.inbound
        if self.start is not None:
            inbound.steps = int(self.start.steps)
        while q:
            sender, payload, att, rx = q.popleft()
            m = inbound.data(payload, att, sender)
            if m is None or m.kind != Kind.ETA:
                continue
            new.append(EventRecord(int(m.sender), int(m.step), int(m.index),
                                   decode_send_time(att), rx, len(payload)))
        self.events += new
        return new

    def attach(self, transport: Transport, bridge: LoopBridge) -> None:
        """Subscribe passively to the run's broadcasts, telemetry and liveliness."""
        self.attach_presence(transport, bridge)
        self.attach_data(transport, bridge)

    def attach_presence(self, transport: Transport, bridge: LoopBridge) -> None:
        for kind in ("alive", "ready"):
            transport.watch_presence(key(self.run_id, kind, "*"),
                                     bridge.sink(self.presence.on_change))

    def attach_data(self, transport: Transport, bridge: LoopBridge) -> None:
        """Broadcasts and telemetry: one subscription per agent when N is known (each sink
        knows whose key it is on), else one wildcard subscription each."""
        k = self.run_id
        if self.agents is None:
            transport.subscribe(key(k, "eta", "*"), self.on_event)
            transport.subscribe(key(k, "telemetry", "*"), bridge.sink(self.on_telemetry))
            return
        for i in range(self.agents + 1):
            if i > 0:
                transport.subscribe(key(k, "eta", i), self._event_sink(i))
            transport.subscribe(key(k, "telemetry", i), bridge.sink(self._telemetry_sink(i)))

    def _event_sink(self, i: int) -> Callable[[bytes, bytes | None, int], None]:
        return lambda p, a, r: self.on_event(p, a, r, i)

    def _telemetry_sink(self, i: int) -> Callable[[bytes, bytes | None, int], None]:
        return lambda p, a, r: self.on_telemetry(p, a, r, i)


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


def gather_payloads(replies: list[Reply]) -> dict[str, list[bytes]]:
    """Like :func:`gather_chunks`, but every complete payload by replying key, in arrival
    order: replies from two sessions on one key are not merged into one (a part goes to the
    first payload of its key and count that lacks it). Replies whose attachment is not a chunk
    header are left out."""
    open_: dict[str, list[tuple[int, dict[int, bytes]]]] = {}
    out: dict[str, list[bytes]] = {}
    for r in replies:
        try:
            head = ChunkHeader.decode(r.attachment)
        except MessageError:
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
                           parse: Callable[[int, bytes], T | None], counts: RejectCounts
                           ) -> dict[int, list[T]]:
    """What answers ``selector``, by agent id (the replying key's): ``parse(agent, payload)``
    of each payload it accepts (not ``None``); the others are counted in ``counts``
    (``reply``)."""
    out: dict[int, list[T]] = {}
    for k, payloads in gather_payloads(await transport.query(selector, timeout)).items():
        try:
            who = parse_key(k).who
        except ValueError:
            who = None
        for data in payloads:
            got = parse(who, data) if isinstance(who, int) else None
            if got is not None:
                out.setdefault(who, []).append(got)  # type: ignore[arg-type]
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


def trace_of(agent: int, raw: bytes) -> dict[str, Any] | None:
    """``raw`` as agent ``agent``'s trace (:func:`~.trace.load_trace`), or ``None``."""
    try:
        tr = load_trace(raw)
    except Exception:  # noqa: BLE001 - whatever a reply holds, it is not a trace of this agent
        return None
    return tr if tr.get("agent") == agent else None


async def join_run(transport: Transport, run_id: str, *, timeout: float = 30.0,
                   poll: float = 0.5) -> tuple[SwarmMonitor, Problem, StartMessage | None]:
    """Attach a monitor to a run started elsewhere; ask its runner for the plan (and the start,
    if the run has started), then subscribe to the broadcasts and telemetry of each of its
    agents. Raises ``TimeoutError`` when no runner answers in ``timeout``."""
    loop = asyncio.get_running_loop()
    bridge = LoopBridge(loop)
    presence = Presence()
    for kind in ("alive", "ready"):
        transport.watch_presence(key(run_id, kind, "*"), bridge.sink(presence.on_change))
    deadline = loop.time() + timeout
    problem = None
    while problem is None:
        got = gather_chunks(await transport.query(key(run_id, "plan"), 2.0))
        for k, data in got.items():
            if parse_key(k).kind == "plan":
                with contextlib.suppress(Exception):
                    problem = Problem.load(data)
        if problem is None:
            if loop.time() >= deadline:
                raise TimeoutError(f"no runner of run {run_id!r} answered within {timeout:g} s")
            await asyncio.sleep(poll)
    monitor = SwarmMonitor(run_id, agents=problem.N, n=problem.n)
    monitor.presence = presence
    monitor.attach_data(transport, bridge)
    monitor.start = await fetch_start(transport, run_id)
    return monitor, problem, monitor.start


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


def status_problems(got: dict[int, list[StatusRecord]], ids: Iterable[int], digest: int
                    ) -> str | None:
    """What is wrong with the agents' status replies before a start, as one message (``None``:
    nothing): an agent run by two processes, a different scenario, no reply."""
    twice = [f"{i} (pids {', '.join(str(st.pid) for st in sts)})"
             for i, sts in sorted(got.items()) if len({(st.host, st.pid) for st in sts}) > 1]
    if twice:   # e.g. 'etswarm host --ids' overlapping the runner's own agents
        return (f"agents run twice: {', '.join(twice)}; give each agent to one process "
                "(remote hosts only the runner's --remote ids)")
    wrong = [f"{i} ({sts[0].host}: {sts[0].digest:016x})" for i, sts in sorted(got.items())
             if not any(st.digest == digest for st in sts)]
    if wrong:
        return (f"agents run a different scenario than the runner (digest {digest:016x}): "
                f"{', '.join(wrong)}; start them with the same scenario or the run directory's "
                "plan.npz")
    missing = sorted(set(ids) - set(got))
    return f"no status from agents {', '.join(map(str, missing))}" if missing else None
