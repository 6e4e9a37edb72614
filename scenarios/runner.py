"""The swarm runner: spawn the agents, rendezvous, start at a common epoch, watch, collect.

``run_swarm(scenario, RunConfig(...))`` does, in order (each step undone in ``finally``):

1. write the run directory: ``scenario.toml`` (overrides applied) and ``plan.npz`` (what the
   agents load: numbers only, so they start fast);
2. open the runner's Zenoh session, listening on the rendezvous endpoint (loopback, a free port,
   unless ``listen`` says otherwise), declare the passive listeners (every broadcast and sample,
   telemetry, liveliness) and the runner's liveliness token;
3. spawn the leader and the N followers as separate processes (``python -m agents``; ids in
   ``remote`` are left to be started by hand, e.g. on other hosts), each logging to
   ``agents/agent-<id>.log``;
4. wait until every agent's ``ready`` token is seen (timeout: an error naming the missing ones,
   or the exit code and last log line of an agent that died), check their plan digests;
5. publish the :class:`~protocol.messages.StartMessage` with an epoch ``lead`` seconds ahead;
6. watch progress (telemetry) until every agent reports ``done``; a vanished agent aborts;
7. query every agent's trace, publish stop, wait for the children to exit.

Only the runner's own children are ever signalled, by PID: SIGTERM, then SIGKILL after a grace
period. The agents also die with the runner (``PR_SET_PDEATHSIG``, the runner's liveliness).
"""

from __future__ import annotations

import asyncio
import collections
import contextlib
import json
import os
import re
import secrets
import signal
import socket
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zenoh
from etswarm.agents.lifecycle import run_until_signal
from etswarm.agents.plan import SwarmPlan, plan_from_scenario
from etswarm.agents.trace import load_trace
from etswarm.agents.zenoh_config import LOOPBACK_ANY_PORT, make_config
from etswarm.protocol.keys import RUNNER, key, parse_key
from etswarm.protocol.messages import StartMessage, StopMessage, TelemetryMessage, decode

__all__ = ["STAR_ABOVE", "RunConfig", "RunProgress", "SwarmRun", "SwarmError", "ChildSet",
           "run_swarm", "free_tcp_port", "make_run_id"]

#: with topology "auto", swarms of more agents than this run as a star (router + clients):
#: a full mesh of n peers has n(n-1)/2 links, which 2 cores cannot keep up with at n = 51
STAR_ABOVE = 24


class SwarmError(RuntimeError):
    """The swarm could not be run to the end; the message names the agents and the cause."""


@dataclass
class RunConfig:
    """Options of ``etswarm run`` (see :mod:`scenarios.cmd_run`)."""

    time_scale: float = 1.0
    steps: int | None = None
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
    plan: SwarmPlan
    steps: int
    start: StartMessage
    traces: dict[int, dict[str, Any]]
    wire: list[tuple[str, int, int, int, int, int, int]]  # kind sender step index B tx rx
    timings: dict[str, float]
    exit_codes: dict[int, int | None] = field(default_factory=dict)
    endpoint: str = ""
    bound: Any = None  # Theorem 3's bound, set by the report


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def make_run_id(name: str) -> str:
    """``<name>-<8 hex>``, restricted to the characters a key expression chunk allows."""
    base = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:40] or "run"
    return f"{base}-{secrets.token_hex(4)}"


