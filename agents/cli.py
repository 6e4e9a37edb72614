"""One agent process: its arguments, and its entry point (``python -m etswarm.agents``).

``etswarm agent SCENARIO --id I [--connect EP ...] [--listen EP ...] [--run-id R]`` runs one
agent: ``I = 0`` is the leader, ``1..N`` the followers. ``--ids 3-40 --trace-dir DIR`` runs
those agents in this one process instead (a packed host, :mod:`.packed`). ``SCENARIO`` is a
scenario TOML or a run directory's ``plan.npz``. On a LAN: ``--connect tcp/<runner-host>:<port>``
and ``--listen tcp/<this host's address>:0`` (an address the other hosts can reach);
``--multicast`` turns on Zenoh multicast scouting (off by default). ``--control-key-file PATH``
is the run's control key (``RUN/control.key``); without it the agent asks the runner (see
:mod:`.control`). A secured run (``etswarm run --secure``) hands each agent ``--credentials
FILE``, the path of its own credentials (``RUN/secure/agent-<i>.json``; a directory holding it
will do): the agent then authenticates (mutual TLS or user/password) and enforces the run's
access rules (``docs/security.md``).

``python -m etswarm.agents`` starts light: a ``plan.npz`` needs numpy and Zenoh only (no scipy,
no pydantic), which matters when a runner starts dozens of agents on two cores.
"""

from __future__ import annotations

import argparse
import logging
import os
import signal
import sys
from pathlib import Path

from etswarm.agents.argchecks import (
    argtype,
    check_connect_endpoint,
    check_int,
    check_listen_endpoint,
    check_number,
    check_run_id,
)
from etswarm.agents.runtime.clock import real_clock
from etswarm.agents.runtime.control import CONTROL_KEY_FILE, ControlKeyError, read_control_key_file
from etswarm.agents.runtime.lifecycle import run_until_signal
from etswarm.agents.runtime.options import AgentOptions
from etswarm.agents.runtime.oshooks import set_parent_death_signal, set_realtime_priority
from etswarm.agents.runtime.packed import run_agents_over
from etswarm.agents.runtime.process import run_agent_over
from etswarm.agents.transport.credentials import Credentials
from etswarm.agents.transport.credentials import load as load_credentials
from etswarm.agents.transport.zenoh_config import LOOPBACK_ANY_PORT, make_config
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.acl import agent_identity, host_identity
from etswarm.protocol.wire.idranges import check_agent_ids as check_ids_of_run
from etswarm.protocol.wire.idranges import format_ids, parse_agent_ids

__all__ = ["add_arguments", "options_from_args", "load_any_plan", "run_agent", "agent_main",
           "check_agent_id", "check_agent_ids", "main"]

log = logging.getLogger("etswarm.agent")


_agent_id = argtype(lambda t: check_int(t, lo=0), "agent_id")
_pid = argtype(lambda t: check_int(t, lo=1), "pid")
_seconds = argtype(lambda t: check_number(t, lo=0.0, hi=86400.0, lo_open=True), "seconds")
_priority = argtype(lambda t: check_int(t, lo=1, hi=99), "rt_priority")
_period = argtype(lambda t: check_number(t, lo=0.0, hi=3600.0), "seconds")
_ids = argtype(parse_agent_ids, "agent_ids")


def _trace_path(text: str) -> Path:
    if not text or Path(text).is_dir():
        raise ValueError(f"{text!r} is a directory or empty; give a file name, e.g. agent-3.npz")
    return Path(text)


