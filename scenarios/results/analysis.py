"""``etswarm analyze``: Theorem 1 and the gains of a problem, as JSON-ready dicts.

The keys of :func:`analyze` and :func:`sweep` are a contract other tools parse: extend them,
never rename or drop one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from etswarm.protocol.problem import Problem
from etswarm.protocol.spectra import Spectra, robust_eigenvalues
from etswarm.protocol.theory.bounds import beta_certified, theorem3_bound
from etswarm.protocol.theory.gains import optimal_gain, property1_bound, rho_at
from etswarm.protocol.theory.sampling import (
    SamplingReport,
    analyze_sampling,
    continuous_time_gain_limit,
    gain_interval,
    pair_geometry,
    sinusoidal_feasible_periods,
)
from etswarm.protocol.theory.scaling import fisher_fuller_scaling
from etswarm.protocol.theory.structured import beta_is_upper_bound
from etswarm.protocol.theory.sweep import sweep_periods
from etswarm.scenarios.results.costs import scaling_skipped
from etswarm.scenarios.results.jsonout import json_safe

__all__ = ["analyze", "sweep", "pairs_table", "theorem1_at", "theorem1_gains",
           "inter_event_summary"]


def _pairs(v: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in v]


def pairs_table(rep: SamplingReport) -> list[dict[str, Any]]:
    """Theorem 1 per eigen-pair (one per conjugate class): the quantities of eq. (6), the
    conditions I-III and the pair's gain interval (13)."""
    return [{
        "lambda_H": [p.lam_H.real, p.lam_H.imag], "lambda_S": [p.lam_S.real, p.lam_S.imag],
        "Q": p.q_set, "U": p.U, "V": p.V, "phi": p.phi, "psi": p.psi,
        "phase": p.phase_ok, "magnitude": p.magnitude_ok, "nonzero_spectral_mapping": p.nonzero_ok,
        "mu_interval": None if p.mu_lo is None else [max(p.mu_lo, 0.0), p.mu_hi],
    } for p in rep.pairs]


def theorem1_gains(spectra: Spectra, h: float, mu: float) -> tuple[SamplingReport, dict[str, Any]]:
    """Theorem 1 at ``h`` (conditions, reasons, gain interval (13)), the optimal gain, Property
    1's bound and :math:`\\rho(F(\\mu))`: the one computation behind ``analyze`` and the
    refusals of ``simulate`` and ``run`` (:mod:`.verdict`)."""
    rep = analyze_sampling(spectra, h)
    geo = pair_geometry(spectra, np.array([h]))
    og = optimal_gain(geo)
    return rep, {
        "h": h,
        "feasible": rep.feasible,
        "conditions": rep.conditions,
        "mu_interval": list(rep.mu_interval) if rep.mu_interval else None,
        "mu_optimal": float(og.mu[0]),
        "rho_optimal": float(og.rho[0]),
        "optimum_kind": str(og.kind[0]),
        "rho_lower_bound": float(property1_bound(geo)[0]),
        "mu": mu,
        "rho_at_mu": float(rho_at(geo, mu)[0]),
        "mu_in_interval": bool(rep.mu_interval is not None
                               and rep.mu_interval[0] < mu < rep.mu_interval[1]),
    }


def theorem1_at(spectra: Spectra, S: np.ndarray, Hd: np.ndarray | None, h: float, mu: float
                ) -> dict[str, Any]:
    """Theorem 1 (Corollary 3 with :math:`DH`), Properties 1-2 and :math:`\\rho(F(\\mu))` at
    one ``h``, for the spectra of ``S`` and ``Hd`` (``Hd = None``: its eigenvalues are those
    of ``spectra``, for a large graph whose dense ``Hd`` is never formed)."""
    rep, out = theorem1_gains(spectra, h, mu)
    out["eig_H"] = _pairs(robust_eigenvalues(Hd) if Hd is not None else spectra.eig_H)
    out["eig_S"] = _pairs(robust_eigenvalues(S))
    out["reasons"] = rep.reasons
    out["pairs"] = pairs_table(rep)
    return out


def _scaling(problem: Problem) -> tuple[np.ndarray, str]:
    """The scenario's own ``D``, or a Fisher-Fuller ``D`` (Corollary 3) to compare with."""
    if not np.all(problem.d == 1.0):
        return problem.d, "scenario"
    return fisher_fuller_scaling(problem.H, objective="robustness").d, "fisher-fuller"


