"""The swarm runner: rendezvous, start at a common epoch, watch, collect — over any transport.

:class:`Runner` orchestrates one run over a :class:`~etswarm.agents.transport.base.Transport` and a
:class:`~etswarm.agents.runner.supervise.Launcher`, in order:

1. declare the passive listeners (every event broadcast, telemetry, liveliness) and the
   runner's own liveliness token; then let the launcher start the agents;
2. wait until every agent's ``ready`` token is seen (timeout: an error naming the missing ones,
   and what the half-ready ones wait for; or the exit code and last log line of an agent that
   died), then check every agent's plan digest (``status`` queries);
3. publish the :class:`~etswarm.protocol.wire.messages.StartMessage` with an epoch ``lead`` seconds
   ahead; watch progress (telemetry, liveliness) until every agent reports ``done``;
4. query every agent's trace (chunked replies), write them to the run directory, publish stop,
   wait for the agents to end.

Start and stop are signed with the run's ``control_key`` (:mod:`.control`); what the runner
receives is filtered too (rejects in ``SwarmRun.rejects``; a bad reply never fails the run).

:func:`etswarm.agents.runner.swarm.run_swarm` runs it for real (a Zenoh session, one OS process per
agent); :func:`etswarm.agents.runner.inprocess.run_in_process` runs the same :class:`Runner` over
the in-memory network, agents as tasks.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import logging
import sys
import time
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from etswarm.agents.records.atomic import write_failure
from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.records.validate import TraceSpec, read_agent_records
from etswarm.agents.runner.casualties import Casualties, describe_exit, not_ready
from etswarm.agents.runner.claim import (
    CLAIM_SETTLE_S,
    RunIdTakenError,
    answer_runner,
    find_runner,
    runner_record,
)
from etswarm.agents.runner.collect import assemble_traces, trace_npz
from etswarm.agents.runner.monitor import SwarmMonitor, status_problems, trace_of
from etswarm.agents.runner.supervise import Launcher
from etswarm.agents.runtime.bridge import LoopBridge
from etswarm.agents.runtime.clock import Clock
from etswarm.agents.runtime.control import key_reply
from etswarm.agents.runtime.lifecycle import wait_first
from etswarm.agents.transport.base import Query, Transport
from etswarm.agents.transport.queries import query_candidates, status_of
from etswarm.agents.transport.zenoh_config import LOOPBACK_ANY_PORT
from etswarm.protocol.errors import SpecError
from etswarm.protocol.pacing import Pacing
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.control import new_control_key, sign_control, verify_reply
from etswarm.protocol.wire.idranges import check_agent_ids, format_ids
from etswarm.protocol.wire.keys import RUNNER, key
from etswarm.protocol.wire.messages import (
    StartMessage,
    StopMessage,
    TelemetryMessage,
    split_chunks,
)
from etswarm.protocol.wire.rejects import RejectCounts

log = logging.getLogger("etswarm.runner")

__all__ = ["RunConfig", "RunProgress", "SwarmRun", "SwarmError", "Runner", "AGENT_GRACE_S"]

#: a row of ``wire.csv``: kind, sender, step, index, bytes, send_ns, recv_ns
WireRow = tuple[str, int, int, int, int, int, int]
#: a live view has this long to be up before the agents are launched anyway
VIEW_WAIT_S = 10.0
#: the plan is served in query replies of at most this many bytes
PLAN_CHUNK = 32 * 1024
#: agents wait this much longer than the runner for readiness: the runner, which sees the
#: whole swarm, is the one that gives up first and names who is missing
AGENT_GRACE_S = 5.0


class _OverdueError(Exception):
    """Agents still running well after the run's end: it ends partial."""


class SwarmError(RuntimeError):
    """The swarm could not be run to the end; the message names the agents and the cause."""


