"""A real swarm run: one Zenoh session for the runner and one OS process per agent.

:func:`run_swarm` writes the run directory, opens the runner's Zenoh session on the rendezvous
endpoint (loopback, a free port, unless ``listen`` says otherwise; a router when the swarm runs
as a star), spawns the leader and the followers as ``python -m etswarm.agents`` processes
(:class:`~etswarm.agents.runner.supervise.ChildSet`; ids in ``remote`` are left to be started by
hand, e.g. on other hosts), and hands all of it to the
:class:`~etswarm.agents.runner.runner.Runner`. With ``agents_per_process`` K > 1 (or ``auto``:
:func:`packing`) the local agents run K to a process (packed hosts, :mod:`.packed`: ``--ids``,
consecutive ids, the leader in the first), each process logging to ``RUN/agents/host-<ids>.log``; a
planned restart comes back alone. The run's control secret is written to ``RUN/control.key`` (0600)
and passed to the spawned agents by path (``--control-key-file``). Every
step is undone in ``finally``: children ended by PID, session closed. The agents also die with
the runner (``PR_SET_PDEATHSIG``, and the runner's liveliness).

``secure`` (``mtls`` or ``usrpwd``): the credentials of every identity are generated into
``RUN/secure/`` first (:mod:`.credentials`); the runner's session and every spawned agent (given
the path of its own file, ``--credentials``) authenticate and enforce the run's access rules
(``docs/security.md``). ``usrpwd`` runs as a star: only the runner, the one node that accepts
connections, holds the password dictionary. ``rendezvous``: the runner and its agents join that
endpoint (e.g. one shared by several runs) instead of meeting at the runner's own.
"""

from __future__ import annotations

import asyncio
import errno
import math
import os
import re
import signal
import socket
from collections.abc import Awaitable, Callable
from pathlib import Path

from etswarm.agents.records.atomic import remove_temporaries
from etswarm.agents.records.rundir import RunDirectory, make_run_id
from etswarm.agents.runner.claim import CLAIM_SETTLE_S, RunIdTakenError, find_runner
from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.agents.runner.runner import (
    AGENT_GRACE_S,
    RunConfig,
    Runner,
    RunProgress,
    SwarmError,
    SwarmRun,
)
from etswarm.agents.runner.supervise import ChildSet
from etswarm.agents.runtime.clock import LoopClock
from etswarm.agents.runtime.control import CONTROL_KEY_FILE, write_control_key_file
from etswarm.agents.runtime.host import auto_agents_per_process
from etswarm.agents.runtime.lifecycle import run_until_signal
from etswarm.agents.transport.base import Transport
from etswarm.agents.transport.credentials import SECURE_DIR, Credentials
from etswarm.agents.transport.credentials import generate as generate_credentials
from etswarm.agents.transport.credentials import load as load_credentials
from etswarm.agents.transport.zenoh_config import make_config, secure_endpoint
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.acl import agent_identity, host_identity
from etswarm.protocol.wire.control import ControlKeyRecord, new_control_key
from etswarm.protocol.wire.idranges import format_ids

__all__ = ["run_swarm", "STAR_ABOVE", "free_tcp_port", "packing", "chunks", "RunInterruptedError",
           "listen_problem", "RendezvousError"]

#: with topology "auto", swarms of more agent sessions (processes) than this run as a star
#: (router + clients): a full mesh of n peers has n(n-1)/2 links, which 2 cores cannot keep up
#: with at n = 51; packed hosts (``agents_per_process``) make few sessions of many agents
STAR_ABOVE = 24


