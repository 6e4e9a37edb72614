"""A passive view of one run: :class:`SwarmMonitor`, fed by transport sinks.

The runner watches its run through one (to know when everyone is ready, who left, when all are
done); ``etswarm watch`` attaches one to a run started elsewhere (:func:`join_run`): it only
subscribes — to every event broadcast, the telemetry and the liveliness tokens — and asks the
runner once for the plan and the start, so the run does not notice it (it declares no token
and publishes nothing). What it holds:

* ``presence`` — the ``alive`` / ``ready`` tokens (who joined, who is ready, who left);
* ``telemetry`` — the latest :class:`~etswarm.protocol.messages.TelemetryMessage` of each agent,
  and ``telemetry_log``, every one with its receive time (``telemetry.csv`` of a run);
* ``events`` — every event broadcast heard, decoded: ``(sender, step, index, send_ns, recv_ns)``.
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
from dataclasses import dataclass

from etswarm.protocol.keys import key, parse_key
from etswarm.protocol.messages import (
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

from .bridge import LoopBridge, Presence
from .transport import Reply, Transport

__all__ = ["EventRecord", "SwarmMonitor", "join_run", "gather_chunks"]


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
    """The state of one run as seen from its telemetry, broadcasts and liveliness."""

    def __init__(self, run_id: str, endpoint: str = ""):
        self.run_id = run_id
        self.endpoint = endpoint      # where the run can be joined (the runner's rendezvous)
        self.presence = Presence()
        self.telemetry: dict[int, TelemetryMessage] = {}
        self.telemetry_log: list[tuple[int, TelemetryMessage]] = []
        self.events: list[EventRecord] = []
        self._raw: collections.deque[tuple[bytes, int, int]] = collections.deque()
        self.heard = 0            # event broadcasts received (any thread increments)
        self.invalid = 0
        self.start: StartMessage | None = None
        #: set by a live view once it is up: the runner waits for it (a while) before it
        #: launches the agents, so the view sees the run from t0
        self.viewer_ready = asyncio.Event()

    @property
    def changed(self) -> asyncio.Event:
        return self.presence.changed

    # -- sinks ----------------------------------------------------------------------------------
    def on_event(self, payload: bytes, attachment: bytes | None, recv_ns: int) -> None:
        """An event broadcast (any thread: append only)."""
        self.heard += 1
        self._raw.append((payload, decode_send_time(attachment), recv_ns))

    def on_telemetry(self, payload: bytes, attachment: bytes | None, recv_ns: int) -> None:
        """A telemetry message (on the loop)."""
        try:
            msg = decode(payload, kinds=(Kind.TELEMETRY,))
        except MessageError:
            self.invalid += 1
            return
        assert isinstance(msg, TelemetryMessage)
        self.telemetry[msg.sender] = msg
        self.telemetry_log.append((recv_ns, msg))
        self.changed.set()

    def poll(self) -> list[EventRecord]:
        """Decode the broadcasts heard since the last call (on the loop); the new ones."""
        new = []
        q = self._raw
        while q:
            payload, tx, rx = q.popleft()
            try:
                m = decode(payload, kinds=(Kind.ETA,))
            except MessageError:
                self.invalid += 1
                continue
            new.append(EventRecord(int(m.sender), int(m.step), int(m.index), tx, rx,  # type: ignore[union-attr]
                                   len(payload)))
        self.events += new
        return new

    def attach(self, transport: Transport, bridge: LoopBridge) -> None:
        """Subscribe passively to the run's broadcasts, telemetry and liveliness."""
        k = self.run_id
        transport.subscribe(key(k, "eta", "*"), self.on_event)
        transport.subscribe(key(k, "telemetry", "*"), bridge.sink(self.on_telemetry))
        for kind in ("alive", "ready"):
            transport.watch_presence(key(k, kind, "*"), bridge.sink(self.presence.on_change))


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


async def join_run(transport: Transport, run_id: str, *, timeout: float = 30.0,
                   poll: float = 0.5) -> tuple[SwarmMonitor, Problem, StartMessage | None]:
    """Attach a monitor to a run started elsewhere; ask its runner for the plan (and the start,
    if the run has started). Raises ``TimeoutError`` when no runner answers in ``timeout``."""
    loop = asyncio.get_running_loop()
    monitor = SwarmMonitor(run_id)
    monitor.attach(transport, LoopBridge(loop))
    deadline = loop.time() + timeout
    problem = None
    while problem is None:
        got = gather_chunks(await transport.query(key(run_id, "plan"), 2.0))
        for k, data in got.items():
            if parse_key(k).kind == "plan":
                problem = Problem.load(data)
        if problem is None:
            if loop.time() >= deadline:
                raise TimeoutError(f"no runner of run {run_id!r} answered within {timeout:g} s")
            await asyncio.sleep(poll)
    monitor.start = await fetch_start(transport, run_id)
    return monitor, problem, monitor.start


async def fetch_start(transport: Transport, run_id: str) -> StartMessage | None:
    """The run's start message from its runner, or ``None`` before the start."""
    for r in await transport.query(key(run_id, "start"), 2.0):
        with contextlib.suppress(MessageError):
            msg = decode(r.payload, kinds=(Kind.START,))
            if isinstance(msg, StartMessage):
                return msg
    return None
