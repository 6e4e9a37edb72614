"""``etswarm analyze``: Theorem 1 and the gains for a scenario, as a JSON-ready dict.

The keys of :func:`analyze_scenario` and :func:`sweep_scenario` are a contract other tools parse:
extend them, never rename or drop one.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from etswarm.protocol.spec import Scenario
from etswarm.protocol.spectra import robust_eigenvalues
from etswarm.protocol.theory.gains import optimal_gain, property1_bound, rho_at
from etswarm.protocol.theory.sampling import (
    SamplingReport,
    Spectra,
    analyze_sampling,
    continuous_time_gain_limit,
    pair_geometry,
    sinusoidal_feasible_periods,
)
from etswarm.protocol.theory.scaling import fisher_fuller_scaling
from etswarm.protocol.theory.sweep import sweep_periods

__all__ = ["analyze_scenario", "sweep_scenario", "effective_H", "pairs_table"]


def effective_H(scenario: Scenario) -> np.ndarray:
    """``D H`` (Corollary 3) — ``H`` itself when the scenario has no ``D``."""
    return np.diag(scenario.gains()) @ scenario.topology().H


def _pairs(v: np.ndarray) -> list[list[float]]:
    return [[float(z.real), float(z.imag)] for z in v]


def _num(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def pairs_table(rep: SamplingReport) -> list[dict[str, Any]]:
    return [{
        "lambda_H": [p.lam_H.real, p.lam_H.imag], "lambda_S": [p.lam_S.real, p.lam_S.imag],
        "Q": p.q_set, "U": p.U, "V": p.V, "phi": p.phi, "psi": p.psi,
        "phase": p.phase_ok, "magnitude": p.magnitude_ok, "nonzero_spectral_mapping": p.nonzero_ok,
        "mu_interval": None if p.mu_lo is None else [max(p.mu_lo, 0.0), p.mu_hi],
    } for p in rep.pairs]


def _theorem1(S: np.ndarray, Hd: np.ndarray, h: float, mu: float) -> dict[str, Any]:
    spectra = Spectra.of(S, Hd)
    rep = analyze_sampling(spectra, h)
    geo = pair_geometry(spectra, np.array([h]))
    og = optimal_gain(geo)
    return {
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
        "eig_H": _pairs(robust_eigenvalues(Hd)),
        "eig_S": _pairs(robust_eigenvalues(S)),
        "reasons": rep.reasons,
        "pairs": pairs_table(rep),
        "_spectra": spectra,
    }


def analyze_scenario(scenario: Scenario, *, h: float | None = None, mu: float | None = None
                     ) -> dict[str, Any]:
    """Theorem 1 (Corollary 3 when the scenario has ``D``), Properties 1–2, Corollaries 1–2,
    and the same analysis with and without a diagonal scaling ``D``."""
    h = scenario.observer.h if h is None else float(h)
    mu = scenario.observer.mu if mu is None else float(mu)
    S = scenario.S()
    H = scenario.topology().H
    has_D = scenario.observer.D is not None
    out = _theorem1(S, effective_H(scenario), h, mu)
    spectra: Spectra = out.pop("_spectra")
    out["observer"] = "modified (Corollary 3, D H)" if has_D else "plain (Theorem 1, H)"
    out["property2_holds"] = out["optimum_kind"] == "intersection"
    out["corollary1"] = continuous_time_gain_limit(spectra)
    if np.all(spectra.lam_S.real == 0) and np.all(spectra.lam_S != 0):
        ivs = sinusoidal_feasible_periods(spectra, max(4 * h, h + 1e-12))
        out["corollary2_intervals"] = [[a, b] for a, b in ivs]
    # what D buys
    if has_D:
        d, source = scenario.gains(), "scenario"
        without = _theorem1(S, H, h, mu)
        without.pop("_spectra")
    else:
        d, source = fisher_fuller_scaling(H, objective="robustness").d, "fisher-fuller"
        without = None
    with_d = _theorem1(S, np.diag(d) @ H, h, mu)
    with_d.pop("_spectra")
    keep = ("feasible", "conditions", "mu_interval", "mu_optimal", "rho_optimal", "eig_H",
            "reasons")
    out["compare_D"] = {
        "D": [float(x) for x in d],
        "D_source": source,
        "with_D": {k: with_d[k] for k in keep},
        "without_D": {k: (without or out)[k] for k in keep},
    }
    out["inter_event"] = _inter_event(scenario.with_overrides(h=h, mu=mu))
    return out


def _inter_event(scenario: Scenario) -> dict[str, Any] | None:
    """Theorems 3–4 at the scenario's (h, mu): gamma, beta, s*, tau_d* (None if periodic)."""
    from .simulation import theorem3_bound  # local: simulation imports this module

    b = theorem3_bound(scenario)
    if b is None:
        return None
    return {"applicable": b.applicable, "reason": b.reason, "gamma": _num(b.gamma),
            "beta": _num(b.beta), "beta_method": b.beta_info.method if b.beta_info else None,
            "gamma_e_alpha_h": _num(b.gamma * math.exp(b.alpha * b.h)), "chi1": _num(b.chi1),
            "chi2": _num(b.chi2), "s_star": _num(b.s_star), "tau_d_star": _num(b.tau_d_star),
            "s_at_k": {str(k): float(b.s(k)) for k in (1, 10, 100, 1000, 10000)},
            "corollary4": b.skew}


def sweep_scenario(scenario: Scenario, h0: float, h1: float, n: int) -> dict[str, Any]:
    """Theorem 1 over ``n`` values of ``h`` in ``[h0, h1]``, the exact boundaries of the feasible
    set, the per-``h`` gain interval and optimal gain, and the same with a scaling ``D``."""
    S = scenario.S()
    H = scenario.topology().H
    spectra = Spectra.of(S, effective_H(scenario))
    sw = sweep_periods(spectra, h0, h1, n)
    geo = pair_geometry(spectra, sw.h)
    from etswarm.protocol.theory.sampling import gain_interval  # local: keeps the import list short
    lo, hi, feas = gain_interval(geo)
    og = optimal_gain(geo)
    if scenario.observer.D is not None:
        other, label = Spectra.of(S, H), "without_D"
        d = scenario.gains()
    else:
        d = fisher_fuller_scaling(H, objective="robustness").d
        other, label = Spectra.of(S, np.diag(d) @ H), "with_D"
    sw2 = sweep_periods(other, h0, h1, n)
    return {
        "h": [float(x) for x in sw.h],
        "feasible": [bool(x) for x in sw.feasible],
        "intervals": [[a, b] for a, b in sw.intervals],
        "boundaries": [{"h": b.h, "enters": b.enters, "conditions": b.conditions,
                        "reason": b.reason} for b in sw.boundaries],
        "isolated_infeasible": sw.isolated_infeasible,
        "mu_lo": [_num(x) for x in lo], "mu_hi": [_num(x) for x in hi],
        "mu_optimal": [float(x) for x in og.mu], "rho_optimal": [float(x) for x in og.rho],
        "feasible_fraction": float(np.mean(feas)),
        "grid_points": sw.grid_points,
        "notes": sw.notes,
        "compare_D": {
            "D": [float(x) for x in d],
            "D_source": "scenario" if scenario.observer.D is not None else "fisher-fuller",
            label: {"intervals": [[a, b] for a, b in sw2.intervals],
                    "isolated_infeasible": sw2.isolated_infeasible,
                    "feasible_fraction": float(np.mean(sw2.feasible))},
        },
    }
