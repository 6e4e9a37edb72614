"""One agent as its own OS process over Zenoh: set-up, readiness, start, steps, trace, shutdown.

Lifecycle (each stage undone in reverse order in ``finally``)::

    open session -> declare ctl subscriber, data subscribers, publishers, queryables,
    liveliness subscriber -> token alive/<id>   (joined: my subscriptions are declared)
    wait until alive/runner and alive/<j> of every agent j that listens to me are seen
    -> token ready/<id>                           (whoever I publish to knows my route)
    wait for the runner's StartMessage (checks the plan digest)
    TaskGroup: step loop | telemetry | abort watch (stop, runner gone)
    grace period, final telemetry, linger until the runner's stop (trace queryable stays up)
    write --trace-out, undeclare, close the session

Zenoh callbacks never call Zenoh and never block: data payloads are appended to the follower's
:class:`~agents.agent.Inbox` with their receive time; control, liveliness and queries are handed
to the loop with ``call_soon_threadsafe``. SIGINT/SIGTERM cancel the main task, so the same
``finally`` closes the session and writes the trace. A child of the runner also asks the kernel
for SIGTERM when its parent dies (``prctl(PR_SET_PDEATHSIG)``) and stops when the runner's
liveliness token disappears, so no agent outlives its run.
"""

from __future__ import annotations

import asyncio
import contextlib
import ctypes
import json
import logging
import os
import signal
import socket
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from etswarm.protocol.keys import RUNNER, key, parse_key
from etswarm.protocol.messages import (
    Kind,
    MessageError,
    StartMessage,
    StopMessage,
    VectorMessage,
    decode,
)

from .agent import FollowerAgent, Inbox, LeaderAgent
from .clock import Clock, StepSchedule, real_clock
from .lifecycle import run_until_signal
from .plan import SwarmPlan
from .trace import TraceRecorder
from .zenoh_config import LOOPBACK_ANY_PORT, make_config

__all__ = ["AgentOptions", "AgentError", "run_agent", "agent_main", "load_any_plan",
           "set_parent_death_signal", "set_realtime_priority"]

log = logging.getLogger("etswarm.agent")

EXIT_OK, EXIT_FAILED, EXIT_ABORTED = 0, 1, 3
#: ticks before t0 at which an agent wakes (and computes on a throw-away copy) without sending:
#: at t0 every agent broadcasts at once, and a process woken from a long idle is slow
PRE_ROLL = 5
#: a trace is sent as query replies of at most this many bytes (see ``_answer_trace``)
TRACE_CHUNK = 32 * 1024


class AgentError(RuntimeError):
    """The agent cannot take part (timeout, wrong scenario); the message says why."""


class _AbortedError(Exception):
    """The runner stopped the run (or vanished) before this agent finished."""


@dataclass
class AgentOptions:
    """Command-line options of ``etswarm agent`` (see :func:`agents.cli.add_arguments`)."""

    agent_id: int
    run_id: str = "default"
    mode: str = "peer"               # "peer" (mesh) or "client" (star around a router runner)
    connect: list[str] = field(default_factory=list)
    listen: list[str] = field(default_factory=lambda: [LOOPBACK_ANY_PORT])
    multicast: bool = False
    multicast_interface: str | None = None
    lowlatency: bool = False
    parent_pid: int | None = None
    trace_out: Path | None = None
    ready_timeout: float = 30.0
    start_timeout: float = 120.0
    linger_timeout: float = 30.0
    telemetry_period: float = 0.25
    rt_priority: int | None = None   # SCHED_FIFO priority (needs root or CAP_SYS_NICE)

    def zenoh_config(self) -> zenoh.Config:
        listen = [] if self.mode == "client" else self.listen
        return make_config(listen=listen, connect=self.connect, mode=self.mode,
                           multicast=self.multicast,
                           multicast_interface=self.multicast_interface,
                           lowlatency=self.lowlatency)