def add_arguments(p: argparse.ArgumentParser, *, host: bool = False) -> None:
    """The options of one agent (``--id``) or a packed host (``--ids``); ``host``: of
    ``etswarm host`` (``--ids`` only; no ``--trace-out``, no ``--rejoin``)."""
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML, or plan.npz from a run directory")
    ids_help = ("a packed host: run these agents (e.g. 3-40) in this one process (one session, "
                "one step loop)")
    if host:
        p.add_argument("--ids", type=_ids, required=True, metavar="IDS", help=ids_help)
        p.set_defaults(agent_id=None, trace_out=None, rejoin=False)
    else:
        who = p.add_mutually_exclusive_group(required=True)
        who.add_argument("--id", dest="agent_id", type=_agent_id, default=None,
                         help="agent id: 0 is the leader, 1..N are followers")
        who.add_argument("--ids", type=_ids, default=(), metavar="IDS", help=ids_help)
    p.add_argument("--connect", action="append", default=[], metavar="EP",
                   type=argtype(check_connect_endpoint, "connect_endpoint"),
                   help="Zenoh endpoint to connect to (the runner's), e.g. tcp/10.0.0.5:7447; "
                        "repeatable")
    p.add_argument("--listen", action="append", default=None, metavar="EP",
                   type=argtype(check_listen_endpoint, "listen_endpoint"),
                   help=f"endpoint to listen on (default {LOOPBACK_ANY_PORT}; on a LAN an "
                        "address of this host, e.g. tcp/10.0.0.7:0); repeatable")
    p.add_argument("--run-id", default="default", type=argtype(check_run_id, "run_id"),
                   help="run id shared with the runner")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="peer: a direct mesh (default); client: through the runner, which "
                        "then is a Zenoh router (a star: fewer links for large swarms)")
    p.add_argument("--multicast", action="store_true",
                   help="enable Zenoh multicast scouting (off by default)")
    p.add_argument("--multicast-interface", default=None, metavar="IFACE",
                   help="interface for multicast scouting, e.g. eth0")
    p.add_argument("--lowlatency", action="store_true",
                   help="Zenoh low-latency transport (every peer of the run must use it)")
    if not host:
        p.add_argument("--trace-out", type=argtype(_trace_path, "trace_path"), default=None,
                       metavar="PATH", help="also write this agent's trace (.npz) here on exit")
    p.add_argument("--trace-dir", type=Path, default=None, metavar="DIR",
                   help="with --ids: write agent i's trace to DIR/agent-<i>.npz on exit")
    p.add_argument("--ready-timeout", type=_seconds, default=30.0, metavar="S")
    p.add_argument("--start-timeout", type=_seconds, default=120.0, metavar="S")
    p.add_argument("--rt-priority", type=_priority, default=None, metavar="P",
                   help="run under SCHED_FIFO at priority P (1-99; needs root or "
                        "CAP_SYS_NICE): real-time pacing on a busy machine")
    if not host:
        p.add_argument("--rejoin", action="store_true",
                       help="a restarted agent: resume from the checkpoint in --trace-out at "
                            "the scenario's restart step (the runner starts these itself)")
    p.add_argument("--checkpoint-period", type=_period, default=2.0, metavar="S",
                   help="seconds between checkpoints of the trace to --trace-out (0: none)")
    p.add_argument("--control-key-file", type=Path, default=None, metavar="PATH",
                   help="the run's control key (RUN/control.key of the runner's run directory): "
                        "start and stop are accepted only with its signature; without it the "
                        "key is asked from the runner that serves the plan (trust on first use)")
    p.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                   help="a secured run: this agent's credentials (RUN/secure/agent-<i>.json "
                        "from 'etswarm run --secure'; a packed host's: host-<ids>.json), or "
                        "the directory holding it")
    if not host:
        p.add_argument("--parent-pid", type=_pid, default=None, help=argparse.SUPPRESS)
    else:
        p.set_defaults(parent_pid=None)


def options_from_args(args: argparse.Namespace) -> AgentOptions:
    """The options of ``etswarm agent`` / ``python -m etswarm.agents``; :class:`SpecError` for
    options that do not go together."""
    ids = tuple(args.ids)
    if ids and args.trace_out is not None:
        raise SpecError("one trace file cannot hold a host's agents; give --trace-dir DIR "
                        "(agent i's trace is DIR/agent-<i>.npz)", field="--trace-out")
    if args.trace_dir is not None and not ids:
        raise SpecError("is for a packed host (--ids); for one agent use --trace-out FILE",
                        field="--trace-dir")
    if ids and args.rejoin:
        raise SpecError("a restarted agent rejoins alone: use --id I with --rejoin",
                        field="--rejoin")
    return AgentOptions(agent_id=ids[0] if ids else args.agent_id, ids=ids,
                        trace_dir=args.trace_dir, run_id=args.run_id, mode=args.mode,
                        connect=list(args.connect),
                        listen=list(args.listen or [LOOPBACK_ANY_PORT]),
                        multicast=args.multicast, multicast_interface=args.multicast_interface,
                        lowlatency=args.lowlatency, parent_pid=args.parent_pid,
                        trace_out=args.trace_out, ready_timeout=args.ready_timeout,
                        start_timeout=args.start_timeout, rt_priority=args.rt_priority,
                        rejoin=args.rejoin, checkpoint_period=args.checkpoint_period,
                        on_kill=_die_now, control_key_file=args.control_key_file,
                        credentials=args.credentials)


def _die_now() -> None:
    """How an injected kill ends a real agent: SIGKILL to itself, as a crash would (no
    clean-up, its links drop at once)."""
    os.kill(os.getpid(), signal.SIGKILL)


def load_any_plan(path: str | Path) -> Problem:
    """A ``plan.npz`` (fast: numpy only) or a scenario TOML (via
    :mod:`etswarm.protocol.spec.scenario`)."""
    p = Path(path)
    if p.suffix == ".npz":
        import zipfile

        if not p.is_file():
            raise SpecError("no such plan file; give RUN/plan.npz of a run directory",
                            source=str(path))
        try:
            return Problem.load(p)
        except (OSError, ValueError, KeyError, zipfile.BadZipFile) as exc:
            raise SpecError(f"is not a readable etswarm plan ({exc}); give RUN/plan.npz of a "
                            "run directory, or the scenario's TOML", source=str(path)) from None
    from etswarm.protocol.spec.scenario import load_scenario

    sc = load_scenario(p)
    try:
        return Problem.from_scenario(sc)
    except SpecError as exc:
        raise SpecError(exc.message, field=exc.field, source=str(path)) from None