class ChildSet:
    """The runner's agent processes, signalled only by their own PIDs."""

    def __init__(self) -> None:
        self.procs: dict[int, subprocess.Popen[bytes]] = {}
        self._logs: dict[int, Any] = {}
        self.log_paths: dict[int, Path] = {}

    def spawn(self, agent_id: int, argv: list[str], log_path: Path) -> None:
        env = dict(os.environ)
        log = open(log_path, "wb")  # noqa: SIM115 - closed in close()
        self._logs[agent_id] = log
        self.log_paths[agent_id] = log_path
        # a new session: the terminal's Ctrl-C goes to the runner, which stops the agents
        self.procs[agent_id] = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log,
                                                stderr=subprocess.STDOUT, env=env,
                                                start_new_session=True, close_fds=True)

    def exited(self) -> dict[int, int]:
        return {i: rc for i, p in self.procs.items() if (rc := p.poll()) is not None}

    def last_log_line(self, agent_id: int) -> str:
        try:
            lines = self.log_paths[agent_id].read_text(errors="replace").strip().splitlines()
        except (KeyError, OSError):
            return ""
        return lines[-1] if lines else ""

    async def wait_all(self, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.poll() is not None for p in self.procs.values()):
                return True
            await asyncio.sleep(0.02)
        return all(p.poll() is not None for p in self.procs.values())

    def terminate(self, grace: float = 3.0) -> None:
        """SIGTERM every live child, SIGKILL what is left after ``grace`` s; reap all."""
        live = [p for p in self.procs.values() if p.poll() is None]
        for p in live:
            with contextlib.suppress(ProcessLookupError):
                os.kill(p.pid, signal.SIGTERM)
        deadline = time.monotonic() + grace
        for p in live:
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
        for p in live:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGKILL)
                p.wait(timeout=5)

    def close(self) -> None:
        self.terminate()
        for f in self._logs.values():
            f.close()
        self._logs.clear()


class _Watch:
    """Runner-side state fed by Zenoh callbacks via ``call_soon_threadsafe`` (or a deque)."""

    def __init__(self, loop: asyncio.AbstractEventLoop, run_id: str):
        self.loop = loop
        self.run_id = run_id
        self.alive: set[int] = set()
        self.ready: set[int] = set()
        self.left: set[int] = set()
        self.changed = asyncio.Event()
        self.telemetry: dict[int, TelemetryMessage] = {}
        self.wire: collections.deque[tuple[str, bytes, int, int]] = collections.deque()
        self.eta_count = 0

    def post(self, fn: Callable[..., None], *args: Any) -> None:
        with contextlib.suppress(RuntimeError):
            self.loop.call_soon_threadsafe(fn, *args)

    def on_liveliness(self, expr: str, put: bool) -> None:
        try:
            pk = parse_key(expr)
        except ValueError:
            return
        if not isinstance(pk.who, int):
            return
        group = self.alive if pk.kind == "alive" else self.ready
        if put:
            group.add(pk.who)
        else:
            group.discard(pk.who)
            if pk.kind == "alive":
                self.left.add(pk.who)
        self.changed.set()

    def on_telemetry(self, payload: bytes) -> None:
        try:
            msg = decode(payload)
        except ValueError:
            return
        if isinstance(msg, TelemetryMessage):
            self.telemetry[msg.sender] = msg
            self.changed.set()

    def on_wire(self, sample: zenoh.Sample) -> None:  # Zenoh thread: append only
        expr = str(sample.key_expr)
        att = sample.attachment
        tx = int.from_bytes(att.to_bytes(), "little") if att is not None else 0
        kind = "v" if expr.endswith("/v") else "eta"
        if kind == "eta":
            self.eta_count += 1
        self.wire.append((kind, sample.payload.to_bytes(), tx, time.time_ns()))