def free_tcp_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free on ``host`` a moment ago."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def listen_problem(endpoint: str) -> str | None:
    """Why this host cannot listen on the Zenoh ``endpoint`` (an IP protocol's
    ``HOST:PORT``), or ``None``: the address is bound once, briefly, as Zenoh will bind it (an
    address this host does not have, a port in use, a name that does not resolve)."""
    proto, _, rest = endpoint.partition("/")
    if proto not in ("tcp", "udp", "tls", "quic", "ws"):
        return None
    host, _, port = re.split(r"[?#]", rest, maxsplit=1)[0].rpartition(":")
    host = host[1:-1] if host.startswith("[") else host
    kind = socket.SOCK_DGRAM if proto in ("udp", "quic") else socket.SOCK_STREAM
    try:
        infos = socket.getaddrinfo(host, int(port), type=kind)
    except (socket.gaierror, UnicodeError, ValueError) as exc:
        return f"{host!r} does not resolve to an address ({exc})"
    family, _, _, _, addr = infos[0]
    try:
        with socket.socket(family, kind) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(addr)
    except OSError as exc:
        if exc.errno == errno.EADDRNOTAVAIL:
            return f"{host} is not an address of this host (EADDRNOTAVAIL)"
        if exc.errno == errno.EADDRINUSE:
            return f"port {port} on {host} is in use (EADDRINUSE)"
        return f"cannot listen on {host}:{port}: {exc.strerror or exc}"
    return None


def packing(cfg: RunConfig, agents: int) -> int:
    """K, the agents per process of ``cfg.agents_per_process`` for ``agents`` local agents
    (``"auto"``: :func:`~etswarm.agents.runtime.host.auto_agents_per_process` on this machine's
    cores)."""
    k = cfg.agents_per_process
    if k == "auto":
        return auto_agents_per_process(agents, os.cpu_count() or 1)
    if not isinstance(k, int) or isinstance(k, bool) or k < 1:
        raise SwarmError(f"agents per process must be an integer >= 1 or auto, got {k!r}")
    return k


def host_packs(cfg: RunConfig, problem: Problem) -> list[tuple[int, ...]]:
    """The packed hosts a secured run makes credentials for: the local ones (K > 1), and each
    consecutive range of ``cfg.remote`` (``etswarm host --ids A-B``; one of several
    processes there holds the range's identity too)."""
    local = [i for i in range(problem.N + 1) if i not in set(cfg.remote)]
    k = packing(cfg, len(local))
    out = chunks(local, k) if k > 1 else []
    remote = sorted(cfg.remote)
    j = 0
    while j < len(remote):
        e = j
        while e + 1 < len(remote) and remote[e + 1] == remote[e] + 1:
            e += 1
        if e > j:
            out.append(tuple(remote[j:e + 1]))
        j = e + 1
    return out


def chunks(ids: list[int], k: int) -> list[tuple[int, ...]]:
    """``ids`` in runs of ``k`` (the last one shorter): the agents of each process."""
    return [tuple(ids[j:j + k]) for j in range(0, len(ids), k)]


def _agent_argv(cfg: RunConfig, run_dir: RunDirectory, run_id: str, i: int | tuple[int, ...],
                endpoint: str, star: bool, rejoin: bool = False) -> list[str]:
    """The command line of agent ``i``'s process, or of a packed host of the agents ``i``."""
    who = ["--id", str(i)] if isinstance(i, int) else ["--ids", format_ids(i)]
    # an agent also writes its trace itself on exit: an interrupted run keeps it
    trace = ["--trace-out", str(run_dir.trace(i))] if isinstance(i, int) else \
        ["--trace-dir", str(run_dir.agents)]
    argv = [cfg.python, "-m", "etswarm.agents", str(run_dir.plan), *who,
            "--control-key-file", str(run_dir.path / CONTROL_KEY_FILE),
            "--connect", endpoint, "--listen", cfg.agent_listen, "--run-id", run_id,
            "--parent-pid", str(os.getpid()),
            "--ready-timeout", str(cfg.ready_timeout + AGENT_GRACE_S),
            *trace, "--start-timeout", str(cfg.ready_timeout + 30)]
    if rejoin:
        argv.append("--rejoin")
    if cfg.checkpoint_period != 2.0:
        argv += ["--checkpoint-period", repr(cfg.checkpoint_period)]
    if star:
        argv += ["--mode", "client"]
    if cfg.lowlatency:
        argv.append("--lowlatency")
    if cfg.multicast:
        argv.append("--multicast")
    if cfg.rt_priority:
        argv += ["--rt-priority", str(cfg.rt_priority)]
    if cfg.secure:
        identity = agent_identity(i) if isinstance(i, int) else host_identity(i)
        argv += ["--credentials", str(run_dir.path / SECURE_DIR / f"{identity}.json")]
    return argv