def agent_credentials(problem: Problem, opts: AgentOptions) -> Credentials | None:
    """The agent's credentials (``opts.credentials``), checked against its id, run and scenario;
    ``None`` for a plain run. Raises :class:`~etswarm.protocol.errors.SpecError`."""
    if opts.credentials is None:
        return None
    if opts.ids:       # a packed host: a host identity that holds all of its agents
        cred = load_credentials(opts.credentials, host_identity(opts.ids))
        try:
            held = parse_agent_ids(cred.identity.removeprefix("host-")) \
                if cred.identity.startswith("host-") else ()
        except ValueError:
            held = ()
        if not set(opts.ids) <= set(held):
            raise SpecError(f"holds the credentials of {cred.identity!r}, which may not send "
                            f"for agents {format_ids(set(opts.ids) - set(held))}; pass the "
                            "run's host-<ids>.json of these agents (RUN/secure/)",
                            field="--credentials", source=str(cred.path))
        cred.check(run_id=opts.run_id, identity=cred.identity, followers=problem.N)
        return cred
    who = agent_identity(opts.agent_id)
    cred = load_credentials(opts.credentials, who)
    cred.check(run_id=opts.run_id, identity=who, followers=problem.N)
    return cred


async def run_agent(problem: Problem, opts: AgentOptions) -> int:
    """Run one agent over a Zenoh session built from ``opts``; the session is always closed."""
    from etswarm.agents.transport.zenoh_session import ZenohTransport

    cred = agent_credentials(problem, opts)
    # a usrpwd run is a star (only its runner holds the passwords): its agents are clients
    mode = "client" if cred is not None and cred.kind == "usrpwd" else opts.mode
    listen = [] if mode == "client" else opts.listen
    conf = make_config(listen=listen, connect=opts.connect, mode=mode,
                       multicast=opts.multicast, multicast_interface=opts.multicast_interface,
                       lowlatency=opts.lowlatency, credentials=cred, keep_dialling=True)
    clock = real_clock()
    transport = ZenohTransport.open(conf)
    try:
        if opts.ids:       # a packed host: its agents on this one session and step loop
            return await run_agents_over(problem, opts, transport, clock)
        return await run_agent_over(problem, opts, transport, clock)
    finally:
        clock.close()
        transport.close()


def check_agent_id(problem: Problem, agent_id: int, field: str = "--id") -> None:
    """The agent id must name the leader (0) or a follower of the plan
    (:func:`~etswarm.protocol.wire.idranges.check_agent_ids`)."""
    check_ids_of_run((agent_id,), problem.N, field=field)


def check_agent_ids(problem: Problem, opts: AgentOptions) -> None:
    """Every id this process is to run exists (:func:`check_agent_id`)."""
    check_ids_of_run(opts.hosted(), problem.N, field="--ids" if opts.ids else "--id")


def agent_main(plan_path: str | Path, opts: AgentOptions, problem: Problem | None = None
               ) -> int:
    """Process entry: plan (``problem`` if already loaded), logging, parent-death signal,
    signals, :func:`run_agent`. A bad plan or id raises :class:`SpecError` before anything
    starts."""
    if problem is None:
        problem = load_any_plan(plan_path)
    check_agent_ids(problem, opts)
    who = f"host[{format_ids(opts.ids)}]" if opts.ids else f"agent[{opts.agent_id}]"
    logging.basicConfig(level=os.environ.get("ETSWARM_LOG", "INFO"), stream=sys.stderr,
                        format=f"%(asctime)s {who} %(levelname)s %(message)s")
    if opts.parent_pid is not None:
        set_parent_death_signal(opts.parent_pid)
    if opts.control_key_file is not None:
        try:
            opts.control_key = read_control_key_file(opts.control_key_file, opts.run_id,
                                                     problem.digest)
        except ControlKeyError as exc:
            print(f"etswarm: error: --control-key-file {opts.control_key_file}: {exc}; pass the "
                  f"run directory's {CONTROL_KEY_FILE} of this run", file=sys.stderr)
            return 2
    agent_credentials(problem, opts)   # bad credentials: one line, before any session
    if opts.rt_priority:
        set_realtime_priority(opts.rt_priority)
    code, sig = run_until_signal(lambda: run_agent(problem, opts))
    if sig is not None:
        log.info("%s stopped by signal %d", who, sig)
        return 128 + sig
    assert code is not None
    return code


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m etswarm.agents",
                                description="Run one swarm agent.", allow_abbrev=False)
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return agent_main(args.scenario, options_from_args(args))
    except SpecError as exc:
        print(f"etswarm: error: {exc}", file=sys.stderr)
        return 2