class _Runner:
    def __init__(self, scenario: Any, cfg: RunConfig,
                 progress: Callable[[RunProgress], None] | None):
        if cfg.steps is not None:
            scenario = scenario.with_overrides(steps=cfg.steps)
        if not (cfg.time_scale > 0):
            raise SwarmError(f"time scale must be > 0, got {cfg.time_scale}")
        self.scenario = scenario
        self.cfg = cfg
        self.plan = plan_from_scenario(scenario)
        self.steps = int(scenario.run.steps)
        self.N = self.plan.followers
        self.ids = list(range(self.N + 1))
        bad = [i for i in cfg.remote if i not in self.ids]
        if bad:
            raise SwarmError(f"--remote ids {bad} are not agents of this scenario (0..{self.N})")
        self.run_id = cfg.run_id or make_run_id(str(scenario.name))
        stamp = time.strftime("%Y%m%d-%H%M%S")
        self.run_dir = Path(cfg.out) if cfg.out else Path("runs") / f"{self.run_id}-{stamp}"
        self.progress = progress
        self.children = ChildSet()
        self.timings: dict[str, float] = {}
        self.period_s = self.plan.h * cfg.time_scale
        if cfg.topology not in ("auto", "mesh", "star"):
            raise SwarmError(f"topology must be auto, mesh or star, got {cfg.topology!r}")
        self.star = cfg.topology == "star" or (cfg.topology == "auto"
                                               and len(self.ids) > STAR_ABOVE)

    def _k(self, kind: str, who: int | str | None = None) -> str:
        return key(self.run_id, kind, who)

    def _emit(self, phase: str, watch: _Watch) -> None:
        if self.progress is None:
            return
        steps = [t.step for i, t in watch.telemetry.items()]
        step = min(steps) if len(steps) == len(self.ids) else 0
        self.progress(RunProgress(phase, step, self.steps, self.plan.h, watch.eta_count,
                                  len(watch.ready), len(self.ids)))

    def _open(self) -> tuple[zenoh.Session, str]:
        cfg = self.cfg
        tries = 1 if cfg.listen else 5
        last: Exception | None = None
        for _ in range(tries):
            endpoint = cfg.listen or f"tcp/127.0.0.1:{free_tcp_port()}"
            conf = make_config(listen=[endpoint], mode="router" if self.star else "peer",
                               multicast=cfg.multicast,
                               multicast_interface=cfg.multicast_interface,
                               lowlatency=cfg.lowlatency)
            try:
                return zenoh.open(conf), endpoint
            except zenoh.ZError as exc:  # port taken meanwhile: take another
                last = exc
        raise SwarmError(f"cannot listen on the rendezvous endpoint: {last}")

    def _agent_argv(self, i: int, endpoint: str) -> list[str]:
        argv = [self.cfg.python, "-m", "etswarm.agents", str(self.run_dir / "plan.npz"), "--id", str(i),
                "--connect", endpoint, "--listen", self.cfg.agent_listen,
                "--run-id", self.run_id, "--parent-pid", str(os.getpid()),
                "--ready-timeout", str(self.cfg.ready_timeout),
                # the agent also writes its trace itself on exit: an interrupted run keeps it
                "--trace-out", str(self.run_dir / "agents" / f"agent-{i}.npz"),
                "--start-timeout", str(self.cfg.ready_timeout + 30)]
        if self.star:
            argv += ["--mode", "client"]
        if self.cfg.lowlatency:
            argv.append("--lowlatency")
        if self.cfg.multicast:
            argv.append("--multicast")
        if self.cfg.rt_priority:
            argv += ["--rt-priority", str(self.cfg.rt_priority)]
        return argv

    async def _wait_ready(self, watch: _Watch) -> None:
        t0 = time.monotonic()
        deadline = t0 + self.cfg.ready_timeout
        want = set(self.ids)
        while not want <= watch.ready:
            dead = {i: rc for i, rc in self.children.exited().items()}
            if dead:
                i, rc = sorted(dead.items())[0]
                raise SwarmError(f"agent {i} exited with code {rc} before it was ready: "
                                 f"{self.children.last_log_line(i)}")
            now = time.monotonic()
            if now >= deadline:
                missing = sorted(want - watch.ready)
                never = [i for i in missing if i not in watch.alive]
                half = [i for i in missing if i in watch.alive]
                parts = []
                if never:
                    parts.append(f"never joined: {', '.join(map(str, never))}")
                if half:
                    waits = []
                    for i in half:
                        peers = sorted(set(self.plan.out_neighbours(i)) - watch.alive)
                        waits.append(f"{i} (waits for {', '.join(map(str, peers))})" if peers
                                     else str(i))
                    parts.append(f"joined but not ready: {', '.join(waits)}")
                raise SwarmError(f"agents not ready after {self.cfg.ready_timeout:g} s — "
                                 f"missing {', '.join(map(str, missing))} ({'; '.join(parts)})")
            watch.changed.clear()
            self._emit("starting", watch)
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(min(0.1, deadline - now)):
                    await watch.changed.wait()

    def _query(self, session: zenoh.Session, selector: str, timeout: float) -> dict[int, bytes]:
        """Blocking ``get`` (run in a thread): replies by agent id, chunks reassembled.

        A reply with a ``<II`` attachment (index, count) is one chunk of a larger payload
        (traces); every reply is kept (consolidation off) and the chunks are joined in order.
        """
        chunks: dict[int, dict[int, bytes]] = {}
        counts: dict[int, int] = {}
        replies = session.get(selector, timeout=timeout,
                              consolidation=zenoh.ConsolidationMode.NONE)
        for reply in replies:
            ok = reply.ok
            if ok is None:
                continue
            with contextlib.suppress(ValueError):
                who = parse_key(str(ok.key_expr)).who
                if not isinstance(who, int):
                    continue
                att = ok.attachment
                index, count = struct.unpack("<II", att.to_bytes()) if att is not None \
                    else (0, 1)
                chunks.setdefault(who, {})[index] = ok.payload.to_bytes()
                counts[who] = count
        return {who: b"".join(parts[i] for i in range(counts[who]))
                for who, parts in chunks.items() if len(parts) == counts[who]}

    async def _query_all(self, session: zenoh.Session, kind: str, timeout: float,
                         want: Iterable[int]) -> dict[int, bytes]:
        want = set(want)
        got = await asyncio.to_thread(self._query, session, self._k(kind, "*"), timeout)
        for i in sorted(want - set(got)):  # retry one by one
            got.update(await asyncio.to_thread(self._query, session, self._k(kind, i), timeout))
        return got

    async def _check_digests(self, session: zenoh.Session) -> None:
        got = await self._query_all(session, "status", 5.0, self.ids)
        mine = f"{self.plan.digest:016x}"
        wrong = []
        for i, raw in sorted(got.items()):
            st = json.loads(raw)
            if st.get("digest") != mine:
                wrong.append(f"{i} ({st.get('host')}: {st.get('digest')})")
        if wrong:
            raise SwarmError(f"agents run a different scenario than the runner (digest {mine}): "
                             f"{', '.join(wrong)}; start them with the same scenario or the run "
                             "directory's plan.npz")
        missing = sorted(set(self.ids) - set(got))
        if missing:
            raise SwarmError(f"no status from agents {', '.join(map(str, missing))}")

    async def _watch_run(self, session: zenoh.Session, watch: _Watch,
                         start: StartMessage) -> None:
        end_ns = start.epoch_ns + (self.steps + 1) * start.period_ns
        limit = end_ns + self.cfg.finish_timeout * 1e9
        while True:
            done = {i for i, t in watch.telemetry.items() if t.done}
            if done >= set(self.ids):
                return
            lost = watch.left & set(self.ids)
            if lost:
                i = min(lost)
                t = watch.telemetry.get(i)
                raise SwarmError(f"agent {i} left the swarm at step {t.step if t else 0}"
                                 f" of {self.steps}: {self.children.last_log_line(i)}")
            dead = {i: rc for i, rc in self.children.exited().items() if i not in done}
            if dead:
                i, rc = sorted(dead.items())[0]
                raise SwarmError(f"agent {i} exited with code {rc} during the run: "
                                 f"{self.children.last_log_line(i)}")
            now = time.time_ns()
            if now > end_ns:  # telemetry is best effort: ask the agents themselves
                st = await self._query_all(session, "status", 1.0, [])
                for i, raw in st.items():
                    if json.loads(raw).get("state") == "done":
                        t = watch.telemetry.get(i)
                        watch.telemetry[i] = TelemetryMessage(i, self.steps, t.events if t else 0,
                                                              t.late if t else 0, True)
                if now > limit:
                    slow = sorted(set(self.ids) - {i for i, t in watch.telemetry.items()
                                                   if t.done})
                    raise SwarmError(f"agents {', '.join(map(str, slow))} did not finish within "
                                     f"{self.cfg.finish_timeout:g} s of the expected end")
            self._emit("running", watch)
            watch.changed.clear()
            with contextlib.suppress(TimeoutError):
                async with asyncio.timeout(0.1):
                    await watch.changed.wait()

    async def run(self) -> SwarmRun:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "agents").mkdir(exist_ok=True)
        (self.run_dir / "scenario.toml").write_text(self.scenario.to_toml())
        self.plan.save(self.run_dir / "plan.npz")
        loop = asyncio.get_running_loop()
        watch = _Watch(loop, self.run_id)
        session, endpoint = self._open()
        decls: list[Any] = []
        stopped = False
        try:
            # the passive listener hears every event broadcast; not the leader's samples (one
            # per step: they would cost the leader a third copy of each and tell nothing new)
            decls.append(session.declare_subscriber(self._k("eta", "*"), watch.on_wire))
            decls.append(session.declare_subscriber(
                self._k("telemetry", "*"),
                lambda s: watch.post(watch.on_telemetry, s.payload.to_bytes())))
            for kind in ("alive", "ready"):
                decls.append(session.liveliness().declare_subscriber(
                    self._k(kind, "*"),
                    lambda s: watch.post(watch.on_liveliness, str(s.key_expr),
                                         s.kind == zenoh.SampleKind.PUT), history=True))
            ctl = session.declare_publisher(self._k("ctl"),
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            decls.append(ctl)
            decls.append(session.liveliness().declare_token(self._k("alive", RUNNER)))
            self.endpoint = endpoint
            t_launch = time.monotonic()
            for i in self.ids:
                if i not in self.cfg.remote:
                    self.children.spawn(i, self._agent_argv(i, endpoint),
                                        self.run_dir / "agents" / f"agent-{i}.log")
            self.timings["spawn_s"] = time.monotonic() - t_launch
            await self._wait_ready(watch)
            self.timings["ready_s"] = time.monotonic() - t_launch
            await self._check_digests(session)
            lead_ns = int(self.cfg.lead * 1e9)
            start = StartMessage(time.time_ns() + lead_ns, self.steps, self.plan.h,
                                 self.cfg.time_scale, self.cfg.window, self.plan.digest)
            ctl.put(start.encode())
            self._emit("running", watch)
            t_run = time.monotonic()
            await self._watch_run(session, watch, start)
            self.timings["run_s"] = time.monotonic() - t_run
            self._emit("collecting", watch)
            raw = await self._query_all(session, "trace", self.cfg.collect_timeout, self.ids)
            missing = sorted(set(self.ids) - set(raw))
            if missing:
                raise SwarmError(f"no trace from agents {', '.join(map(str, missing))}")
            traces = {}
            for i, data in sorted(raw.items()):
                path = self.run_dir / "agents" / f"agent-{i}.npz"
                tmp = path.with_suffix(".npz.runner")
                tmp.write_bytes(data)
                tmp.replace(path)  # atomic: a local agent rewrites the same trace on exit
                traces[i] = load_trace(data)
            ctl.put(StopMessage(0).encode())
            stopped = True
            await self.children.wait_all(10.0)
            self._emit("done", watch)
            wire = [_wire_row(kind, payload, tx, rx) for kind, payload, tx, rx in watch.wire]
            return SwarmRun(self.run_dir, self.run_id, self.plan, self.steps, start, traces,
                            [w for w in wire if w is not None], self.timings,
                            {i: p.poll() for i, p in self.children.procs.items()},
                            endpoint=endpoint)
        finally:
            if not stopped:
                with contextlib.suppress(Exception):
                    session.put(self._k("ctl"), StopMessage(1).encode())
            self.children.close()
            for d in reversed(decls):
                with contextlib.suppress(Exception):
                    d.undeclare()
            session.close()


def _wire_row(kind: str, payload: bytes, tx: int, rx: int
              ) -> tuple[str, int, int, int, int, int, int] | None:
    try:
        m = decode(payload)
    except ValueError:
        return None
    return (kind, int(m.sender), int(m.step), int(m.index), len(payload), tx, rx)  # type: ignore[union-attr]


def run_swarm(scenario: Any, cfg: RunConfig | None = None, *,
              progress: Callable[[RunProgress], None] | None = None) -> SwarmRun:
    """Run ``scenario`` as a swarm of processes; SIGINT/SIGTERM stop it and its agents."""
    runner = _Runner(scenario, cfg or RunConfig(), progress)
    result, sig = run_until_signal(runner.run)
    if sig is not None:
        raise KeyboardInterrupt(f"stopped by signal {sig}")
    assert result is not None
    return result
