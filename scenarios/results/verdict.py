r"""Theorem 1's verdict on a run's ``(h, mu)``, and the refusal of ``simulate`` and ``run``.

A pathological ``h`` (no :math:`\mu > 0` makes :math:`F(\mu)` Schur, Theorem 1) or a gain
outside the feasible interval (13) gives an estimation error that does not converge; ``simulate``
and ``run`` refuse them (:class:`RefusalError`, a :class:`~etswarm.protocol.errors.SpecError`) with
the failing conditions from the analysis (:func:`.analysis.theorem1_gains`, one line each), the
nearest feasible ``h`` on either side (the exact interval ends of
:func:`etswarm.protocol.theory.sweep.sweep_periods`), or the interval and :math:`\mu^*`.
``--force`` (``force=True``) runs anyway and the report says ``"forced": true`` with the reasons.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.spectra import Spectra
from etswarm.protocol.theory.sweep import grid_points, sweep_periods
from etswarm.scenarios.library import CLI_NAMES
from etswarm.scenarios.results.analysis import theorem1_gains
from etswarm.scenarios.results.costs import spectra_costs
from etswarm.scenarios.results.limits import machine_limits

__all__ = ["Verdict", "RefusalError", "theorem1_verdict", "nearest_feasible_h", "refuse_or_force",
           "forced_keys", "SEARCH_FACTORS"]

#: the windows [h / f, h f] searched, in turn, for the nearest feasible h
SEARCH_FACTORS = (2.0, 16.0)


class RefusalError(SpecError):
    """``simulate`` / ``run`` refuse a pathological h or an infeasible mu; ``details`` are the
    failing conditions, one line each. ``--force`` (``force=True``) runs anyway."""

    def __init__(self, message: str, *, details: list[str] | None = None,
                 field: str | None = None, source: str | None = None):
        super().__init__(message, field=field, source=source)
        self.details = list(details or [])


@dataclass(frozen=True)
class Verdict:
    """Theorem 1 at a problem's ``h`` and ``mu``."""

    h: float
    mu: float
    feasible: bool                        # some mu > 0 makes F(mu) Schur at this h
    reasons: list[str]                    # the failing conditions, one sentence each
    mu_interval: tuple[float, float] | None
    mu_optimal: float
    rho_optimal: float
    rho_at_mu: float
    mu_in_interval: bool
    below: float | None = None            # the nearest feasible h below (an interval's end)
    above: float | None = None            # ... and above (an interval's start)
    isolated: bool = False                # h is an isolated pathological point
    searched: tuple[float, float] | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """``h`` feasible and ``mu`` inside its interval: the error converges."""
        return self.feasible and self.mu_in_interval


def nearest_feasible_h(spectra: Spectra, h: float, *, limits: budget.Limits | None = None
                       ) -> tuple[float | None, float | None, bool, tuple[float, float] | None,
                                  str]:
    """``(below, above, isolated, window, note)``: the ends of the feasible intervals nearest
    to a pathological ``h`` in ``[h/2, 2h]``, then ``[h/16, 16h]``; ``isolated`` when ``h``
    lies inside a feasible interval (an isolated pathological point, condition III). A search
    that would not fit in a tenth of the time budget is skipped (``note`` says so)."""
    lim = machine_limits() if limits is None else limits
    below = above = None
    window = None
    for f in SEARCH_FACTORS:
        lo, hi = h / f, h * f
        m, _ = grid_points(spectra, lo, hi, 2)
        cost = budget.sweep(m, 2, int(spectra.pairs.shape[0]), passes=1)
        if cost.seconds > 0.1 * lim.seconds or cost.bytes > 0.5 * lim.memory_bytes:
            return below, above, False, window, (
                f"nearest feasible h not searched in [{lo:.6g}, {hi:.6g}]: about "
                f"{budget.fmt_seconds(cost.seconds)}; try analyze --sweep")
        sw = sweep_periods(spectra, lo, hi, 2)
        window = (lo, hi)
        if any(a < h < b for a, b in sw.intervals):
            return None, None, True, window, ""
        below = max((b for a, b in sw.intervals if b <= h), default=None)
        above = min((a for a, b in sw.intervals if a >= h), default=None)
        if below is not None and above is not None:
            break
    return below, above, False, window, ""