def load_any_plan(path: str | Path) -> SwarmPlan:
    """A ``plan.npz`` (fast: numpy only) or a scenario TOML (via :mod:`protocol.spec`)."""
    from .plan import load_plan, plan_from_scenario

    p = Path(path)
    if p.suffix == ".npz":
        return load_plan(p)
    from etswarm.protocol.spec import load_scenario

    return plan_from_scenario(load_scenario(p))


def set_realtime_priority(priority: int) -> bool:
    """Switch this process to ``SCHED_FIFO`` at ``priority`` before any thread is started, so
    Zenoh's threads inherit it. Returns ``False`` (and logs) where it is not permitted."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, PermissionError, OSError) as exc:
        log.warning("cannot use SCHED_FIFO priority %d: %s; running at normal priority",
                    priority, exc)
        return False
    return True


def set_parent_death_signal(parent_pid: int) -> None:
    """Ask Linux for SIGTERM when the parent dies; exit now if it already has."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM, 0, 0, 0)  # PR_SET_PDEATHSIG = 1
        except OSError:
            pass
    if os.getppid() != parent_pid:
        raise SystemExit(EXIT_ABORTED)


class _Control:
    """Loop-side state fed by Zenoh callbacks (only through ``call_soon_threadsafe``)."""

    def __init__(self, loop: asyncio.AbstractEventLoop):
        self.loop = loop
        self.alive: set[int | str] = set()
        self.changed = asyncio.Event()
        self.start: asyncio.Future[StartMessage] = loop.create_future()
        self.stop = asyncio.Event()
        self.runner_gone = asyncio.Event()

    def post(self, fn: Any, *args: Any) -> None:
        """Called on a Zenoh thread: hand ``fn(*args)`` to the loop (it may be closed)."""
        with contextlib.suppress(RuntimeError):
            self.loop.call_soon_threadsafe(fn, *args)

    def on_liveliness(self, expr: str, put: bool) -> None:
        try:
            who = parse_key(expr).who
        except ValueError:
            return
        if who is None:
            return
        if put:
            self.alive.add(who)
        else:
            self.alive.discard(who)
            if who == RUNNER:
                self.runner_gone.set()
        self.changed.set()

    def on_ctl(self, payload: bytes) -> None:
        try:
            msg = decode(payload, kinds=(Kind.START, Kind.STOP))
        except MessageError as exc:
            log.warning("ignored an invalid control message: %s", exc)
            return
        if isinstance(msg, StartMessage):
            if not self.start.done():
                self.start.set_result(msg)
        elif isinstance(msg, StopMessage):
            self.stop.set()

    async def wait_alive(self, needed: set[int | str]) -> None:
        while not needed <= self.alive:
            self.changed.clear()
            await self.changed.wait()


