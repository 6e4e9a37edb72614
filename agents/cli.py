"""Arguments of ``etswarm agent`` (also ``python -m agents``: faster, no ``scenarios`` import).

``etswarm agent SCENARIO --id I [--connect EP ...] [--listen EP ...] [--run-id R]`` runs one
agent: ``I = 0`` is the leader, ``1..N`` the followers. ``SCENARIO`` is a scenario TOML or a run
directory's ``plan.npz``. On a LAN: ``--connect tcp/<runner-host>:<port>`` and
``--listen tcp/<this-host's-address>:0`` (an address the other hosts can reach);
``--multicast`` turns on Zenoh multicast scouting (off by default).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from .process import AgentOptions, agent_main
from .zenoh_config import LOOPBACK_ANY_PORT

__all__ = ["add_arguments", "options_from_args", "main"]


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", metavar="SCENARIO",
                   help="scenario TOML, or plan.npz from a run directory")
    p.add_argument("--id", dest="agent_id", type=int, required=True,
                   help="agent id: 0 is the leader, 1..N are followers")
    p.add_argument("--connect", action="append", default=[], metavar="EP",
                   help="Zenoh endpoint to connect to (the runner's), e.g. tcp/10.0.0.5:7447; "
                        "repeatable")
    p.add_argument("--listen", action="append", default=None, metavar="EP",
                   help=f"endpoint to listen on (default {LOOPBACK_ANY_PORT}; on a LAN an "
                        "address of this host, e.g. tcp/10.0.0.7:0); repeatable")
    p.add_argument("--run-id", default="default", help="run id shared with the runner")
    p.add_argument("--mode", choices=("peer", "client"), default="peer",
                   help="peer: a direct mesh (default); client: through the runner, which "
                        "then is a Zenoh router (a star: fewer links for large swarms)")
    p.add_argument("--multicast", action="store_true",
                   help="enable Zenoh multicast scouting (off by default)")
    p.add_argument("--multicast-interface", default=None, metavar="IFACE",
                   help="interface for multicast scouting, e.g. eth0")
    p.add_argument("--lowlatency", action="store_true",
                   help="Zenoh low-latency transport (every peer of the run must use it)")
    p.add_argument("--trace-out", type=Path, default=None, metavar="PATH",
                   help="also write this agent's trace (.npz) here on exit")
    p.add_argument("--ready-timeout", type=float, default=30.0, metavar="S")
    p.add_argument("--start-timeout", type=float, default=120.0, metavar="S")
    p.add_argument("--rt-priority", type=int, default=None, metavar="P",
                   help="run under SCHED_FIFO at priority P (1-99; needs root or "
                        "CAP_SYS_NICE): real-time pacing on a busy machine")
    p.add_argument("--parent-pid", type=int, default=None, help=argparse.SUPPRESS)


def options_from_args(args: argparse.Namespace) -> AgentOptions:
    return AgentOptions(agent_id=args.agent_id, run_id=args.run_id, mode=args.mode,
                        connect=list(args.connect),
                        listen=list(args.listen or [LOOPBACK_ANY_PORT]),
                        multicast=args.multicast, multicast_interface=args.multicast_interface,
                        lowlatency=args.lowlatency, parent_pid=args.parent_pid,
                        trace_out=args.trace_out, ready_timeout=args.ready_timeout,
                        start_timeout=args.start_timeout, rt_priority=args.rt_priority)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m agents", description="Run one swarm agent.")
    add_arguments(p)
    args = p.parse_args(argv)
    return agent_main(args.scenario, options_from_args(args))