def analyze(problem: Problem, *, bound: bool = True, scaling: bool = True,
            beta_max_steps: int | None = None) -> dict[str, Any]:
    """Theorem 1 (Corollary 3 when the problem has ``D``), Properties 1-2, Corollaries 1-2,
    the same analysis with and without a diagonal scaling ``D``, and Theorems 3-4."""
    S, h, mu = problem.S, problem.h, problem.mu
    big = problem.structured
    has_D = not np.all(problem.d == 1.0)
    skipped = scaling_skipped(problem) if scaling else None
    scaling = scaling and skipped is None
    spectra = problem.spectra
    out = theorem1_at(spectra, S, None if big else problem.Hd, h, mu)
    out["observer"] = "modified (Corollary 3, D H)" if has_D else "plain (Theorem 1, H)"
    out["property2_holds"] = out["optimum_kind"] == "intersection"
    out["corollary1"] = continuous_time_gain_limit(spectra)
    if np.all(spectra.lam_S.real == 0) and np.all(spectra.lam_S != 0):
        ivs = sinusoidal_feasible_periods(spectra, max(4 * h, h + 1e-12))
        out["corollary2_intervals"] = [[a, b] for a, b in ivs]
    out["notes"] = []
    keep = ("feasible", "conditions", "mu_interval", "mu_optimal", "rho_optimal", "eig_H",
            "reasons")
    if has_D or scaling:
        d, source = _scaling(problem)
        if has_D:
            H = problem.H_sparse if big else problem.H
            without = theorem1_at(Spectra.of(S, H), S, None if big else H, h, mu)
            with_d = out
        else:
            without = out
            DH = d[:, None] * problem.H
            with_d = theorem1_at(Spectra.of(S, DH), S, DH, h, mu)
        out["compare_D"] = {
            "D": [float(x) for x in d],
            "D_source": source,
            "with_D": {k: with_d[k] for k in keep},
            "without_D": {k: without[k] for k in keep},
        }
    else:
        why = skipped or "not computed (--no-scaling)"
        out["compare_D"] = {"D": None, "D_source": why,
                            "with_D": None, "without_D": {k: out[k] for k in keep}}
        out["notes"].append(f"no Fisher-Fuller D compared: {why}" if skipped else
                            "no Fisher-Fuller D compared (--no-scaling)")
    if bound:
        out["inter_event"] = inter_event_summary(problem, beta_max_steps=beta_max_steps)
    else:
        out["inter_event"] = None
        out["notes"].append("Theorems 3-4 not computed (--no-bound)")
    return json_safe(out)


def inter_event_summary(problem: Problem, *, beta_max_steps: int | None = None
                        ) -> dict[str, Any] | None:
    """Theorems 3-4 at the problem's (h, mu): gamma, beta, s*, tau_d* (None if periodic)."""
    b = theorem3_bound(problem, beta_max_steps=beta_max_steps)
    if b is None:
        return None
    return {"applicable": b.applicable, "reason": b.reason, "gamma": b.gamma,
            "beta": b.beta, "beta_method": b.beta_info.method if b.beta_info else None,
            "gamma_e_alpha_h": b.x, "chi1": b.chi1, "chi2": b.chi2, "s_star": b.s_star,
            "tau_d_star": b.tau_d_star,
            "beta_certified": beta_certified(b),
            "beta_is_upper_bound": beta_is_upper_bound(b),
            "theory_path": "structured" if problem.structured else "dense",
            "s_at_k": {str(k): float(b.s(k)) for k in (1, 10, 100, 1000, 10000)},
            "corollary4": b.skew}


def sweep(problem: Problem, h0: float, h1: float, n: int, *, scaling: bool = True
          ) -> dict[str, Any]:
    """Theorem 1 over ``n`` values of ``h`` in ``[h0, h1]``, the exact boundaries of the feasible
    set, the per-``h`` gain interval and optimal gain, and the same with a scaling ``D``.

    ``points`` is ``n``, the length of every per-``h`` list (``h``, ``feasible``, ``mu_lo``,
    ``mu_hi``, ``mu_optimal``, ``rho_optimal``; ``feasible_fraction`` is over them);
    ``grid_points`` the size of the internal grid the boundaries were found on (at least 4096,
    :func:`~etswarm.protocol.theory.sweep.grid_points`), which is not the sweep's."""
    S = problem.S
    skipped = scaling_skipped(problem) if scaling else None
    scaling = scaling and skipped is None
    spectra = problem.spectra
    sw = sweep_periods(spectra, h0, h1, n)
    geo = pair_geometry(spectra, sw.h)
    lo, hi, feas = gain_interval(geo)
    og = optimal_gain(geo)
    notes = list(sw.notes)
    if scaling or not np.all(problem.d == 1.0):
        d, source = _scaling(problem)
        if source == "scenario":
            H = problem.H_sparse if problem.structured else problem.H
            other, label = Spectra.of(S, H), "without_D"
        else:
            other, label = Spectra.of(S, d[:, None] * problem.H), "with_D"
        sw2 = sweep_periods(other, h0, h1, n)
        compare: dict[str, Any] = {
            "D": [float(x) for x in d],
            "D_source": source,
            label: {"intervals": [[a, b] for a, b in sw2.intervals],
                    "isolated_infeasible": sw2.isolated_infeasible,
                    "feasible_fraction": float(np.mean(sw2.feasible))},
        }
    else:
        compare = {"D": None, "D_source": skipped or "not computed (--no-scaling)"}
        notes.append(f"no Fisher-Fuller D compared: {skipped}" if skipped else
                     "no Fisher-Fuller D compared (--no-scaling)")
    return json_safe({
        "h": [float(x) for x in sw.h],
        "feasible": [bool(x) for x in sw.feasible],
        "intervals": [[a, b] for a, b in sw.intervals],
        "boundaries": [{"h": b.h, "enters": b.enters, "conditions": b.conditions,
                        "reason": b.reason} for b in sw.boundaries],
        "isolated_infeasible": sw.isolated_infeasible,
        "mu_lo": list(lo), "mu_hi": list(hi),
        "mu_optimal": [float(x) for x in og.mu], "rho_optimal": [float(x) for x in og.rho],
        "feasible_fraction": float(np.mean(feas)),
        "points": int(sw.h.size),
        "grid_points": sw.grid_points,
        "notes": notes,
        "compare_D": compare,
    })