class AgentProcess:
    """One agent inside an open Zenoh session; :meth:`run` is the whole lifecycle."""

    def __init__(self, plan: SwarmPlan, opts: AgentOptions, session: zenoh.Session,
                 clock: Clock):
        N = plan.followers
        if not 0 <= opts.agent_id <= N:
            raise AgentError(f"agent id {opts.agent_id} out of range: the scenario has the "
                             f"leader 0 and followers 1..{N}")
        self.plan, self.opts, self.session, self.clock = plan, opts, session, clock
        self.id = opts.agent_id
        self.run_id = opts.run_id
        self.loop = asyncio.get_running_loop()
        self.ctl = _Control(self.loop)
        self.inbox = Inbox()
        self.agent: FollowerAgent | LeaderAgent | None = None
        self.trace: TraceRecorder | None = None
        self.state = "joining"
        self._decls: list[Any] = []  # keep every declaration referenced (else undeclared)

    # -- declarations ---------------------------------------------------------------------------
    def _k(self, kind: str, who: int | str | None = None) -> str:
        return key(self.run_id, kind, who)

    def declare(self) -> None:
        s, ctl = self.session, self.ctl
        self._decls.append(s.declare_subscriber(
            self._k("ctl"), lambda smp: ctl.post(ctl.on_ctl, smp.payload.to_bytes())))
        if self.id > 0:
            inbox = self.inbox
            for j in self.plan.in_neighbours(self.id):
                k = self._k("v") if j == 0 else self._k("eta", j)
                self._decls.append(s.declare_subscriber(k, lambda smp: inbox.put(
                    smp.payload.to_bytes(), _attachment_ns(smp), time.time_ns())))
        own = self._k("v") if self.id == 0 else self._k("eta", self.id)
        self.data_pub = s.declare_publisher(
            own, congestion_control=zenoh.CongestionControl.BLOCK,
            priority=zenoh.Priority.REAL_TIME, express=True,
            reliability=zenoh.Reliability.RELIABLE)
        self.tele_pub = s.declare_publisher(
            self._k("telemetry", self.id), congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.DATA_LOW)
        self._decls += [self.data_pub, self.tele_pub]
        self._decls.append(s.declare_queryable(
            self._k("trace", self.id), lambda q: ctl.post(self._answer_trace, q)))
        self._decls.append(s.declare_queryable(
            self._k("status", self.id), lambda q: ctl.post(self._answer_status, q)))
        self._decls.append(s.liveliness().declare_subscriber(
            self._k("alive", "*"),
            lambda smp: ctl.post(ctl.on_liveliness, str(smp.key_expr),
                                 smp.kind == zenoh.SampleKind.PUT),
            history=True))
        self._decls.append(s.liveliness().declare_token(self._k("alive", self.id)))

    def publish(self, payload: bytes, send_ns: int) -> None:
        self.data_pub.put(payload, attachment=send_ns.to_bytes(8, "little"))

    # -- queryables (answered on the loop) --------------------------------------------------------
    def status(self) -> dict[str, Any]:
        return {"id": self.id, "role": "leader" if self.id == 0 else "follower",
                "pid": os.getpid(), "host": socket.gethostname(), "run_id": self.run_id,
                "digest": f"{self.plan.digest:016x}", "state": self.state,
                "step": self.agent.step if self.agent else 0}

    def _answer_status(self, query: zenoh.Query) -> None:
        try:
            query.reply(self._k("status", self.id), json.dumps(self.status()))
        except Exception as exc:  # noqa: BLE001 - a failed reply must not kill the agent
            log.warning("status reply failed: %s", exc)
        finally:
            query.drop()

    def _answer_trace(self, query: zenoh.Query) -> None:
        """Reply with the trace in chunks of :data:`TRACE_CHUNK` bytes, each with the attachment
        ``<II`` (index, count): large payloads then also pass the lowlatency transport."""
        try:
            if self.trace is None:
                query.reply_err(f"agent {self.id} has not started")
            else:
                data = self.trace.to_npz_bytes()
                parts = [data[i:i + TRACE_CHUNK] for i in range(0, len(data), TRACE_CHUNK)]
                for i, part in enumerate(parts):
                    query.reply(self._k("trace", self.id), part,
                                attachment=struct.pack("<II", i, len(parts)))
        except Exception as exc:  # noqa: BLE001
            log.warning("trace reply failed: %s", exc)
        finally:
            query.drop()

    # -- stages ---------------------------------------------------------------------------------
    async def wait_ready(self) -> None:
        needed: set[int | str] = {RUNNER, *self.plan.out_neighbours(self.id)}
        try:
            async with asyncio.timeout(self.opts.ready_timeout):
                await self.ctl.wait_alive(needed)
        except TimeoutError:
            missing = sorted(map(str, needed - self.ctl.alive))
            raise AgentError(f"agent {self.id}: after {self.opts.ready_timeout:g} s still no "
                             f"liveliness from {', '.join(missing)}") from None
        self._warm_up()
        self._decls.append(self.session.liveliness().declare_token(self._k("ready", self.id)))
        self.state = "ready"

    def _warm_up(self) -> None:
        """Pay first-use costs before t0, without sending anything: Zenoh computes the route of
        the data publisher (``matching_status``), Python runs one step on a throw-away copy."""
        try:
            self.data_pub.matching_status  # noqa: B018 - resolves the publisher's route
        except zenoh.ZError as exc:
            log.debug("matching status: %s", exc)
        if self.id > 0:
            obs = self.plan.follower(self.id)
            b = obs.decide()
            if b is not None:
                VectorMessage.from_broadcast(b).encode()
            obs.update()

    async def wait_start(self) -> StartMessage:
        gone = asyncio.ensure_future(self.ctl.runner_gone.wait())
        stop = asyncio.ensure_future(self.ctl.stop.wait())
        try:
            async with asyncio.timeout(self.opts.start_timeout):
                futs: list[asyncio.Future[Any]] = [self.ctl.start, gone, stop]
                await asyncio.wait(futs, return_when=asyncio.FIRST_COMPLETED)
        except TimeoutError:
            raise AgentError(f"agent {self.id}: no start from the runner within "
                             f"{self.opts.start_timeout:g} s") from None
        finally:
            gone.cancel()
            stop.cancel()
        if not self.ctl.start.done():
            raise _AbortedError("the runner stopped or left before the start")
        start = self.ctl.start.result()
        if start.digest != self.plan.digest:
            raise AgentError(f"agent {self.id}: the runner's scenario (digest "
                             f"{start.digest:016x}) is not mine ({self.plan.digest:016x}); "
                             "start every agent with the same scenario")
        return start

    def build(self, start: StartMessage) -> StepSchedule:
        steps, n = int(start.steps), self.plan.n
        meta = {"run_id": self.run_id, "pid": os.getpid(), "host": socket.gethostname(),
                "digest": f"{self.plan.digest:016x}", "steps": steps, "h": start.h,
                "time_scale": start.time_scale, "window": start.window,
                "epoch_ns": start.epoch_ns, "scenario": self.plan.name}
        self.trace = TraceRecorder(self.id, steps=steps, n=n, meta=meta)
        if self.id == 0:
            self.agent = LeaderAgent(self.plan.leader(), publish=self.publish, clock=self.clock,
                                     trace=self.trace)
        else:
            self.agent = FollowerAgent(self.plan.follower(self.id),
                                       max_sender=self.plan.followers, publish=self.publish,
                                       clock=self.clock, trace=self.trace, inbox=self.inbox)
        return StepSchedule(self.clock.from_unix(start.epoch_ns), start.period_ns, start.window)

    def send_telemetry(self) -> None:
        if self.agent is not None:
            try:
                self.tele_pub.put(self.agent.telemetry().encode())
            except zenoh.ZError as exc:
                log.debug("telemetry: %s", exc)

    async def _telemetry_loop(self) -> None:
        while True:
            self.send_telemetry()
            await asyncio.sleep(self.opts.telemetry_period)

    async def _abort_watch(self) -> None:
        gone = asyncio.ensure_future(self.ctl.runner_gone.wait())
        stop = asyncio.ensure_future(self.ctl.stop.wait())
        try:
            await asyncio.wait([gone, stop], return_when=asyncio.FIRST_COMPLETED)
        finally:
            gone.cancel()
            stop.cancel()
        raise _AbortedError("the runner left" if self.ctl.runner_gone.is_set()
                            else "the runner stopped the run")

    async def run_steps(self, start: StartMessage, schedule: StepSchedule) -> None:
        assert self.agent is not None
        self.state = "running"
        log.info("agent %d running: %d steps of %.6g ms", self.id, start.steps,
                 start.period_ns / 1e6)
        if self.trace is not None:
            self.trace.meta["cpu_start_s"] = time.process_time()
        async with asyncio.TaskGroup() as tg:
            tel = tg.create_task(self._telemetry_loop())
            watch = tg.create_task(self._abort_watch())
            for j in range(PRE_ROLL, 0, -1):  # wake on the schedule before t0, send nothing
                await self.clock.wait_until(schedule.tick(-j))
                self._warm_up()
            await self.agent.run(schedule, int(start.steps))
            # grace: one more window for the last broadcasts, then count the leftovers
            await self.clock.wait_until(schedule.deadline(int(start.steps)))
            if isinstance(self.agent, FollowerAgent):
                self.agent.finish(int(start.steps))
            tel.cancel()
            watch.cancel()
        self.state = "done"
        if self.trace is not None:
            self.trace.meta["cpu_s"] = time.process_time()  # whole process, set-up included
        self.send_telemetry()

    async def linger(self) -> None:
        """Keep the trace queryable up until the runner says stop (or leaves)."""
        gone = asyncio.ensure_future(self.ctl.runner_gone.wait())
        stop = asyncio.ensure_future(self.ctl.stop.wait())
        try:
            await asyncio.wait([gone, stop], timeout=self.opts.linger_timeout,
                               return_when=asyncio.FIRST_COMPLETED)
        finally:
            gone.cancel()
            stop.cancel()

    async def run(self) -> int:
        self.declare()
        await self.wait_ready()
        log.info("agent %d ready", self.id)
        try:
            start = await self.wait_start()
            schedule = self.build(start)
            await self.run_steps(start, schedule)
        except (_AbortedError, ExceptionGroup) as exc:
            why = _only_aborted(exc)
            log.warning("agent %d: %s", self.id, why)
            self.state = "aborted"
            return EXIT_ABORTED
        log.info("agent %d done: %d steps", self.id, self.agent.step if self.agent else 0)
        await self.linger()
        return EXIT_OK

    def close(self) -> None:
        """Write the trace (``--trace-out``) and undeclare everything, newest first."""
        if self.trace is not None:
            self.trace.meta["cpu_s"] = time.process_time()
        if self.trace is not None and self.opts.trace_out is not None:
            try:
                self.trace.save(self.opts.trace_out)
            except OSError as exc:
                log.error("cannot write the trace to %s: %s", self.opts.trace_out, exc)
        for d in reversed(self._decls):
            with contextlib.suppress(Exception):  # the session may already be closing
                d.undeclare()
        self._decls.clear()


