"""One agent's lifecycle over an injected transport and clock: :class:`AgentProcess`.

Stages (each set-up undone in reverse order by :meth:`AgentProcess.close`)::

    declare: ctl subscriber, data subscribers, publishers, queryables, presence watch
    -> token alive/<id>                        (joined: my subscriptions are declared)
    wait until alive/runner and alive/<j> of every agent j that listens to me are seen
    (no control key in the options: fetch it from the runner's plan queryable)
    -> token ready/<id>                        (whoever I publish to knows my route)
    wait for the runner's StartMessage (tag verified, then the plan digest checked)
    TaskGroup: step loop | telemetry (+ a checkpoint every few s) | abort watch (stop, runner
    gone)
    grace period, final telemetry, linger until the runner's stop (trace queryable stays up)
    close: write --trace-out, undeclare (the transport)

An injected kill (``docs/faults.md``) ends the step loop at its step: the agent writes its trace
with its whole state (:func:`~etswarm.agents.runtime.rejoin.checkpoint`) and dies (a real process
SIGKILLs itself, so its links drop as in a crash). A restarted agent (``--rejoin``) skips the
start handshake: it declares, takes the start from the runner's queryable, resumes from that
checkpoint (:func:`~etswarm.agents.runtime.rejoin.rejoin_plan`) and runs to the end like the others.

The transport is a :class:`~etswarm.agents.transport.base.Transport`: a Zenoh session in a real run
(:func:`run_agent`), a :class:`~etswarm.agents.transport.memory.MemoryTransport` in tests and
in-process swarms. Transport sinks never block: data publications are appended to the
process's :class:`~etswarm.agents.runtime.intake.Intake` (one subscription per neighbour key for
all the agents of a host) by a sink bound to the neighbour whose key they came on, decoded and
filtered there once, and handed to the :class:`~etswarm.agents.runtime.intake.Mailbox` of each
local follower that listens (a refusal is counted for each of them); control, presence and
queries go to the loop through :class:`~etswarm.agents.runtime.bridge.LoopBridge`, control
through the agent's own :class:`~etswarm.protocol.wire.inbound.InboundFilter` (the HMAC tag of
:mod:`etswarm.protocol.wire.control` first, see :mod:`.control`). Reject counts by reason go into
the trace's meta and, as a total, into the telemetry; the process's data-path counters into the
meta's ``process_rx``.
"""

from __future__ import annotations

import asyncio
import logging
import os
import socket
import time

from etswarm.agents.records.journal import TraceFile
from etswarm.agents.records.trace import TraceRecorder
from etswarm.agents.runtime.agent import AgentKilledError, FollowerAgent, LeaderAgent
from etswarm.agents.runtime.clock import Clock, StepSchedule
from etswarm.agents.runtime.control import (
    ControlChannel,
    ControlKeyError,
    fetch_control_key,
    read_control_key_file,
)
from etswarm.agents.runtime.host import HostContext, ScopedTransport
from etswarm.agents.runtime.intake import Mailbox
from etswarm.agents.runtime.lifecycle import wait_first
from etswarm.agents.runtime.options import (
    EXIT_ABORTED,
    EXIT_FAILED,
    EXIT_KILLED,
    EXIT_OK,
    AgentError,
    AgentOptions,
)
from etswarm.agents.runtime.rejoin import RejoinPlan, checkpoint, rejoin_plan, restore_leader
from etswarm.agents.runtime.steps import PRE_ROLL
from etswarm.agents.transport.base import Query, Transport
from etswarm.protocol.errors import SpecError
from etswarm.protocol.pacing import Pacing
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.control import sign_reply
from etswarm.protocol.wire.idranges import check_agent_ids
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.keys import RUNNER, key
from etswarm.protocol.wire.messages import (
    ChunkHeader,
    StartMessage,
    VectorMessage,
    encode_send_time,
    split_chunks,
)
from etswarm.protocol.wire.rejects import RejectCounts
from etswarm.protocol.wire.status import StatusRecord

__all__ = ["AgentProcess", "run_agent_over", "PRE_ROLL", "TRACE_CHUNK"]

log = logging.getLogger("etswarm.agent")