@dataclass
class RunConfig:
    """Options of ``etswarm run`` (see :mod:`etswarm.scenarios.commands.run`)."""

    time_scale: float = 1.0
    window: float = 1.0
    out: Path | None = None
    run_id: str | None = None
    listen: str | None = None            # rendezvous endpoint; default tcp/127.0.0.1:<free>
    agent_listen: str = LOOPBACK_ANY_PORT
    remote: tuple[int, ...] = ()
    ready_timeout: float = 30.0
    lead: float = 0.5                    # seconds from the start message to t_0
    finish_timeout: float = 20.0         # after the last step's expected end
    collect_timeout: float = 20.0
    lowlatency: bool = False
    multicast: bool = False
    multicast_interface: str | None = None
    rt_priority: int | None = None       # agents under SCHED_FIFO (root / CAP_SYS_NICE)
    topology: str = "auto"               # mesh (peers), star (router + clients), auto
    overwrite: bool = False              # replace an earlier run in ``out``
    checkpoint_period: float = 2.0       # agents checkpoint their traces this often (0: never)
    secure: str | None = None            # "mtls" | "usrpwd": credentials + access rules
    rendezvous: str | None = None        # join this endpoint (e.g. a shared router) instead
    agents_per_process: int | str = 1    # K agents to a process (packed hosts), or "auto"
    python: str = sys.executable


@dataclass
class RunProgress:
    """A snapshot for a progress display: the slowest agent's step, broadcasts seen so far."""

    phase: str
    step: int
    steps: int
    h: float
    broadcasts: int
    ready: int
    agents: int

    @property
    def model_time(self) -> float:
        return self.step * self.h


@dataclass
class SwarmRun:
    """What a run produced (the run directory holds the same on disk)."""

    run_dir: Path
    run_id: str
    problem: Problem
    start: StartMessage
    time_scale: float
    traces: dict[int, dict[str, Any]]
    wire: list[WireRow]
    timings: dict[str, float]
    exit_codes: dict[int, int | None] = field(default_factory=dict)
    endpoint: str = ""
    telemetry: list[tuple[int, TelemetryMessage]] = field(default_factory=list)
    #: deaths during the run (:class:`~etswarm.agents.runner.casualties.Incident` as dicts)
    incidents: list[dict[str, Any]] = field(default_factory=list)
    #: where each agent's trace came from: "reply", "file" or "wire" (agents.collect)
    trace_sources: dict[int, str] = field(default_factory=dict)
    #: ``None`` for a run that ended; else why it is partial ("interrupted", ...)
    partial: str | None = None
    #: what the runner itself refused (telemetry, broadcasts, replies), by reason
    rejects: dict[str, int] = field(default_factory=dict)
    #: the records refused (a reply, a file, a journal that is not this agent's trace of this
    #: run: :mod:`etswarm.agents.records.validate`), one line each, by agent
    rejected: dict[int, str] = field(default_factory=dict)
    #: followers with no usable record (every one refused, or none found where one should
    #: be): the report leaves them out of the comparison and says so
    left_out: dict[int, str] = field(default_factory=dict)
    #: the signal that interrupted the run (``"SIGINT"``), and in which phase; ``None``: none
    interrupted: str | None = None
    interrupted_phase: str | None = None
    #: files that could not be written (one line each: the path and the cause)
    write_errors: list[str] = field(default_factory=list)
    #: how the agents ran: ``"processes"`` (:func:`~etswarm.agents.runner.swarm.run_swarm`),
    #: ``"in-process"`` (:func:`~etswarm.agents.runner.inprocess.run_in_process`: tasks on one
    #: loop over the in-memory network), ``None``: not known (a run rebuilt from its files)
    mode: str | None = None
    #: the in-process run's time was virtual (no wall-clock pace); ``None``: not known
    virtual_time: bool | None = None
    #: the run's report (a :class:`~etswarm.scenarios.report.model.SwarmReport`) once one was
    #: made for it (``etswarm.run`` makes and writes it); ``None`` before
    report: Any = None

    def __repr__(self) -> str:
        how = self.mode or "run"
        if self.virtual_time:
            how += ", virtual time"
        tail = f", verdict={self.verdict!r}" if self.report is not None else ""
        part = f", partial={self.partial!r}" if self.partial is not None else ""
        return (f"SwarmRun({self.problem.name!r}, {how}, agents={self.problem.N + 1}, "
                f"steps={self.steps}, h={self.problem.h:g}, run_dir='{self.run_dir}'"
                f"{part}{tail})")

    @property
    def verdict(self) -> str | None:
        """The report's verdict (``"exact"``, ``"differs"`` ...), ``None`` without a report."""
        return None if self.report is None else self.report.verdict

    @property
    def steps(self) -> int:
        return self.problem.steps

    @property
    def pacing(self) -> Pacing:
        """``h``, the time scale and the wall period of its steps."""
        return Pacing(self.problem.h, self.time_scale)