def _only_aborted(exc: BaseException) -> _AbortedError:
    """The :class:`_AbortedError` inside ``exc`` (a TaskGroup's group); re-raise anything else."""
    if isinstance(exc, _AbortedError):
        return exc
    assert isinstance(exc, BaseExceptionGroup)
    match, rest = exc.split(_AbortedError)
    if rest is not None or match is None:
        raise exc
    return _only_aborted(match.exceptions[0])


def _attachment_ns(sample: zenoh.Sample) -> int:
    att = sample.attachment
    if att is None:
        return 0
    b = att.to_bytes()
    return int.from_bytes(b, "little") if len(b) == 8 else 0


async def run_agent(plan: SwarmPlan, opts: AgentOptions, *,
                    conf: zenoh.Config | None = None) -> int:
    """Run one agent to the end (its exit code); the session is always closed."""
    loop = asyncio.get_running_loop()
    clock = real_clock(loop)
    session = zenoh.open(conf if conf is not None else opts.zenoh_config())
    proc: AgentProcess | None = None
    try:
        proc = AgentProcess(plan, opts, session, clock)
        return await proc.run()
    except AgentError as exc:
        log.error("%s", exc)
        return EXIT_FAILED
    finally:
        if proc is not None:
            proc.close()
        clock.close()
        session.close()


def agent_main(plan_path: str | Path, opts: AgentOptions) -> int:
    """Process entry: logging, parent-death signal, plan, signals, :func:`run_agent`."""
    logging.basicConfig(level=os.environ.get("ETSWARM_LOG", "INFO"), stream=sys.stderr,
                        format=f"%(asctime)s agent[{opts.agent_id}] %(levelname)s %(message)s")
    if opts.parent_pid is not None:
        set_parent_death_signal(opts.parent_pid)
    plan = load_any_plan(plan_path)
    if opts.rt_priority:
        set_realtime_priority(opts.rt_priority)
    code, sig = run_until_signal(lambda: run_agent(plan, opts))
    if sig is not None:
        log.info("agent %d stopped by signal %d", opts.agent_id, sig)
        return 128 + sig
    assert code is not None
    return code
