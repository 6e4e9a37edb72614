"""Several agents in one process (a packed host): :class:`HostContext` and :class:`ScopedTransport`.

Like composable nodes in a ROS 2 component container, the K agents of a packed host share what
is per process and keep what is per agent. Shared (:class:`HostContext`): the event loop, the
one transport session, the clock, the one :class:`~etswarm.agents.runtime.steps.StepLoop` (one
timer: per step one wake-up for all K agents, instead of K), one liveliness watch of the run (each
token change reaches the process once, not K times), the control key fetched once, one telemetry
task (K telemetry publications a period, checkpoints of the K traces staggered over the periods),
and one data intake (:class:`~etswarm.agents.runtime.intake.Intake`: one subscriber per data key
the host's agents need, each publication received, decoded and filtered once and handed to every
local agent that listens to its sender).
Per agent (a :class:`HostMember`, the agent's process object): its observer state machine and
predictors, its mailbox of the intake and its reject counts, its control filter, its own
publishers, control subscriber, queryables and liveliness tokens on its own keys
(:mod:`etswarm.protocol.wire.keys`) — so the network sees exactly the traffic of K separate
processes (one put per event; a session gets a publication once however many of its
subscribers match it); agents of one host still talk through the session (no
shortcut past the wire), so latency, misses and the bound check mean the same. Each agent
declares through its own :class:`ScopedTransport`: when one agent of a host dies (an injected
kill) its declarations go — its liveliness token vanishes, it leaves the intake (the last
listener of a key undeclares its subscriber) — and the others run on.

:func:`run_agents_over` runs K agents to the end over one transport; a lone agent is the case
K = 1 of the same code.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections.abc import Awaitable, Callable, Iterator
from typing import Any, Protocol

from etswarm.agents.runtime.bridge import LoopBridge, Presence
from etswarm.agents.runtime.clock import Clock, StepSchedule
from etswarm.agents.runtime.intake import Intake
from etswarm.agents.runtime.steps import StepLoop
from etswarm.agents.transport.base import (
    Declared,
    PresenceSink,
    Publisher,
    Query,
    Reply,
    Sink,
    Transport,
)
from etswarm.protocol.observer import FollowerObserver, ObserverBank
from etswarm.protocol.wire.keys import key

__all__ = ["HostContext", "HostMember", "ScopedTransport", "auto_agents_per_process",
           "CHECKPOINT_SHARE", "TELEMETRY_SLICE", "TELEMETRY_RATE"]

log = logging.getLogger("etswarm.agent")

#: a telemetry round checkpoints at most this share of a host's agents (at least one): the
#: journal writes of K agents are spread over rounds instead of stalling one tick
CHECKPOINT_SHARE = 1 / 8
#: a host sends the telemetry of at most this many agents per wake-up of its telemetry task
TELEMETRY_SLICE = 50
#: ... and at most this many telemetry messages a second (the runner decodes every one): a host
#: of K agents sends each one's every max(telemetry period, K / TELEMETRY_RATE) seconds
TELEMETRY_RATE = 200.0


def auto_agents_per_process(agents: int, cores: int) -> int:
    """K for ``--agents-per-process auto``: ``ceil(agents / P)`` with ``P = max(2, cores)``
    processes, and at most 25 agents per core-sized process when there are more cores than
    needed (``P = min(max(2, cores), ceil(agents / 25))``, at least 1). On 2 cores: 51 agents
    -> K = 26 (2 processes), 201 -> 101, 1001 -> 501. Every process has one timer and one
    session, so fewer processes cost fewer wake-ups; two keep both cores busy."""
    if agents <= 1:
        return 1
    procs = max(1, min(max(2, cores), math.ceil(agents / 25)))
    return math.ceil(agents / procs)


class ScopedTransport:
    """One agent's view of the shared ``base`` session: declares through it, remembers what it
    declared, and :meth:`close` undeclares only that (newest first); the session stays."""

    def __init__(self, base: Transport):
        self.base = base
        self._decls: list[Declared | Publisher] = []
        self.closed = False

    def keep(self, d: Any) -> Any:
        """Undo ``d`` (anything with ``undeclare``) with this agent's declarations."""
        if d is not None and hasattr(d, "undeclare"):
            self._decls.append(d)
        return d

    def publisher(self, key: str, *, realtime: bool = False, reliable: bool = True,
                  batched: bool = False) -> Publisher:
        return self.keep(self.base.publisher(key, realtime=realtime, reliable=reliable,
                                             batched=batched))

    def put(self, key: str, payload: bytes) -> None:
        self.base.put(key, payload)

    def subscribe(self, key_expr: str, sink: Sink) -> Declared:
        return self.keep(self.base.subscribe(key_expr, sink))

    def token(self, key: str) -> Declared:
        return self.keep(self.base.token(key))

    def watch_presence(self, key_expr: str, sink: PresenceSink) -> Declared:
        return self.keep(self.base.watch_presence(key_expr, sink))

    def queryable(self, key: str, handler: Callable[[Query], None]) -> Declared:
        return self.keep(self.base.queryable(key, handler))

    async def query(self, selector: str, timeout: float) -> list[Reply]:
        return await self.base.query(selector, timeout)

    def close(self) -> None:
        """Undeclare this agent's declarations (its token vanishes); not the session."""
        if self.closed:
            return
        self.closed = True
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):   # the session may be closing already
                d.undeclare()   # type: ignore[union-attr]
        self._decls.clear()


