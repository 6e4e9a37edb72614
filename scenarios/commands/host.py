"""``etswarm host SCENARIO --ids 3-40 --connect EP --run-id ID [--agents-per-process K]``.

Hosts a range of a run's agents on this machine — e.g. on a second host of a LAN, for a runner
started with ``etswarm run ... --remote 3-40`` — so a swarm spreads over a few hosts with one
command per host. The agents run K to a process (packed hosts, :mod:`etswarm.agents.runtime.packed`;
default ``auto``: about one process per core,
:func:`~etswarm.agents.runtime.host.auto_agents_per_process`); each process is ``python -m
etswarm.agents SCENARIO --ids <its share> ...`` with the same options, and this command waits for
them all (Ctrl-C or SIGTERM ends them; so does its own death). With one process the agents run in
this one. Its exit code is the hosts' worst (0: every agent ran to the end, or was killed as the
scenario planned). Bad input — ids that are not a range (``5-3``), ids beyond the scenario's N,
``--agents-per-process 0``, ids the runner runs itself (found once the run is joined) — is one line
and exit code 2.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from etswarm.agents.cli import (
    add_arguments,
    agent_main,
    check_agent_ids,
    load_any_plan,
    options_from_args,
)
from etswarm.agents.runner.supervise import ChildSet
from etswarm.agents.runner.swarm import chunks
from etswarm.agents.runtime.host import auto_agents_per_process
from etswarm.agents.runtime.lifecycle import run_until_signal
from etswarm.agents.runtime.options import AgentOptions
from etswarm.agents.runtime.packed import host_exit_code
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.idranges import format_ids
from etswarm.scenarios.commands import argtypes as at
from etswarm.scenarios.library import open_problem, resolve_scenario

__all__ = ["add_parser", "run", "host_argv"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "host", help="host a range of a run's agents on this machine (packed processes)",
        description="Run the agents --ids of a swarm on this machine, K to a process (one Zenoh "
                    "session and one timer per process; each agent keeps its own keys). Start "
                    "the runner with 'etswarm run ... --remote IDS', then this on each other "
                    "host with --connect the runner's endpoint and --run-id the run's id.",
        allow_abbrev=False)
    add_arguments(p, host=True)
    p.add_argument("--agents-per-process", type=at.agents_per_process, default="auto",
                   metavar="K|auto",
                   help="agents in one process (default auto: about one process per core)")
    p.set_defaults(func=run)


def host_argv(plan: Path, ids: tuple[int, ...], opts: AgentOptions, args: argparse.Namespace
              ) -> list[str]:
    """The command line of the packed host of ``ids`` (the options of this command)."""
    argv = [sys.executable, "-m", "etswarm.agents", str(plan), "--ids", format_ids(ids),
            "--run-id", opts.run_id, "--mode", opts.mode, "--parent-pid", str(os.getpid()),
            "--ready-timeout", repr(opts.ready_timeout),
            "--start-timeout", repr(opts.start_timeout),
            "--checkpoint-period", repr(opts.checkpoint_period)]
    for ep in opts.connect:
        argv += ["--connect", ep]
    for ep in opts.listen:
        argv += ["--listen", ep]
    for flag, on in (("--multicast", opts.multicast), ("--lowlatency", opts.lowlatency)):
        if on:
            argv.append(flag)
    for flag, value in (("--multicast-interface", opts.multicast_interface),
                        ("--trace-dir", opts.trace_dir),
                        ("--control-key-file", opts.control_key_file),
                        ("--credentials", opts.credentials),
                        ("--rt-priority", opts.rt_priority)):
        if value is not None:
            argv += [flag, str(value)]
    return argv


async def _supervise(children: ChildSet) -> dict[int, int]:
    """Until every host process has ended; each agent's exit code (its process's)."""
    while not await children.wait_all(1.0):
        pass
    return {i: rc for i, rc in children.exited().items()}


def run(args: argparse.Namespace) -> int:
    path = Path(args.scenario)
    if path.suffix == ".npz":
        plan, problem = path, load_any_plan(path)
    else:
        plan, problem = resolve_scenario(args.scenario), open_problem(args.scenario)[1]
    opts = options_from_args(args)
    check_agent_ids(problem, opts)
    ids = opts.hosted()
    k = args.agents_per_process
    k = auto_agents_per_process(len(ids), os.cpu_count() or 1) if k == "auto" else int(k)
    groups = chunks(list(ids), k)
    if len(groups) == 1:
        return agent_main(plan, opts, problem)
    return _spawn(plan, problem, opts, args, groups)


def _spawn(plan: Path, problem: Problem, opts: AgentOptions, args: argparse.Namespace,
           groups: list[tuple[int, ...]]) -> int:
    print(f"etswarm: hosting agents {format_ids(opts.hosted())} of {problem.name} in "
          f"{len(groups)} processes ({', '.join(format_ids(g) for g in groups)})",
          file=sys.stderr)
    children = ChildSet()
    logs = opts.trace_dir or Path(".")
    try:
        for g in groups:
            children.spawn_group(g, host_argv(plan, g, opts, args),
                                 logs / f"host-{format_ids(g)}.log")
        codes, sig = run_until_signal(lambda: _supervise(children))
    finally:
        children.close()
    if sig is not None:
        return 128 + sig
    assert codes is not None
    return host_exit_code(codes)
