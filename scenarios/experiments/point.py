r"""One point of an experiment: its scenario, Theorem 1's verdict, the exact simulation, Theorem 3's
check, the measures and the periodic baseline — one row of ``points.csv``.

Everything here is a pure function of the :class:`ExperimentSpec` and ``(point, seed)``, so the
table is the same row for row on any engine. What does not depend on the triggers or the initial
states is computed once per worker and kept in a :class:`ModelCache`: the spectra of
:math:`S` and :math:`H_d` (Theorem 1) per graph, Theorem 1's verdict and Theorem 3's
:math:`\beta, \gamma, \|H_d\|, \|G\|` per :math:`(h, \mu,` graph:math:`)`
(:meth:`~etswarm.protocol.theory.bounds.InterEventBound.with_envelope` then forms
:math:`\chi_1, \chi_2` for each point's triggers), and the periodic baseline per model, initial
state and period. A cache hit gives the very numbers a miss computes.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TypeVar

import numpy as np

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import NonFiniteStateError, SimulationResult
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.spec.scenario import Scenario, scenario_from_dict
from etswarm.protocol.theory.bound_check import check_inter_event_steps
from etswarm.protocol.theory.bounds import InterEventBound, beta_certified, theorem3_bound
from etswarm.protocol.triggers import Trigger
from etswarm.scenarios.experiments.grid import OPTIMAL, Grid, point_data
from etswarm.scenarios.experiments.measures import (
    baseline_period,
    error_integral,
    network_error,
    settle_time,
)
from etswarm.scenarios.results.verdict import Verdict, refuse_or_force, theorem1_verdict

__all__ = ["ExperimentSpec", "ModelCache", "compute_job", "point_scenario", "baseline_problem",
           "DEFAULT_TOLERANCE"]

#: the default tolerance of ``settle_time``
DEFAULT_TOLERANCE = 1e-2
#: the threshold of the baseline's trigger: no finite gap exceeds it, so only the keepalive fires
_NEVER = sys.float_info.max
_T = TypeVar("_T")


@dataclass(frozen=True)
class ExperimentSpec:
    """What a worker needs to compute any row: the base scenario (as its dict), the grid and the
    options."""

    base: dict[str, Any]
    source: str
    grid: Grid
    force: bool = False
    tolerance: float = DEFAULT_TOLERANCE
    baseline: bool = True

    def digest(self) -> str:
        """Names this experiment (the workers' caches are kept per digest)."""
        return json.dumps([self.base, self.grid.to_dict(), self.force, self.tolerance,
                           self.baseline], sort_keys=True, default=str)


@dataclass
class ModelCache:
    """Per-worker caches (least recently used entries dropped beyond ``limit``)."""

    limit: int = 256
    spectra: OrderedDict[str, Any] = field(default_factory=OrderedDict)
    verdicts: OrderedDict[str, tuple[Verdict, list[str]]] = field(default_factory=OrderedDict)
    bounds: OrderedDict[str, InterEventBound | None] = field(default_factory=OrderedDict)
    baselines: OrderedDict[str, Any] = field(default_factory=OrderedDict)
    hits: int = 0
    misses: int = 0

    def get(self, store: OrderedDict[str, Any], key: str, make: Callable[[], _T],
            limit: int | None = None) -> _T:
        if key in store:
            self.hits += 1
            store.move_to_end(key)
            return store[key]  # type: ignore[no-any-return]
        self.misses += 1
        value = store[key] = make()
        while len(store) > (limit or self.limit):
            store.popitem(last=False)
        return value


def _key(*parts: Any) -> str:
    return json.dumps(parts, sort_keys=True, default=str)


def point_scenario(spec: ExperimentSpec, point: int, seed: int,
                   mu_optimal: float | None = None) -> Scenario:
    """The validated scenario of ``(point, seed)`` (``observer.mu=optimal``: ``mu_optimal``)."""
    data = point_data(spec.base, spec.grid.values(point), seed, mu_optimal)
    return scenario_from_dict(data, f"{spec.source} (point {point}, seed {seed})")


def baseline_problem(problem: Problem, period: int) -> Problem:
    """The periodic baseline of ``problem``: every follower broadcasts every ``period`` steps and
    never otherwise (its trigger's threshold is the largest float, so only the keepalive of
    ``period`` steps fires; ``period = 1`` is the ``periodic`` trigger). The same simulator runs
    it."""
    if period == 1:
        return dataclasses.replace(problem, triggers=(Trigger("periodic"),) * problem.N,
                                   keepalive=0)
    return dataclasses.replace(problem, triggers=(Trigger("exponential", _NEVER, 0.0),)
                               * problem.N, keepalive=int(period))


def _adopt_spectra(problem: Problem, cache: ModelCache, graph_key: str) -> None:
    """Give ``problem`` the spectra of its ``S`` and ``D H`` computed for an earlier point of the
    same graph (they depend on neither h, mu, the triggers nor the initial states;
    ``Problem.spectra`` is a cached property, read from the instance's dict first)."""
    spectra = cache.get(cache.spectra, graph_key, lambda: problem.spectra, limit=16)
    vars(problem).setdefault("spectra", spectra)


def _verdict(problem: Problem, cache: ModelCache, model_key: str
             ) -> tuple[Verdict, list[str]]:
    """Theorem 1 at the problem's (h, mu), and the refusal's lines (``[]`` when it holds)."""
    def make() -> tuple[Verdict, list[str]]:
        reasons = refuse_or_force(problem, force=True, action="simulate",
                                  names={"observer.h": "observer.h", "observer.mu": "observer.mu"})
        return theorem1_verdict(problem, search=False), reasons

    return cache.get(cache.verdicts, model_key, make)


def _simulated(res: SimulationResult, bound: InterEventBound | None, tol: float
               ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The measures of a finished simulation and its per-follower rows."""
    N, K, h = res.followers, res.steps, res.h
    ev = res.events_per_follower
    inter = [np.diff(e) for e in res.event_steps]
    allst = np.concatenate(inter)
    check = (check_inter_event_steps(res.event_steps, bound, horizon=K, forced=res.forced_steps)
             if bound is not None else None)
    err = res.error if res.error is not None else np.zeros((0, N))
    e = network_error(err)
    row: dict[str, Any] = {
        "total_events": res.total_events, "events_mean": res.total_events / N,
        "events_min": int(ev.min()), "events_max": int(ev.max()),
        "rate": res.total_events / (N * K), "broadcast_saving": 1 - res.total_events / (N * K),
        "min_step": int(allst.min()) if allst.size else None,
        "mean_step": float(allst.mean()) if allst.size else None,
        "max_step": int(allst.max()) if allst.size else None,
        "bound_checked": check.checked if check else None,
        "bound_violations": check.violations if check else None,
        "bound_min_margin": check.min_margin if check and check.checked else None,
        "final_error": res.final_error, "error_integral": error_integral(e, h),
        "settle_time": settle_time(e, h, tol),
    }
    # s(k, h) at every event after t0, all followers in one vectorised solve
    ends = [e[1:] for e in res.event_steps]
    cuts = np.cumsum([len(x) for x in ends])[:-1]
    flat = np.concatenate(ends)
    s_flat = np.asarray(bound.s(flat), dtype=float) if bound is not None and flat.size \
        else np.zeros(flat.size)
    ok_flat = (flat * h <= bound.valid_until) & (s_flat > 0) if bound is not None \
        else np.zeros(flat.size, dtype=bool)
    ratios, per = [], []
    for i, (sb, valid) in enumerate(zip(np.split(s_flat, cuts), np.split(ok_flat, cuts),
                                        strict=True)):
        r = inter[i][valid] / sb[valid] if valid.any() else np.zeros(0)
        ratios.append(r)
        pf = check.per_follower[i] if check else {}
        st = inter[i]
        per.append({
            "follower": i + 1, "events": int(ev[i]),
            "min_step": int(st.min()) if st.size else None,
            "mean_step": float(st.mean()) if st.size else None,
            "max_step": int(st.max()) if st.size else None,
            "bound_violations": pf.get("violations"),
            "bound_min_margin": pf.get("min_margin") if pf.get("intervals") else None,
            "tightness": float(r.min()) if r.size else None,
            "s_first_event": float(sb[0]) if sb.size and bound is not None else None,
            "s_last_event": float(sb[-1]) if sb.size and bound is not None else None,
            "late_min_step": pf.get("late_min_step"),
            "final_error": float(err[-1, i]) if err.shape[0] else None,
            "error_integral": error_integral(err[:, i], h) if err.shape[0] else None,
        })
    rs = np.concatenate(ratios)
    row["tightness"] = float(rs.min()) if rs.size else None
    row["s_events_max"] = float(s_flat.max()) if s_flat.size and bound is not None else None
    row["s_events_min"] = float(s_flat.min()) if s_flat.size and bound is not None else None
    return row, per


def _baseline(problem: Problem, period: int, tol: float) -> dict[str, Any]:
    """The periodic baseline's columns (it may overflow: then its error is infinite)."""
    K, N = problem.steps, problem.N
    out: dict[str, Any] = {"baseline_period": period,
                           "baseline_broadcasts": N * (K // period),
                           "baseline_diverged_step": None}
    try:
        res = simulate(baseline_problem(problem, period), record_errors=True)
    except NonFiniteStateError as exc:
        out.update(baseline_final_error=math.inf, baseline_error_integral=math.inf,
                   baseline_settle_time=None, baseline_diverged_step=exc.step)
        return out
    e = network_error(res.error) if res.error is not None else np.zeros(0)
    out.update(baseline_final_error=res.final_error,
               baseline_error_integral=error_integral(e, problem.h),
               baseline_settle_time=settle_time(e, problem.h, tol))
    return out


def compute_job(spec: ExperimentSpec, point: int, seed: int, cache: ModelCache
                ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """Row ``(point, seed)`` of ``points.csv`` and its rows of ``followers.csv``."""
    values = spec.grid.values(point)
    row: dict[str, Any] = {"point": point, "seed": seed, **values, "status": "ok",
                           "reason": "", "forced": False, "tolerance": spec.tolerance}
    optimal = values.get("observer.mu") == OPTIMAL
    try:
        sc = point_scenario(spec, point, seed)
        problem = Problem.from_scenario(sc)
    except SpecError as exc:
        row.update(status="invalid", reason=str(exc))
        return row, []
    graph_key = _key(sc.system.model_dump(), sc.graph.model_dump(), sc.observer.D)
    _adopt_spectra(problem, cache, graph_key)
    verdict, reasons = _verdict(problem, cache, _key(graph_key, problem.h, problem.mu))
    if optimal and verdict.feasible:
        sc = point_scenario(spec, point, seed, verdict.mu_optimal)
        problem = Problem.from_scenario(sc)
        _adopt_spectra(problem, cache, graph_key)
        verdict, reasons = _verdict(problem, cache, _key(graph_key, problem.h, problem.mu))
    model_key = _key(graph_key, problem.h, problem.mu)
    row.update(h=problem.h, mu=problem.mu if not (optimal and not verdict.feasible) else None,
               mu_optimal=verdict.mu_optimal if verdict.feasible else None,
               followers=problem.N, steps=problem.steps, run_seed=sc.run.seed,
               graph_seed=(sc.graph.seed or 0) if sc.graph.generate else None,
               rho=verdict.rho_at_mu)
    if reasons:
        row["reason"] = " | ".join(reasons)
        if not spec.force or (optimal and not verdict.feasible):
            row["status"] = "pathological" if not verdict.feasible else "infeasible_mu"
            return row, []
        row["forced"] = True
    bound = None
    if problem.envelope is not None:
        base = cache.get(cache.bounds, model_key, lambda: theorem3_bound(problem))
        if base is not None:
            bound = base.with_envelope(problem.S, problem.envelope, problem.eta_tilde0_norm)
    if bound is not None:
        row.update(gamma=bound.gamma, beta=bound.beta, beta_certified=beta_certified(bound),
                   gamma_e_alpha_h=bound.x, s_star=bound.s_star,
                   rate_bound=1 / bound.s_star if bound.s_star else None)
    t0 = time.perf_counter()
    try:
        res = simulate(problem, record_errors=True)
    except NonFiniteStateError as exc:
        row.update(status="diverged", reason=" | ".join(filter(None, [row["reason"], str(exc)])),
                   wall_time_s=time.perf_counter() - t0)
        return row, []
    measures, per = _simulated(res, bound, spec.tolerance)
    row["wall_time_s"] = time.perf_counter() - t0
    row.update(measures)
    if spec.baseline:
        period = baseline_period(res.total_events, problem.N, problem.steps)
        init_key = _key(model_key, sc.initial.model_dump(), sc.run.seed, problem.steps,
                        sc.faults.model_dump() if sc.faults else None, period)
        row.update(cache.get(cache.baselines, init_key,
                             lambda: _baseline(problem, period, spec.tolerance)))
    return row, per