class HostMember(Protocol):
    """What the host needs of each agent it runs: its id, and its share of the host's rounds
    (telemetry every ``telemetry_period`` s, checkpoints when due)."""

    @property
    def id(self) -> int: ...

    @property
    def telemetry_period(self) -> float: ...

    def send_telemetry(self) -> None: ...

    def checkpoint_due(self, now_ns: int) -> bool: ...

    def checkpoint(self, now_ns: int) -> None: ...


class HostContext:
    """What the agents of one process share (see the module docstring)."""

    def __init__(self, transport: Transport, clock: Clock, name: str | None = None,
                 agents: int = 1):
        self.transport, self.clock = transport, clock
        self.name = name          # for log lines, e.g. "host of agents 1-25"
        self.agents = agents      # how many agents the process hosts (K)
        self.bridge = LoopBridge(asyncio.get_running_loop())
        self.presence = Presence()
        self.steps = StepLoop(clock)
        self._watching: set[str] = set()
        self._keys: dict[str, asyncio.Task[bytes]] = {}
        self._running: dict[int, HostMember] = {}
        self._tel: asyncio.Task[None] | None = None
        self._turn = 0
        self._schedules: dict[tuple[int, float, float], StepSchedule] = {}
        self._intakes: dict[str, Intake] = {}
        self._banks: dict[str, ObserverBank] = {}

    def intake(self, run_id: str, n: int, max_sender: int, who: str = "agent") -> Intake:
        """The process's data intake of run ``run_id``, made by the first agent that asks (its
        log lines name the host, else ``who``); its subscriptions are on the shared session."""
        it = self._intakes.get(run_id)
        if it is None:
            it = self._intakes[run_id] = Intake(n=n, max_sender=max_sender, run_id=run_id,
                                                subscribe=self.transport.subscribe,
                                                who=self.name or who)
        return it

    def join_bank(self, run_id: str, obs: FollowerObserver) -> None:
        """Put follower ``obs`` in the process's one observer bank of run ``run_id``: the
        followers of the process are then advanced together, one set of array operations per
        step for all (the same numbers as one by one: :class:`ObserverBank`)."""
        bank = self._banks.get(run_id)
        if bank is None:
            bank = self._banks[run_id] = ObserverBank(obs.E, obs.Phi)
        bank.join(obs)

    def schedule(self, epoch_unix_ns: int, period_ns: float, window: float) -> StepSchedule:
        """The step schedule of a start (``epoch`` a Unix time), mapped to the clock once for
        all agents: they then share one :class:`StepLoop` group, i.e. one timer."""
        sid = (int(epoch_unix_ns), float(period_ns), float(window))
        sch = self._schedules.get(sid)
        if sch is None:
            sch = self._schedules[sid] = StepSchedule(self.clock.from_unix(sid[0]), sid[1],
                                                      sid[2])
        return sch

    def watch_run(self, run_id: str) -> None:
        """Watch the run's liveliness tokens (once per process, whoever asks first)."""
        if run_id not in self._watching:
            self._watching.add(run_id)
            self.transport.watch_presence(key(run_id, "alive", "*"),
                                          self.bridge.sink(self.presence.on_change))

    async def control_key(self, run_id: str, fetch: Callable[[], Awaitable[bytes]]) -> bytes:
        """The run's control key, fetched once for all agents (``fetch``: the first one's)."""
        task = self._keys.get(run_id)
        if task is None or (task.done() and task.exception() is not None):
            task = self._keys[run_id] = asyncio.ensure_future(fetch())
        return await asyncio.shield(task)

    @contextlib.contextmanager
    def running(self, proc: HostMember) -> Iterator[None]:
        """While ``proc`` steps, it is in the host's telemetry (and checkpoint) rounds."""
        self._running[proc.id] = proc
        if self._tel is None or self._tel.done():
            self._tel = asyncio.get_running_loop().create_task(
                self._telemetry(proc.telemetry_period))
        try:
            yield
        finally:
            self._running.pop(proc.id, None)
            if not self._running and self._tel is not None:
                self._tel.cancel()
                self._tel = None

    async def _telemetry(self, period: float) -> None:
        """Every ``period`` s (longer for a large host, :data:`TELEMETRY_RATE`): every running
        agent's telemetry (in slices of at most :data:`TELEMETRY_SLICE` agents spread over the
        period), then the checkpoints that are due (at most :data:`CHECKPOINT_SHARE` of the
        agents per round, in turn)."""
        while self._running:
            procs = list(self._running.values())
            period_k = max(period, len(procs) / TELEMETRY_RATE)
            slices = max(1, math.ceil(len(procs) / TELEMETRY_SLICE))
            for j in range(slices):            # a slice per wake-up: no long stall of a tick
                for p in procs[j::slices]:
                    p.send_telemetry()
                await asyncio.sleep(period_k / slices)
            budget = max(1, math.ceil(len(procs) * CHECKPOINT_SHARE))
            now = self.clock.now_ns()
            for j in range(len(procs)):
                if budget == 0:
                    break
                p = procs[(self._turn + j) % len(procs)]
                if p.checkpoint_due(now):
                    p.checkpoint(now)
                    budget -= 1
            self._turn += 1