def _open_rendezvous(cfg: RunConfig, star: bool, cred: Credentials | None
                     ) -> tuple[Transport, str]:
    """The runner's session, listening on the rendezvous endpoint (joining ``cfg.rendezvous``
    too, if given), and the endpoint as the others reach it (``tls/`` in an mTLS run)."""
    import zenoh

    from etswarm.agents.transport.zenoh_session import ZenohTransport

    tries = 1 if cfg.listen else 5
    last: Exception | None = None
    kind = cred.kind if cred is not None else None
    for _ in range(tries):
        endpoint = secure_endpoint(cfg.listen or f"tcp/127.0.0.1:{free_tcp_port()}", kind)
        conf = make_config(listen=[endpoint], mode="router" if star else "peer",
                           connect=[cfg.rendezvous] if cfg.rendezvous else [],
                           multicast=cfg.multicast, multicast_interface=cfg.multicast_interface,
                           lowlatency=cfg.lowlatency, credentials=cred)
        try:
            return ZenohTransport.open(conf), endpoint
        except zenoh.ZError as exc:  # port taken meanwhile: take another
            last = exc
    raise SwarmError(f"cannot listen on the rendezvous endpoint: {last}")


def _topology(cfg: RunConfig, problem: Problem) -> bool:
    """Whether the run is a star (runner = router, agents = clients)."""
    if cfg.topology not in ("auto", "mesh", "star"):
        raise SwarmError(f"topology must be auto, mesh or star, got {cfg.topology!r}")
    if cfg.secure not in (None, "mtls", "usrpwd"):
        raise SwarmError(f"secure must be mtls or usrpwd, got {cfg.secure!r}")
    if cfg.secure == "usrpwd":
        if cfg.topology == "mesh":
            raise SwarmError("--secure usrpwd runs as a star (in a mesh every agent would hold "
                             "every password): drop --topology mesh, or use --secure mtls")
        return True
    local = problem.N + 1 - len(cfg.remote)
    k = packing(cfg, local)
    sessions = math.ceil(local / k) + len(cfg.remote)   # Zenoh sessions of the run's agents
    star = cfg.topology == "star" or (cfg.topology == "auto" and sessions > STAR_ABOVE)
    if star and cfg.rendezvous:
        raise SwarmError("a shared rendezvous needs the mesh topology (the agents of a star "
                         "connect to the runner): use --topology mesh")
    return star


async def _run_real(problem: Problem, cfg: RunConfig, scenario_toml: str | None,
                    progress: Callable[[RunProgress], None] | None,
                    view: Callable[[SwarmMonitor], Awaitable[None]] | None,
                    where: _Where) -> SwarmRun:
    run_id = cfg.run_id or make_run_id(problem.name)
    run_dir = RunDirectory(cfg.out or RunDirectory.default_path(run_id))
    star = _topology(cfg, problem)
    transport: Transport | None = None
    if not cfg.secure:      # is the run id taken? asked before anything is written
        transport, endpoint = _open_rendezvous(cfg, star, None)
        try:
            if cfg.rendezvous:          # joined only once linked: else nobody can answer
                await _linked(transport, cfg.rendezvous)
            other = await find_runner(transport, run_id, settle=CLAIM_SETTLE_S
                                      if cfg.rendezvous or cfg.multicast else 0.0)
        except BaseException:
            transport.close()
            raise
        if other is not None:
            transport.close()
            raise RunIdTakenError(run_id, other)
    try:
        where.run_dir = run_dir.path
        run_dir.create(problem, scenario_toml, overwrite=cfg.overwrite)
        secret = new_control_key()  # start/stop are signed with it; the agents get it by file
        write_control_key_file(run_dir.path / CONTROL_KEY_FILE,
                               ControlKeyRecord(run_id, secret, problem.digest))
        cred = None
        if cfg.secure:      # a packed host (local, or each range of --remote) has its own
            files = generate_credentials(run_dir.path / SECURE_DIR, run_id, problem.N,
                                         cfg.secure, packs=host_packs(cfg, problem))
            cred = load_credentials(files["runner"], "runner")
            transport, endpoint = _open_rendezvous(cfg, star, cred)
    except BaseException:
        if transport is not None:
            transport.close()
        raise
    assert transport is not None
    meet = secure_endpoint(cfg.rendezvous, cfg.secure) if cfg.rendezvous else endpoint
    children = ChildSet()
    clock = LoopClock(virtual=False)

    def launch(ids: list[int]) -> None:
        k = packing(cfg, len(ids))
        for group in chunks(ids, k):
            if k == 1:
                children.spawn(group[0], _agent_argv(cfg, run_dir, run_id, group[0], meet, star),
                               run_dir.log(group[0]))
            else:           # a packed host: one process, one session, one step loop
                children.spawn_group(group, _agent_argv(cfg, run_dir, run_id, group, meet, star),
                                     run_dir.agents / f"host-{format_ids(group)}.log")

    def relaunch(i: int) -> None:
        children.spawn(i, _agent_argv(cfg, run_dir, run_id, i, meet, star, rejoin=True),
                       run_dir.log(i))

    runner = None
    try:
        runner = Runner(problem, cfg, run_id=run_id, run_dir=run_dir, transport=transport,
                        launcher=children, launch=launch, clock=clock, progress=progress,
                        view=view, endpoint=endpoint, relaunch=relaunch, control_key=secret)
        result = await runner.run()
        result.mode, result.virtual_time = "processes", False
        return result
    finally:
        if runner is not None:
            where.phase = runner.cancelled_in or runner.phase
        children.close()
        transport.close()
        # what an agent killed mid-write left (its temporary files), and the runner's own
        remove_temporaries([run_dir.path, run_dir.agents],
                           pids=[*children.pids(), os.getpid()])


