"""``etswarm agent SCENARIO --id I [--connect EP ...] [--listen EP] [--run-id R]``: one agent."""

from __future__ import annotations

import argparse
from pathlib import Path

from etswarm.agents.cli import (
    add_arguments,
    agent_main,
    check_agent_ids,
    load_any_plan,
    options_from_args,
)
from etswarm.protocol import budget
from etswarm.scenarios.library import open_problem, resolve_scenario
from etswarm.scenarios.results.limits import machine_limits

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
    if path.suffix == ".npz":
        plan, problem = path, load_any_plan(path)
    else:
        plan = resolve_scenario(args.scenario)
        problem = open_problem(args.scenario)[1]
    opts = options_from_args(args)
    check_agent_ids(problem, opts)
    tr = budget.traces(0, problem.n, problem.steps)
    budget.refuse_unless_fits([budget.Cost(tr.what, tr.bytes, 0.0, "fewer steps in the "
                                           "scenario: run.steps {fit}", tr.scale)],
                              limits=machine_limits(), source=args.scenario,
                              field="run.steps")
    return agent_main(plan, opts, problem)