class Runner:
    """One run over ``transport``; ``launch(ids)`` starts the agents, ``launcher`` watches
    them. :meth:`run` returns the :class:`SwarmRun`."""

    def __init__(self, problem: Problem, cfg: RunConfig, *, run_id: str, run_dir: RunDirectory,
                 transport: Transport, launcher: Launcher,
                 launch: Callable[[list[int]], None], clock: Clock,
                 progress: Callable[[RunProgress], None] | None = None, endpoint: str = "",
                 view: Callable[[SwarmMonitor], Awaitable[None]] | None = None,
                 relaunch: Callable[[int], None] | None = None,
                 control_key: bytes | None = None):
        if not (cfg.time_scale > 0):
            raise SwarmError(f"time scale must be > 0, got {cfg.time_scale}")
        self.problem, self.cfg, self.run_id, self.dir = problem, cfg, run_id, run_dir
        self.transport, self.launcher, self.launch, self.clock = transport, launcher, launch, clock
        self.progress, self.endpoint, self.view = progress, endpoint, view
        self.relaunch = relaunch        # start a replacement of agent i (--rejoin)
        self.ids = list(range(problem.N + 1))
        try:
            check_agent_ids(cfg.remote, problem.N, field="--remote")
        except SpecError as exc:
            raise SwarmError(str(exc)) from None
        self.timings: dict[str, float] = {}
        self.control_key = control_key if control_key is not None else new_control_key()
        self.rejects = RejectCounts()
        self.start: StartMessage | None = None
        self.phase = "starting"
        #: the phase a signal cancelled the run in (``None``: no signal)
        self.cancelled_in: str | None = None
        self._cpu0 = time.process_time()

    def _k(self, kind: str, who: int | str | None = None) -> str:
        return key(self.run_id, kind, who)

    def _now(self) -> float:
        return asyncio.get_running_loop().time()

    def _emit(self, phase: str, watch: SwarmMonitor) -> None:
        self.phase = phase
        if self.progress is None:
            return
        steps = [t.step for t in watch.telemetry.values()]
        step = min(steps) if len(steps) == len(self.ids) else 0
        self.progress(RunProgress(phase, step, self.problem.steps, self.problem.h,
                                  watch.heard, len(watch.presence.members["ready"]),
                                  len(self.ids)))

    async def _wait_ready(self, watch: SwarmMonitor) -> None:
        deadline = self._now() + self.cfg.ready_timeout
        want = set(self.ids)
        pres = watch.presence
        while not want <= pres.members["ready"]:
            dead = self.launcher.exited()
            if dead:
                i, rc = sorted(dead.items())[0]
                raise SwarmError(f"agent {i} {describe_exit(rc)} before it was ready"
                                 + (f": {line}" if (line := self.launcher.last_log_line(i))
                                    else ""))
            now = self._now()
            if now >= deadline:
                raise SwarmError(f"agents not ready after {self.cfg.ready_timeout:g} s — "
                                 + not_ready(self.problem, pres, want))
            watch.changed.clear()
            self._emit("starting", watch)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(min(0.1, deadline - now)):
                    await watch.changed.wait()

    def _verify(self, reply_key: str, payload: bytes, attachment: bytes | None) -> bytes:
        """A reply's chunk header if it is signed with this runner's control key (its own
        agents'; :func:`~etswarm.protocol.wire.control.verify_reply`)."""
        return verify_reply(self.control_key, reply_key, payload, attachment)

    async def _query(self, kind: str, timeout: float, want: Iterable[int],
                     parse: Callable[[int, bytes], Any]) -> dict[int, list[Any]]:
        """Replies of ``kind/*`` by agent id, as ``parse`` reads them (then ``kind/<i>`` for
        each wanted agent without one); only replies signed by this runner's agents count,
        what it refuses is counted (``reply``, ``reply_signature``)."""
        got = await query_candidates(self.transport, self._k(kind, "*"), timeout, parse,
                                     self.rejects, verify=self._verify)
        for i in sorted(set(want) - set(got)):  # retry one by one
            got.update(await query_candidates(self.transport, self._k(kind, i), timeout, parse,
                                              self.rejects, verify=self._verify))
        return got

    def _launched(self) -> dict[int, int]:
        """The pid of each agent this runner launched (when its launcher says)."""
        process_of = getattr(self.launcher, "process_of", None)
        if process_of is None:
            return {}
        out = {}
        for i in self.ids:
            if i not in self.cfg.remote and (got := process_of(i)) is not None:
                out[i] = int(got[0])
        return out

    async def _check_digests(self) -> None:
        got = await self._query("status", 5.0, self.ids, status_of)
        wrong = status_problems(got, self.ids, self.problem.digest, run_id=self.run_id,
                                pids=self._launched())
        if wrong:
            raise SwarmError(wrong)

    async def _claim(self, t: Transport, bridge: LoopBridge) -> None:
        """One runner per run id (:mod:`.claim`): refuse when another answers for it, then
        answer for it, then ask once more (two that started at once both refuse)."""
        settle = CLAIM_SETTLE_S if self.cfg.rendezvous or self.cfg.multicast else 0.0
        other = await find_runner(t, self.run_id, settle=settle)
        if other is not None:
            raise RunIdTakenError(self.run_id, other)
        me = runner_record(self.run_id, self.endpoint)
        t.queryable(self._k("runner"), bridge.sink(lambda q: answer_runner(me, q)))
        other = await find_runner(t, self.run_id, mine=me.nonce)
        if other is not None:
            raise RunIdTakenError(self.run_id, other)

    async def _watch_run(self, watch: SwarmMonitor, start: StartMessage) -> None:
        """Until every agent still alive is done: deaths are recorded (and planned restarts
        launched) by :class:`~etswarm.agents.runner.casualties.Casualties`, the rest carries on."""
        steps = self.problem.steps
        end_ns = start.epoch_ns + (steps + 1) * start.period_ns
        limit = end_ns + self.cfg.finish_timeout * 1e9
        cas = self.casualties
        # no agent is done before its last window closes: a "done" heard earlier is forged
        first_done_ns = start.epoch_ns + (steps + start.window) * start.period_ns
        while True:
            for inc in cas.poll(watch):
                log.info("%s", inc.describe())
            if not cas.waiting_for(watch) and (self.clock.unix_now_ns() >= first_done_ns
                                               or not set(self.ids) - cas.dead):
                return
            now = self.clock.unix_now_ns()
            if now > end_ns:  # telemetry is best effort: ask the agents themselves
                for i, sts in (await self._query("status", 1.0, [], status_of)).items():
                    if any(st.state == "done" for st in sts):
                        t = watch.telemetry.get(i)
                        watch.telemetry[i] = TelemetryMessage(
                            i, steps, t.events if t else 0, t.late if t else 0, True)
                if now > limit:    # the record so far is kept: the run ends partial
                    raise _OverdueError(f"agents {format_ids(cas.waiting_for(watch))} did not "
                                   f"finish within {self.cfg.finish_timeout:g} s of the "
                                   "expected end (the machine could not keep the pace)")
            self._emit("running", watch)
            watch.changed.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(0.1):
                    await watch.changed.wait()

    def _answer_plan(self, query: Query) -> None:
        """The plan in chunks; with ``--remote`` agents the control key record too."""
        try:
            for head, part in split_chunks(self._plan_bytes, PLAN_CHUNK):
                query.reply(self._k("plan"), part, head.encode())
            if self.cfg.remote:
                query.reply(self._k("plan"), *key_reply(self.run_id, self.control_key,
                                                        self.problem.digest))
        finally:
            query.drop()

    def _signed(self, msg: StartMessage | StopMessage) -> tuple[bytes, bytes]:
        return sign_control(self.control_key, self.run_id, msg.encode())

    def _answer_start(self, query: Query) -> None:
        try:
            if self.start is None:
                query.reply_err("the run has not started")
            else:
                query.reply(self._k("start"), *self._signed(self.start))
        finally:
            query.drop()

    async def run(self) -> SwarmRun:
        """The whole run; on cancellation (SIGINT/SIGTERM of the runner) after the start, the
        agents are stopped and what they recorded is returned, marked ``partial``."""
        t, cfg, problem = self.transport, self.cfg, self.problem
        bridge = LoopBridge(asyncio.get_running_loop())
        watch = self.monitor = SwarmMonitor(self.run_id, self.endpoint, agents=problem.N,
                                            n=problem.n, counts=self.rejects)
        self.casualties = Casualties(problem, self.ids, launcher=self.launcher,
                                     relaunch=self.relaunch, remote=cfg.remote,
                                     now_ns=self.clock.unix_now_ns)
        stopped = False
        view: asyncio.Future[None] | None = None
        ctl = None
        try:
            await self._claim(t, bridge)
            # the passive listener hears every event broadcast; not the leader's samples (one
            # per step: they would cost the leader a third copy of each and tell nothing new)
            watch.attach(t, bridge)
            self._plan_bytes = problem.to_npz_bytes()
            t.queryable(self._k("plan"), bridge.sink(self._answer_plan))
            t.queryable(self._k("start"), bridge.sink(self._answer_start))
            ctl = self._ctl = t.publisher(self._k("ctl"))
            t.token(self._k("alive", RUNNER))
            if self.view is not None:
                view = asyncio.ensure_future(self.view(watch))
                await wait_first(watch.viewer_ready, view,  # type: ignore[arg-type]
                                 timeout=VIEW_WAIT_S)
            t_launch = self._now()
            self.launch([i for i in self.ids if i not in cfg.remote])
            self.timings["spawn_s"] = self._now() - t_launch
            await self._wait_ready(watch)
            self.timings["ready_s"] = self._now() - t_launch
            await self._check_digests()
            start = self.start = StartMessage(
                self.clock.unix_now_ns() + int(cfg.lead * 1e9), problem.steps,
                Pacing(problem.h, cfg.time_scale).period_ns, cfg.window, problem.digest)
            watch.start = start
            ctl.put(*self._signed(start))
            self._emit("running", watch)
            t_run = self._now()
            try:
                await self._watch_run(watch, start)
            except (asyncio.CancelledError, _OverdueError) as exc:
                self.cancelled_in = self.phase
                self.timings["run_s"] = self._now() - t_run
                stopped = True
                why = str(exc) if isinstance(exc, _OverdueError) else "interrupted"
                log.info("the run ends partial: %s", why)
                return await self._collect_partial(watch, start, why)
            self.timings["run_s"] = self._now() - t_run
            self._emit("collecting", watch)
            alive = [i for i in self.ids if i not in self.casualties.dead]
            spec = self._trace_spec(start)
            try:
                raw = await self._query("trace", cfg.collect_timeout, alive,
                                        lambda i, d: d if trace_of(problem, i, d, spec(i))
                                        is not None else None)
            except asyncio.CancelledError:      # the agents write their traces as they end
                self.cancelled_in = self.phase
                _uncancel()
                stopped = True
                log.info("interrupted while collecting the traces: from the agents' files")
                return await self._collect_partial(watch, start, "interrupted")
            result = self._result(watch, start, {i: datas[0] for i, datas in raw.items()})
            ctl.put(*self._signed(StopMessage(0)))
            stopped = True
            try:
                await self.launcher.wait_all(10.0)
            except asyncio.CancelledError:      # at the very end: the record is whole
                _uncancel()
            result.exit_codes = self.launcher.exit_codes()
            self._emit("done", watch)
            return result
        finally:
            if view is not None:
                view.cancel()
                with contextlib.suppress(asyncio.CancelledError, Exception):
                    await view
            if not stopped and ctl is not None:
                with contextlib.suppress(Exception):
                    ctl.put(*self._signed(StopMessage(1)))

    def _trace_spec(self, start: StartMessage) -> Callable[[int], TraceSpec]:
        """What agent ``i``'s trace of this run must be (:mod:`etswarm.agents.records.validate`)."""
        return lambda i: TraceSpec(self.problem, i, self.run_id, start.epoch_ns,
                                   start.period_ns, start.window)

    def _write(self, result_errors: list[str], path: Path, write: Callable[[], object]) -> None:
        """``write()``; a failure (a full disk, the file size limit) is kept as one line and
        the run goes on (what could be written is kept; the temporary file is gone)."""
        try:
            write()
        except OSError as exc:
            line = write_failure(path, exc)
            log.info("%s", line)
            result_errors.append(line)

    def _result(self, watch: SwarmMonitor, start: StartMessage, replies: dict[int, bytes],
                partial: str | None = None) -> SwarmRun:
        """The :class:`SwarmRun` from the agents' replies, their files and the wire; every
        record checked, the refused ones named (``rejected``)."""
        watch.poll()
        meta = {"run_id": self.run_id, "steps": self.problem.steps, "h": self.problem.h,
                "epoch_ns": start.epoch_ns, "period_ns": start.period_ns,
                "window": start.window, "digest": f"{self.problem.digest:016x}",
                "time_scale": self.cfg.time_scale, "scenario": self.problem.name}
        disk = read_agent_records(self.dir.agents, self.problem, run_id=self.run_id,
                                  start=(start.epoch_ns, start.period_ns, start.window))
        got = assemble_traces(self.problem, replies, disk, watch.events, meta)
        traces, sources = got.traces, got.sources
        errors: list[str] = []
        for i, data in sorted(replies.items()):
            if sources.get(i) == "reply":   # atomic: a local agent rewrites it on exit too
                self._write(errors, self.dir.trace(i), functools.partial(self.dir.write_trace,
                                                                         i, data))
        for i, tr in traces.items():       # a dead agent's record, from its journal or the wire
            if tr["meta"].get("rebuilt_from") in ("journal", "wire"):
                self._write(errors, self.dir.trace(i),
                            functools.partial(self.dir.write_trace, i, trace_npz(tr)))
        self._write(errors, self.dir.path / "telemetry.csv",
                    lambda: self.dir.write_telemetry(watch.telemetry_log))
        wire: list[WireRow] = [("eta", e.sender, e.step, e.index, e.size, e.send_ns,
                                e.recv_ns) for e in watch.events]
        incidents = self.casualties.incidents
        for inc in incidents:          # detection latency: recorded death to the runner's notice
            died = traces[inc.agent]["meta"].get("died_unix_ns")
            if died is not None and inc.planned:
                inc.detection_ms = (inc.detected_unix_ns - int(died)) / 1e6
        self.timings["runner_cpu_s"] = time.process_time() - self._cpu0
        if partial is not None and all(t["meta"].get("completed") and
                                       int(t["meta"].get("steps_done", -1)) == self.problem.steps
                                       for t in traces.values()):
            partial = None              # every agent made every step: the record is whole
        left_out = {i: why for i, why in got.rejected.items() if i > 0 and sources[i] == "wire"}
        return SwarmRun(self.dir.path, self.run_id, self.problem, start, self.cfg.time_scale,
                        traces, wire, self.timings, self.launcher.exit_codes(),
                        endpoint=self.endpoint, telemetry=list(watch.telemetry_log),
                        incidents=[inc.to_dict() for inc in incidents],
                        trace_sources=sources, partial=partial,
                        rejects=self.rejects.as_dict(), rejected=got.rejected,
                        left_out=left_out, write_errors=errors)

    async def _collect_partial(self, watch: SwarmMonitor, start: StartMessage,
                               why: str) -> SwarmRun:
        """The runner was interrupted (or agents overran): stop the agents (each writes its
        trace as it ends), take what they recorded, return it marked partial (``why``) —
        unless every agent had made every step. A second interruption cuts the wait short."""
        self._emit("stopping", watch)
        with contextlib.suppress(Exception):
            self._ctl.put(*self._signed(StopMessage(1)))
        try:
            await self.launcher.wait_all(AGENT_GRACE_S)
        except asyncio.CancelledError:
            _uncancel()
            log.info("interrupted again: the record is what the agents have written so far")
        return self._result(watch, start, {}, partial=why)


def _uncancel() -> None:
    """This task was cancelled (a signal) and goes on to finish its record: clear the request
    so that the awaits that follow run (asyncio.Task.uncancel)."""
    task = asyncio.current_task()
    if task is not None:
        task.uncancel()
