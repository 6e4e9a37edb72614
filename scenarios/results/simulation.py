"""``etswarm simulate``: the exact in-process simulation of a problem, checked against Theorem 3.

:func:`simulation_report` returns the JSON-ready dict whose keys are a contract (extend, never
rename or drop): ``steps, events, total_events, periodic_broadcasts, gamma, beta, s_star,
bound_violations, min_inter_event_steps, final_error`` and more.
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
from etswarm.protocol.theory.bounds import InterEventBound, beta_certified, theorem3_bound
from etswarm.protocol.theory.structured import beta_is_upper_bound
from etswarm.scenarios.results.jsonout import json_safe

__all__ = ["SimulationRun", "run_simulation", "simulation_report", "check_against_bound",
           "NO_BOUND"]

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


def _per_follower_plain(res: SimulationResult) -> list[dict[str, Any]]:
    return [{"follower": i + 1, "events": int(len(ev)),
             "min_step": int(np.diff(ev).min()) if len(ev) > 1 else None,
             "mean_step": float(np.diff(ev).mean()) if len(ev) > 1 else None,
             "max_step": int(np.diff(ev).max()) if len(ev) > 1 else None}
            for i, ev in enumerate(res.event_steps)]


def simulation_report(run: SimulationRun) -> dict[str, Any]:
    """The named measures of one run (see the module docstring), JSON-ready."""
    res, bound, check, p = run.result, run.bound, run.check, run.problem
    N = res.followers
    inter = [np.diff(ev) for ev in res.event_steps]
    all_inter = np.concatenate(inter) if inter else np.zeros(0)
    periodic = N * res.steps
    out: dict[str, Any] = {
        "scenario": p.name,
        "steps": res.steps,
        "h": p.h,
        "mu": p.mu,
        "followers": N,
        "events": {str(i + 1): int(c) for i, c in enumerate(res.events_per_follower)},
        "total_events": res.total_events,
        "periodic_broadcasts": periodic,
        "broadcast_saving": 1.0 - res.total_events / periodic if periodic else 0.0,
        "gamma": bound.gamma if bound else None,
        "beta": bound.beta if bound else None,
        "beta_certified": beta_certified(bound) if bound else None,
        "s_star": bound.s_star if bound else None,
        "tau_d_star": bound.tau_d_star if bound else None,
        "bound_violations": check.violations if check else 0,
        "bound_checked": check.checked if check else 0,
        "bound_min_margin": check.min_margin if check else None,
        "bound_first_violation": check.first_violation if check else None,
        "bound_applicable": bool(bound is not None and bound.applicable),
        "bound_reason": (bound.reason if bound is not None else run.bound_note or
                         "periodic trigger: f_i is not positive, Theorem 3 does not apply"),
        "min_inter_event_steps": int(all_inter.min()) if all_inter.size else None,
        "final_error": float(res.final_error),
        "per_follower": check.per_follower if check else _per_follower_plain(res),
        "wall_time_s": run.wall_time_s,
        "keepalive": p.keepalive,
        "forced_broadcasts": (int(sum(len(f) for f in res.forced_steps))
                              if res.forced_steps is not None else 0),
        "bound_skipped_forced": check.forced if check else 0,
    }
    if p.faults:
        out["faults"] = [{"fault": d} for d in p.faults.describe()]
    if bound is not None:
        out["bound"] = {
            "chi1": bound.chi1, "chi2": bound.chi2, "sigma_m": bound.sigma_m,
            "sigma_M": bound.sigma_M, "alpha": bound.alpha, "corollary4": bound.skew,
            "gamma_e_alpha_h": bound.x,
            "beta_method": bound.beta_info.method if bound.beta_info else None,
            "beta_certified": beta_certified(bound),
            "beta_is_upper_bound": beta_is_upper_bound(bound),
            "theory_path": "structured" if p.structured else "dense",
            "norm_G": bound.norm_G, "norm_H": bound.norm_H, "norm_S": bound.norm_S,
        }
    return json_safe(out)
