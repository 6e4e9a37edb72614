"""``etswarm simulate``: the exact in-process simulation of a scenario, checked against Theorem 3.

:func:`simulation_report` returns the JSON-ready dict whose keys are a contract (extend, never
rename or drop): ``steps, events, total_events, periodic_broadcasts, gamma, beta, s_star,
bound_violations, min_inter_event_steps, final_error`` and more.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from etswarm.protocol.sim.simulator import SimulationResult, simulate
from etswarm.protocol.spec import Scenario
from etswarm.protocol.theory.bounds import BoundCheck, InterEventBound, check_inter_event_steps

from .analysis import effective_H

__all__ = ["SimulationRun", "run_simulation", "simulation_report", "theorem3_bound",
           "beta_certified", "BETA_TIME_BUDGET"]


@dataclass(frozen=True)
class SimulationRun:
    scenario: Scenario
    result: SimulationResult
    bound: InterEventBound | None
    check: BoundCheck | None
    wall_time_s: float


#: seconds the scan for beta may take (it grows with (N n)^3 per power and with 1/(1 - rho_2/rho))
BETA_TIME_BUDGET = 20.0


def theorem3_bound(scenario: Scenario, *, beta_time_budget: float | None = BETA_TIME_BUDGET
                   ) -> InterEventBound | None:
    """Theorem 3's bound for the scenario (``None`` for a periodic trigger: no f_i > 0).

    The scan for beta stops after ``beta_time_budget`` seconds; a capped beta is a lower bound
    of the sup (the report's ``beta_certified`` is then false and the check may be optimistic).
    """
    env = scenario.envelope()
    if env is None:
        return None
    eta0 = scenario.eta0()
    v0 = scenario.v0()
    return InterEventBound.from_system(scenario.S(), effective_H(scenario), scenario.observer.h,
                                       scenario.observer.mu, env,
                                       float(np.linalg.norm(eta0 - v0[None, :])),
                                       beta_time_budget=beta_time_budget)


def run_simulation(scenario: Scenario, *, record_errors: bool = True,
                   beta_time_budget: float | None = BETA_TIME_BUDGET) -> SimulationRun:
    t0 = time.perf_counter()
    res = simulate(scenario.S(), scenario.topology(), h=scenario.observer.h,
                   mu=scenario.observer.mu, d=scenario.gains(), triggers=scenario.triggers(),
                   v0=scenario.v0(), eta0=scenario.eta0(), steps=scenario.run.steps,
                   record_errors=record_errors)
    wall = time.perf_counter() - t0
    bound = theorem3_bound(scenario, beta_time_budget=beta_time_budget)
    check = None
    if bound is not None:
        check = check_inter_event_steps(res.event_steps, bound, horizon=res.steps)
    return SimulationRun(scenario, res, bound, check, wall)


def beta_certified(bound: InterEventBound) -> bool:
    """``True`` when beta is the converged sup (not cut by a cap) or equals its rigorous bound."""
    info = bound.beta_info
    if info is None or not math.isfinite(bound.beta):
        return False
    return "CAP" not in info.method or (info.upper is not None and info.upper <= info.value)


def _f(x: float | None) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def simulation_report(run: SimulationRun) -> dict[str, Any]:
    res, bound, check, sc = run.result, run.bound, run.check, run.scenario
    N = res.followers
    events = {str(i + 1): int(c) for i, c in enumerate(res.events_per_follower)}
    inter = [np.diff(ev) for ev in res.event_steps]
    all_inter = np.concatenate(inter) if inter else np.zeros(0)
    periodic = N * res.steps
    out: dict[str, Any] = {
        "scenario": sc.name,
        "steps": res.steps,
        "h": res.h,
        "mu": sc.observer.mu,
        "followers": N,
        "events": events,
        "total_events": res.total_events,
        "periodic_broadcasts": periodic,
        "broadcast_saving": 1.0 - res.total_events / periodic if periodic else 0.0,
        "gamma": _f(bound.gamma) if bound else None,
        "beta": _f(bound.beta) if bound else None,
        "beta_certified": beta_certified(bound) if bound else None,
        "s_star": _f(bound.s_star) if bound else None,
        "tau_d_star": _f(bound.tau_d_star) if bound else None,
        "bound_violations": check.violations if check else 0,
        "bound_checked": check.checked if check else 0,
        "bound_min_margin": _f(check.min_margin) if check else None,
        "bound_first_violation": check.first_violation if check else None,
        "bound_applicable": bool(bound is not None and bound.applicable),
        "bound_reason": (bound.reason if bound is not None else
                         "periodic trigger: f_i is not positive, Theorem 3 does not apply"),
        "min_inter_event_steps": int(all_inter.min()) if all_inter.size else None,
        "final_error": float(res.final_error),
        "per_follower": check.per_follower if check else [
            {"follower": i + 1, "events": int(len(ev)),
             "min_step": int(np.diff(ev).min()) if len(ev) > 1 else None,
             "mean_step": float(np.diff(ev).mean()) if len(ev) > 1 else None,
             "max_step": int(np.diff(ev).max()) if len(ev) > 1 else None}
            for i, ev in enumerate(res.event_steps)],
        "wall_time_s": run.wall_time_s,
    }
    if bound is not None:
        out["bound"] = {
            "chi1": _f(bound.chi1), "chi2": _f(bound.chi2), "sigma_m": bound.sigma_m,
            "sigma_M": bound.sigma_M, "alpha": bound.alpha, "corollary4": bound.skew,
            "gamma_e_alpha_h": _f(bound.gamma * math.exp(bound.alpha * bound.h)),
            "beta_method": bound.beta_info.method if bound.beta_info else None,
            "beta_certified": beta_certified(bound),
            "norm_G": bound.norm_G, "norm_H": bound.norm_H, "norm_S": bound.norm_S,
        }
    return out
