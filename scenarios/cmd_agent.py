"""``etswarm agent SCENARIO --id I [--connect EP ...] [--listen EP] [--run-id R]``: one agent."""

from __future__ import annotations

import argparse

from etswarm.agents.cli import add_arguments, options_from_args
from etswarm.agents.process import agent_main

__all__ = ["add_parser", "run"]


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "agent", help="run one agent of a swarm (0 = leader, 1..N = followers)",
        description="Run one agent as its own process over Zenoh. Normally spawned by "
                    "'etswarm run'; start it by hand to put agents on other hosts.")
    add_arguments(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    return agent_main(args.scenario, options_from_args(args))