#: a trace is sent as query replies of at most this many bytes (each with a chunk header)
TRACE_CHUNK = 32 * 1024


class AbortedError(Exception):
    """The runner stopped the run (or vanished) before this agent finished."""




class AgentProcess:
    """One agent (the leader, id 0, or a follower) over ``transport``; :meth:`run` is the whole
    lifecycle, :meth:`close` its clean-up."""

    def __init__(self, problem: Problem, opts: AgentOptions, transport: Transport,
                 clock: Clock, host: HostContext | None = None):
        try:
            check_agent_ids((opts.agent_id,), problem.N, field="agent id")
        except SpecError as exc:
            raise AgentError(exc.message) from None
        self.host = host if host is not None else HostContext(transport, clock)
        # its own declarations on the shared session: undone alone when it dies in a host
        self.transport: ScopedTransport = ScopedTransport(transport)
        self.problem, self.opts, self.clock = problem, opts, clock
        self.id = opts.agent_id
        self.run_id = opts.run_id
        self.bridge = self.host.bridge
        self.rejects = RejectCounts()
        self.inbound = InboundFilter(n=problem.n, max_sender=problem.N, run_id=opts.run_id,
                                     counts=self.rejects)
        self.ctl = ControlChannel(self.bridge.loop, self.inbound, f"agent {self.id}")
        secret = opts.control_key
        if secret is None and opts.control_key_file is not None:
            try:
                secret = read_control_key_file(opts.control_key_file, opts.run_id,
                                               problem.digest)
            except ControlKeyError as exc:
                raise AgentError(f"--control-key-file {opts.control_key_file}: {exc}") from None
        if secret is not None:
            self.ctl.set_key(secret)
        self.presence = self.host.presence
        #: a follower's share of the process's data intake (one subscription per key, one
        #: decode per publication, however many agents of the host listen)
        self.intake = self.host.intake(opts.run_id, problem.n, problem.N, f"follower {self.id}")
        self.mailbox = Mailbox(self.id, self.rejects, self.intake) if self.id > 0 else None
        self.agent: FollowerAgent | LeaderAgent | None = None
        self.trace: TraceRecorder | None = None
        self.state = "joining"
        self.rejoined: RejoinPlan | None = None
        self.trace_file = TraceFile(opts.trace_out)
        self._checkpointed_ns = clock.now_ns()

    # -- declarations ---------------------------------------------------------------------------
    def _k(self, kind: str, who: int | str | None = None) -> str:
        return key(self.run_id, kind, who)

    def declare(self) -> None:
        t, b = self.transport, self.bridge
        t.subscribe(self._k("ctl"), b.sink(self.ctl.on_ctl))
        if self.mailbox is not None:     # the host subscribes once per neighbour's key
            for j in self.problem.in_neighbours(self.id):
                t.keep(self.mailbox.intake.listen(
                    j, self.mailbox, self._k("v") if j == 0 else self._k("eta", j)))
        own = self._k("v") if self.id == 0 else self._k("eta", self.id)
        # a packed host's broadcasts of one tick go out batched (docs/swarm.md, packed hosts)
        self.data_pub = t.publisher(own, realtime=True, batched=self.host.agents > 1)
        self.tele_pub = t.publisher(self._k("telemetry", self.id), reliable=False)
        t.queryable(self._k("trace", self.id), b.sink(self._answer_trace))
        t.queryable(self._k("status", self.id), b.sink(self._answer_status))
        self.host.watch_run(self.run_id)       # one liveliness watch per process
        t.token(self._k("alive", self.id))

    def publish(self, payload: bytes, send_ns: int) -> None:
        self.data_pub.put(payload, encode_send_time(send_ns))

    # -- queryables (answered on the loop) --------------------------------------------------------
    def status(self) -> StatusRecord:
        a = self.agent
        pred = None
        if a is not None and self.state == "running":
            if isinstance(a, FollowerAgent):   # none before its first neighbour's event
                pred = (a.obs.k, int(a.obs.pred_step[0]), tuple(float(x) for x in a.obs.pred[0])
                        ) if a.obs.pred_step[0] >= 0 else None
            else:
                pred = (a.gen.k, a.gen.k, tuple(float(x) for x in a.gen.v))
        return StatusRecord(self.id, "leader" if self.id == 0 else "follower", os.getpid(),
                            socket.gethostname(), self.run_id, self.problem.digest, self.state,
                            a.step if a else 0, pred)

    def _signed(self, reply_key: str, payload: bytes, header: ChunkHeader) -> bytes:
        """A reply's attachment: its chunk header, and the tag that binds it to the runner
        whose control key this agent holds (:func:`~etswarm.protocol.wire.control.sign_reply`;
        none before the key is known)."""
        secret = self.inbound.control_key
        head = header.encode()
        return head if secret is None else sign_reply(secret, reply_key, payload, head)

    def _answer_status(self, query: Query) -> None:
        try:
            k, payload = self._k("status", self.id), self.status().encode()
            query.reply(k, payload, self._signed(k, payload, ChunkHeader(0, 1)))
        except Exception as exc:  # noqa: BLE001 - a failed reply must not kill the agent
            log.warning("status reply failed: %s", exc)
        finally:
            query.drop()

    def _answer_trace(self, query: Query) -> None:
        """Reply with the trace in chunks of :data:`TRACE_CHUNK` bytes (each with its chunk
        header): large payloads then also pass the lowlatency transport."""
        try:
            if self.trace is None:
                query.reply_err(f"agent {self.id} has not started")
            else:
                k = self._k("trace", self.id)
                for header, part in split_chunks(self._trace_bytes(), TRACE_CHUNK):
                    query.reply(k, part, self._signed(k, part, header))
        except Exception as exc:  # noqa: BLE001
            log.warning("trace reply failed: %s", exc)
        finally:
            query.drop()

    def _note_process_rx(self) -> None:
        """The process's data-path counters as they are now into the trace's meta
        (``process_rx``: :meth:`~etswarm.agents.runtime.intake.Intake.stats`; the same for every
        agent of a packed host)."""
        if self.trace is not None:
            self.trace.meta["process_rx"] = self.intake.stats()

    def _trace_bytes(self) -> bytes:
        assert self.trace is not None
        self._note_process_rx()
        return self.trace.to_npz_bytes()

    # -- stages ---------------------------------------------------------------------------------
    async def wait_ready(self) -> None:
        needed: set[int | str] = {RUNNER, *self.problem.out_neighbours(self.id)}
        try:
            async with asyncio.timeout(self.opts.ready_timeout):
                await self.presence.wait_for("alive", needed)
        except TimeoutError:
            missing = sorted(map(str, self.presence.missing("alive", needed)))
            raise AgentError(f"agent {self.id}: after {self.opts.ready_timeout:g} s still no "
                             f"liveliness from {', '.join(missing)}") from None
        if self.inbound.control_key is None:
            try:
                secret = await self.host.control_key(self.run_id, lambda: fetch_control_key(
                    self.transport, self.run_id, self.problem.digest, inbound=self.inbound,
                    timeout=self.opts.ready_timeout))
            except ControlKeyError as exc:
                raise AgentError(f"agent {self.id}: {exc}") from None
            log.info("agent %d: control key from the runner's plan queryable (trust on "
                     "first use)", self.id)
            self.ctl.set_key(secret)
        self._warm_up()
        self.transport.token(self._k("ready", self.id))
        self.state = "ready"

    def _warm_up(self, full: bool = True) -> None:
        """Pay first-use costs before t0, without sending anything: the transport resolves the
        data publisher's route; ``full``: Python also runs one step of the observer on a
        throw-away copy and encodes its broadcast (in a packed host one agent per pre-roll tick
        does: the code is then warm for all)."""
        self.data_pub.warm()
        if self.id > 0 and full:
            obs = self.problem.follower(self.id)
            b = obs.decide()
            if b is not None:
                VectorMessage.from_broadcast(b).encode()
            obs.update()

    def _runner_gone(self) -> asyncio.Event:
        return self.presence.gone("alive", RUNNER)

    async def wait_start(self) -> StartMessage:
        which = await wait_first(self.ctl.start, self._runner_gone(), self.ctl.stop,
                                 timeout=self.opts.start_timeout)
        if which is None:
            raise AgentError(f"agent {self.id}: no start from the runner within "
                             f"{self.opts.start_timeout:g} s")
        if which != 0:
            raise AbortedError("the runner stopped or left before the start")
        start = self.ctl.start.result()
        if start.digest != self.problem.digest:
            raise AgentError(f"agent {self.id}: the runner's scenario (digest "
                             f"{start.digest:016x}) is not mine ({self.problem.digest:016x}); "
                             "start every agent with the same scenario")
        return start

    def build(self, start: StartMessage, rejoin: RejoinPlan | None = None) -> StepSchedule:
        p, steps = self.problem, int(start.steps)
        meta = {"run_id": self.run_id, "pid": os.getpid(), "host": socket.gethostname(),
                "digest": f"{p.digest:016x}", "steps": steps, "h": p.h,
                "time_scale": Pacing.of_period(p.h, start.period_ns).time_scale,
                "period_ns": start.period_ns,
                "window": start.window, "epoch_ns": start.epoch_ns, "scenario": p.name}
        kill = None if rejoin else p.faults.kill_of(self.id)
        if rejoin is None:
            self.trace = TraceRecorder(self.id, steps=steps, n=p.n, meta=meta)
        else:
            self.trace = rejoin.trace
            self.rejects.update(rejoin.trace.rejects)    # what it refused in its earlier lives
        self.trace.rejects = self.rejects          # what the filter refused, before and after
        self.inbound.steps = steps
        if self.id == 0:
            gen = p.leader()
            if rejoin is not None:
                restore_leader(gen, rejoin.snapshot, rejoin.step)
            self.agent = LeaderAgent(gen, publish=self.publish, clock=self.clock,
                                     trace=self.trace, kill=kill)
        else:
            obs = p.follower(self.id)
            if rejoin is not None:
                obs.restore(rejoin.snapshot)
                obs.resume(rejoin.step, rejoin.predictions)
            self.host.join_bank(self.run_id, obs)
            self.agent = FollowerAgent(obs, max_sender=p.N, publish=self.publish,
                                       clock=self.clock, trace=self.trace, mailbox=self.mailbox,
                                       faults=p.faults, kill=kill)
        return self.host.schedule(start.epoch_ns, start.period_ns, start.window)

    @property
    def telemetry_period(self) -> float:
        return self.opts.telemetry_period

    def send_telemetry(self) -> None:
        if self.agent is not None:
            try:
                self.tele_pub.put(self.agent.telemetry().encode())
            except Exception as exc:  # noqa: BLE001 - telemetry is best effort
                log.debug("telemetry: %s", exc)

    def checkpoint_due(self, now_ns: int) -> bool:
        period = self.opts.checkpoint_period
        return (self.opts.trace_out is not None and period > 0 and self.trace is not None
                and now_ns - self._checkpointed_ns > period * 1e9)

    def checkpoint(self, now_ns: int) -> None:
        """The trace's growth to its journal (agents.journal: raw bytes, fast); the host's
        telemetry task calls it when :meth:`checkpoint_due`."""
        self._checkpointed_ns = now_ns
        assert self.trace is not None
        self.trace_file.checkpoint(self.trace)

    async def _abort_watch(self) -> None:
        which = await wait_first(self._runner_gone(), self.ctl.stop)
        raise AbortedError("the runner left" if which == 0 else "the runner stopped the run")

    async def run_steps(self, start: StartMessage, schedule: StepSchedule) -> None:
        assert self.agent is not None and self.trace is not None
        self.state = "running"
        log.info("agent %d running: %d steps of %.6g ms", self.id, start.steps,
                 start.period_ns / 1e6)
        self.trace.meta["cpu_start_s"] = time.process_time()
        self._checkpointed_ns = self.clock.now_ns()
        async with asyncio.TaskGroup() as tg:
            watch = tg.create_task(self._abort_watch())
            with self.host.running(self):      # telemetry (+ checkpoints), by the host
                # on the process's one step loop: PRE_ROLL warm-up ticks before t0 (sending
                # nothing), the steps, then grace: one more window for the last broadcasts,
                # and the leftovers are counted (agent.finish)
                await self.host.steps.run(self.agent, schedule, int(start.steps),
                                          warm=self._warm_up, grace=True, pre_roll=PRE_ROLL)
            watch.cancel()
        self.state = "done"
        self.trace.meta["cpu_s"] = time.process_time()  # whole process, set-up included
        self.send_telemetry()

    async def linger(self) -> None:
        """Keep the trace queryable up until the runner says stop (or leaves)."""
        await wait_first(self._runner_gone(), self.ctl.stop, timeout=self.opts.linger_timeout)

    async def _rejoin(self) -> tuple[StartMessage, StepSchedule]:
        self.state = "rejoining"
        try:
            start, _, plan = await rejoin_plan(self.problem, self.transport, run_id=self.run_id,
                                               agent_id=self.id, trace_path=self.opts.trace_out,
                                               clock=self.clock, inbound=self.inbound)
        except RuntimeError as exc:
            raise AgentError(str(exc)) from None
        self.rejoined = plan
        log.info("agent %d rejoins at step %d (planned %d), %d predictors from neighbours",
                 self.id, plan.step, plan.planned, len(plan.predictions))
        return start, self.build(start, plan)

    def _die(self, exc: AgentKilledError) -> int:
        """An injected kill: the whole state to the trace file, then the process dies."""
        assert self.trace is not None and self.agent is not None
        self.state = "killed"
        self.trace.meta.update({"killed_at_step": exc.step, "died_unix_ns":
                                self.clock.unix_now_ns()})
        lives = self.trace.meta.setdefault("incarnations", [{"from": 0, "to": None}])
        lives[-1]["to"] = exc.step
        state = self.agent.obs if isinstance(self.agent, FollowerAgent) else self.agent.gen
        self._note_process_rx()
        self.trace_file.write(checkpoint(self.trace, state))
        log.warning("agent %d: %s", self.id, exc)
        if self.opts.on_kill is not None:
            self.opts.on_kill()
        return EXIT_KILLED

    async def run(self) -> int:
        """The whole lifecycle; the exit code (:data:`EXIT_OK`, :data:`EXIT_ABORTED`,
        :data:`EXIT_KILLED`)."""
        self.declare()
        await self.wait_ready()
        log.info("agent %d ready", self.id)
        try:
            if self.opts.rejoin:
                start, schedule = await self._rejoin()
            else:
                start = await self.wait_start()
                schedule = self.build(start)
            await self.run_steps(start, schedule)
        except (AbortedError, AgentKilledError, ExceptionGroup) as exc:
            why = _only_aborted(exc)
            if isinstance(why, AgentKilledError):
                return self._die(why)
            log.warning("agent %d: %s", self.id, why)
            self.state = "aborted"
            return EXIT_ABORTED
        log.info("agent %d done: %d steps", self.id, self.agent.step if self.agent else 0)
        await self.linger()
        return EXIT_OK

    def close(self) -> None:
        """Write the trace (``--trace-out``), then undeclare this agent's declarations (its
        liveliness token vanishes); the session is closed by its owner."""
        if self.trace is not None:
            self.trace.meta["cpu_s"] = time.process_time()
            self.trace_file.write(self._trace_bytes())
        self.transport.close()


def _only_aborted(exc: BaseException) -> AbortedError | AgentKilledError:
    """The :class:`AbortedError` (or injected kill) inside ``exc`` (a TaskGroup's group);
    re-raise anything else."""
    if isinstance(exc, AbortedError | AgentKilledError):
        return exc
    assert isinstance(exc, BaseExceptionGroup)
    match, rest = exc.split((AbortedError, AgentKilledError))
    if rest is not None or match is None:
        raise exc
    return _only_aborted(match.exceptions[0])


async def run_agent_over(problem: Problem, opts: AgentOptions, transport: Transport,
                         clock: Clock, host: HostContext | None = None) -> int:
    """Run one agent to the end over ``transport`` (which the caller closes; ``host``: the
    process's shared :class:`~etswarm.agents.runtime.host.HostContext`, one of its own if ``None``);
    its exit code."""
    proc: AgentProcess | None = None
    try:
        proc = AgentProcess(problem, opts, transport, clock, host)
        return await proc.run()
    except AgentError as exc:
        log.error("%s", exc)
        return EXIT_FAILED
    finally:
        if proc is not None:
            proc.close()