#: how long a runner waits to be linked to the ``--rendezvous`` it joins
RENDEZVOUS_WAIT_S = 15.0


class RendezvousError(SwarmError):
    """The ``--rendezvous`` endpoint could not be reached."""


async def _linked(transport: Transport, endpoint: str) -> None:
    """Until the session is linked to another Zenoh node (bounded: :class:`RendezvousError`)."""
    links = getattr(transport, "links", None)
    if links is None:
        return
    loop = asyncio.get_running_loop()
    deadline = loop.time() + RENDEZVOUS_WAIT_S
    while not links():
        if loop.time() >= deadline:
            raise RendezvousError(f"no Zenoh node answers at {endpoint} after "
                                  f"{RENDEZVOUS_WAIT_S:g} s; give the endpoint of a running "
                                  "router or runner")
        await asyncio.sleep(0.02)


class _Where:
    """How far a run got (for the message of an interrupted one): its directory, once made, and
    the runner's phase."""

    run_dir: Path | None = None
    phase: str = "starting"


class RunInterruptedError(KeyboardInterrupt):
    """SIGINT or SIGTERM before the start: no step was made. ``signal`` is its name,
    ``run_dir`` the run directory if one was made."""

    def __init__(self, signame: str, run_dir: Path | None):
        self.signal, self.run_dir = signame, run_dir
        super().__init__(f"interrupted by {signame} before the start")


def run_swarm(problem: Problem, cfg: RunConfig | None = None, *, scenario_toml: str | None = None,
              progress: Callable[[RunProgress], None] | None = None,
              view: Callable[[SwarmMonitor], Awaitable[None]] | None = None) -> SwarmRun:
    """Run ``problem`` as a swarm of processes over Zenoh; SIGINT/SIGTERM stop it and its
    agents. ``scenario_toml`` is written to the run directory beside the plan; ``view(monitor)``
    (e.g. the live dashboard) runs as a task on the runner's loop for the whole run. A signal
    after the start returns the run so far (``interrupted`` names the signal and the phase;
    ``partial`` says why the record is incomplete, ``None`` if every agent made every step);
    before it, :class:`RunInterruptedError`. Another runner of the run id on the network:
    :class:`~etswarm.agents.runner.claim.RunIdTakenError` (nothing written)."""
    where = _Where()
    result, sig = run_until_signal(lambda: _run_real(problem, cfg or RunConfig(), scenario_toml,
                                                     progress, view, where))
    if result is None:
        name = signal.Signals(sig or signal.SIGTERM).name
        raise RunInterruptedError(name, where.run_dir)
    if sig is not None:
        result.interrupted = signal.Signals(sig).name
        result.interrupted_phase = where.phase
        if result.partial == "interrupted":
            result.partial = f"interrupted by {result.interrupted}"
    return result
