"""``etswarm simulate``: the exact in-process simulation of a problem, checked against Theorem 3.

:func:`run_summary` returns the typed summary (:mod:`.summary`), :func:`simulation_report` its
JSON-ready dict, whose keys are a contract (extend, never rename or drop): ``steps, events,
total_events, periodic_broadcasts, gamma, beta, s_star, bound_violations, min_inter_event_steps,
final_error`` and more (``events`` count after :math:`t_0`, ``events_with_t0`` with it:
``docs/conventions.md``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import SimulationResult
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.theory.bound_check import BoundCheck, check_inter_event_steps
from etswarm.protocol.theory.bounds import InterEventBound, theorem3_bound
from etswarm.scenarios.results.summary import (
    FaultLine,
    RunSummary,
    event_counts,
    follower_rows,
    theorem3_check,
)

__all__ = ["SimulationRun", "run_simulation", "simulation_report", "run_summary",
           "check_against_bound", "NO_BOUND"]

#: the bound's reason when it was skipped
NO_BOUND = "not computed (--no-bound)"


@dataclass(frozen=True)
class SimulationRun:
    """A problem, what came out of it (from the simulator or a swarm) and Theorem 3's check."""

    problem: Problem
    result: SimulationResult
    bound: InterEventBound | None
    check: BoundCheck | None
    wall_time_s: float
    bound_note: str | None = None     # why there is no bound, when it was not computed


def check_against_bound(problem: Problem, result: SimulationResult, *,
                        beta_max_steps: int | None = None, wall_time_s: float = 0.0,
                        bound: InterEventBound | None | str = "compute") -> SimulationRun:
    """Theorem 3's bound for ``problem`` (unless given) and the check of ``result``'s
    inter-event steps."""
    if bound == "compute":
        bound = theorem3_bound(problem, beta_max_steps=beta_max_steps)
    assert bound is None or isinstance(bound, InterEventBound)
    check = None
    if bound is not None:
        check = check_inter_event_steps(result.event_steps, bound, horizon=result.steps,
                                        forced=result.forced_steps)
    return SimulationRun(problem, result, bound, check, wall_time_s)


def run_simulation(problem: Problem, *, record_errors: bool = True,
                   beta_max_steps: int | None = None, bound: bool = True) -> SimulationRun:
    """Simulate exactly (:func:`~etswarm.protocol.sim.simulator.simulate`) and check against
    Theorem 3 (``bound=False``: no bound, ``--no-bound``)."""
    t0 = time.perf_counter()
    res = simulate(problem, record_errors=record_errors)
    wall = time.perf_counter() - t0
    if not bound:
        return SimulationRun(problem, res, None, None, wall, NO_BOUND)
    return check_against_bound(problem, res, beta_max_steps=beta_max_steps, wall_time_s=wall)


def run_summary(run: SimulationRun) -> RunSummary:
    """The typed summary of one run (:class:`~etswarm.scenarios.results.summary.RunSummary`)."""
    res, bound, check, p = run.result, run.bound, run.check, run.problem
    return RunSummary(
        scenario=p.name, steps=res.steps, h=p.h, mu=p.mu, followers=res.followers,
        counts=event_counts(res),
        theorem3=theorem3_check(bound, check, steps=res.steps, structured=p.structured,
                                note=run.bound_note),
        final_error=float(res.final_error) if np.isfinite(res.final_error) else None,
        per_follower=follower_rows(res, check), wall_time_s=run.wall_time_s,
        keepalive=p.keepalive,
        faults=[FaultLine(fault=d) for d in p.faults.describe()] if p.faults else None)


def simulation_report(run: SimulationRun) -> dict[str, Any]:
    """The named measures of one run (see the module docstring), JSON-ready."""
    return run_summary(run).to_json()