def theorem1_verdict(problem: Problem, *, search: bool = True,
                     limits: budget.Limits | None = None) -> Verdict:
    """Theorem 1 at ``problem.h`` and ``problem.mu`` (Corollary 3 with its ``D``); for a
    pathological ``h`` and ``search``, the nearest feasible ``h`` on either side."""
    spectra = problem.spectra
    rep, g = theorem1_gains(spectra, problem.h, problem.mu)
    v = Verdict(problem.h, problem.mu, bool(rep.feasible), list(rep.reasons),
                rep.mu_interval, g["mu_optimal"], g["rho_optimal"], g["rho_at_mu"],
                g["mu_in_interval"])
    if v.feasible or not search:
        return v
    below, above, isolated, window, note = nearest_feasible_h(spectra, problem.h, limits=limits)
    return Verdict(**{**v.__dict__, "below": below, "above": above, "isolated": isolated,
                      "searched": window, "notes": [note] if note else []})


def _h_message(v: Verdict) -> str:
    if v.isolated:
        near = (f"it is an isolated pathological point: any h near it is feasible, e.g. "
                f"{v.h * (1 - 1e-6):.10g}")
    elif v.searched is None:
        near = v.notes[0] if v.notes else ""
    else:
        lo, hi = v.searched
        b = f"just below {v.below:.10g}" if v.below is not None else f"none in [{lo:.6g}, h]"
        a = f"just above {v.above:.10g}" if v.above is not None else f"none in [h, {hi:.6g}]"
        near = f"the nearest feasible h are {b} and {a} (exact interval ends)"
    return (f"h = {v.h:.10g} is pathological (Theorem 1: no mu > 0 makes F(mu) Schur, the "
            f"error does not converge)" + (f"; {near}" if near else ""))


def _mu_message(v: Verdict) -> str:
    lo, hi = v.mu_interval if v.mu_interval else (float("nan"), float("nan"))
    return (f"mu = {v.mu:.10g} is outside the feasible interval ({lo:.10g}, {hi:.10g}) at "
            f"h = {v.h:.10g} (rho(F(mu)) = {v.rho_at_mu:.6g} >= 1, Theorem 1: the error does "
            f"not converge); the optimal gain is mu* = {v.mu_optimal:.10g} (rho = "
            f"{v.rho_optimal:.9g})")


def refuse_or_force(problem: Problem, *, force: bool, action: str, source: str | None = None,
                    names: Mapping[str, str] = CLI_NAMES, overridden: Mapping[str, bool] = {},
                    limits: budget.Limits | None = None) -> list[str]:
    """``[]`` when Theorem 1 holds at the problem's ``(h, mu)``; otherwise raise
    :class:`RefusalError`, or with ``force`` return the reasons (the report's ``forced_reasons``).

    ``overridden``: which of ``observer.h``, ``observer.mu`` came from an option (the error then
    names ``names[key]``, e.g. ``--h``, else the scenario's key).
    """
    def name(key: str) -> str:
        return names.get(key, key) if overridden.get(key) else key

    lim = machine_limits() if limits is None else limits
    check = spectra_costs(problem)
    need, take = sum(c.bytes for c in check), sum(c.seconds for c in check)
    if force and (need > lim.memory_bytes or take > lim.seconds):
        return [f"Theorem 1 not checked: {check[0].what} would need about "
                f"{budget.fmt_bytes(need)} and {budget.fmt_seconds(take)}"]
    v = theorem1_verdict(problem, search=not force, limits=lim)
    if v.ok:
        return []
    def opt(key: str, value: str) -> str:
        n = names.get(key, key)
        return f"{n} {value}" if n.startswith("-") else f"{n}={value}"

    if not v.feasible:
        field, msg = name("observer.h"), _h_message(v)
        fix = f"choose another h ({opt('observer.h', 'H')})"
    else:
        field, msg = name("observer.mu"), _mu_message(v)
        fix = f"choose mu in the interval ({opt('observer.mu', f'{v.mu_optimal:.6g}')})"
    details = v.reasons if not v.feasible else []
    if force:
        return [f"{field}: {msg}", *details]
    forcing = "add --force" if names.get("observer.h", "").startswith("-") else \
        "pass force=True"
    raise RefusalError(f"{msg}; {fix}, or {forcing} to {action} anyway", details=details,
                       field=field, source=source)


def forced_keys(reasons: list[str]) -> dict[str, object]:
    """The report's keys: ``forced`` (the run was refused and ran with --force) and its
    ``forced_reasons``."""
    return {"forced": bool(reasons), "forced_reasons": list(reasons)}
