"""A passive view of one run: :class:`SwarmMonitor`, fed by transport sinks.

The runner watches its run through one (to know when everyone is ready, who left, when all are
done); ``etswarm watch`` attaches one to a run started elsewhere (:func:`join_run`): it only
subscribes — to every event broadcast, the telemetry and the liveliness tokens — and asks the
runner once for the plan and the start, so the run does not notice it (it declares no token
and publishes nothing). What it holds:

* ``presence`` — the ``alive`` / ``ready`` tokens (who joined, who is ready, who left);
* ``telemetry`` — the latest :class:`~etswarm.protocol.wire.messages.TelemetryMessage` of each
  agent, and ``telemetry_log``, every one with its receive time (``telemetry.csv`` of a run);
* ``events`` — every event broadcast heard, decoded: ``(sender, step, index, send_ns, recv_ns)``;
* ``rejects`` — what it refused, by reason: telemetry and broadcasts pass an
  :class:`~etswarm.protocol.wire.inbound.InboundFilter` (with the run's size known, one subscription
  per agent's key, so a sender that is not the key's agent is refused too); the broadcasts go
  through the agents' own data intake (:class:`~etswarm.agents.runtime.intake.Intake`, with one
  mailbox for every sender).

Query replies are read without trusting them (:mod:`etswarm.agents.transport.queries`; here
:func:`trace_of`): every candidate payload separately, each checked to be what it claims.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, TypeVar

from etswarm.agents.records.trace import load_trace
from etswarm.agents.records.validate import TraceSpec, check_trace, trace_byte_limit
from etswarm.agents.runtime.bridge import LoopBridge, Presence
from etswarm.agents.runtime.intake import Intake, Mailbox
from etswarm.agents.transport.base import Transport
from etswarm.agents.transport.queries import fetch_start, gather_chunks
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.keys import key, parse_key
from etswarm.protocol.wire.messages import (
    MAX_FOLLOWERS,
    Kind,
    StartMessage,
    TelemetryMessage,
    vector_size,
)
from etswarm.protocol.wire.rejects import RejectCounts
from etswarm.protocol.wire.status import StatusRecord

T = TypeVar("T")

__all__ = ["EventRecord", "SwarmMonitor", "join_run", "trace_of", "status_problems"]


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
        self.rejects = counts if counts is not None else RejectCounts()
        most = MAX_FOLLOWERS if agents is None else agents
        #: the broadcasts: the agents' data intake, with one mailbox for every sender
        self.intake = Intake(n=n, max_sender=most, who=None)
        self._box = Mailbox(-1, self.rejects, self.intake)
        self.intake.listen(None, self._box)
        #: telemetry
        self.inbound = InboundFilter(n=n, max_sender=most, counts=self.rejects)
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

    @property
    def heard(self) -> int:
        """Event broadcasts received (deliveries of the data subscriptions)."""
        return self.intake.deliveries

    # -- sinks ----------------------------------------------------------------------------------
    def on_event(self, payload: bytes, attachment: bytes | None, recv_ns: int,
                 sender: int | None = None) -> None:
        """An event broadcast (any thread: append only); ``sender``: the key's agent."""
        self.intake.inbox.put(payload, attachment, recv_ns, sender)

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
        if self.start is not None:
            self.intake.set_steps(int(self.start.steps))
        for m, _, send_ns, rx in self._box.take():
            if m.kind != Kind.ETA:
                continue
            new.append(EventRecord(int(m.sender), int(m.step), int(m.index), send_ns, rx,
                                   vector_size(len(m.values))))   # its payload's length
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
                transport.subscribe(key(k, "eta", i), self.intake.inbox.sink_for(i))
            transport.subscribe(key(k, "telemetry", i), bridge.sink(self._telemetry_sink(i)))

    def _telemetry_sink(self, i: int) -> Callable[[bytes, bytes | None, int], None]:
        return lambda p, a, r: self.on_telemetry(p, a, r, i)


def trace_of(problem: Problem, agent: int, raw: bytes, spec: TraceSpec | None = None
             ) -> dict[str, Any] | None:
    """``raw`` as agent ``agent``'s trace (:func:`~.trace.load_trace`, within what the plan
    allows; with ``spec``, checked against the run: :func:`~.validate.check_trace`), or
    ``None``."""
    try:
        tr = load_trace(raw, max_bytes=trace_byte_limit(problem, agent))
    except Exception:  # noqa: BLE001 - whatever a reply holds, it is not a trace of this agent
        return None
    if tr.get("agent") != agent:
        return None
    return tr if spec is None or check_trace(tr, spec) is None else None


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


def status_problems(got: dict[int, list[StatusRecord]], ids: Iterable[int], digest: int, *,
                    run_id: str | None = None, pids: dict[int, int] | None = None) -> str | None:
    """What is wrong with the agents' status replies before a start, as one message (``None``:
    nothing): an agent run by two processes, a different scenario or run, an answer from a
    process this runner did not launch (``pids``: the pid of each agent it launched on this
    host), no reply."""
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
    if run_id is not None:
        other = [f"{i} ({sts[0].run_id!r})" for i, sts in sorted(got.items())
                 if not any(st.run_id == run_id for st in sts)]
        if other:
            return f"agents of another run answered: {', '.join(other)}; this run is {run_id!r}"
    if pids:
        here = socket.gethostname()
        stray = [f"{i} (pid {sts[0].pid} on {sts[0].host}, launched: pid {pids[i]})"
                 for i, sts in sorted(got.items()) if i in pids
                 and not any(st.pid == pids[i] and st.host == here for st in sts)]
        if stray:
            return (f"agents answered from processes this runner did not launch: "
                    f"{', '.join(stray)}; is another runner using this run id?")
    missing = sorted(set(ids) - set(got))
    return f"no status from agents {', '.join(map(str, missing))}" if missing else None
