"""``etswarm agent SCENARIO --id I [--connect EP ...] [--listen EP] [--run-id R]``: one agent."""

from __future__ import annotations

import argparse
from pathlib import Path

from etswarm.agents.cli import add_arguments, agent_main, options_from_args

from .library import resolve_scenario

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "agent", help="run one agent of a swarm (0 = leader, 1..N = followers)",
        description="Run one agent as its own process over Zenoh. Normally spawned by "
                    "'etswarm run'; start it by hand to put agents on other hosts. SCENARIO is "
                    "a scenario file, a library name or a run directory's plan.npz.",
        allow_abbrev=False)
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    path = Path(args.scenario)
    plan = path if path.suffix == ".npz" else resolve_scenario(args.scenario)
    return agent_main(plan, options_from_args(args))
