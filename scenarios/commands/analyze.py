"""``etswarm analyze SCENARIO [--h H] [--mu MU] [--sweep H0:H1:N] [--plot FILE] [--json]``.

The work is estimated first (:mod:`.costs`) and refused with a way out when it will not fit:
``--no-bound`` skips Theorems 3-4 (the dense N n x N n F and its beta scan), ``--no-scaling``
the comparison with a Fisher-Fuller D (Corollary 3), ``--beta-steps`` caps the beta scan.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import MAX_H_NORM
from etswarm.scenarios.commands.argtypes import (
    add_model_options,
    figure_file,
    positive_int,
    sweep_range,
)
from etswarm.scenarios.library import open_problem
from etswarm.scenarios.results.analysis import analyze, sweep
from etswarm.scenarios.results.console import rows_shown, stdout_console
from etswarm.scenarios.results.costs import NO_WAY_OUT, analyze_costs, spectra_costs, sweep_costs
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.limits import machine_limits
from etswarm.scenarios.results.numbers import fmt_interval, fmt_number, s_star_text

__all__ = ["add_parser", "parse_sweep", "AnalyzeOptions", "render_analysis", "render_sweep",
           "check_sweep_range"]


def parse_sweep(text: str) -> tuple[float, float, int]:
    """``H0:H1:N`` -> ``(h0, h1, n)`` (:data:`.argtypes.sweep_range`); :class:`SpecError`."""
    try:
        return sweep_range(text)
    except argparse.ArgumentTypeError as exc:
        raise SpecError(str(exc), field="--sweep") from None


@dataclass(frozen=True)
class AnalyzeOptions:
    scenario: str
    h: float | None = None
    mu: float | None = None
    sweep: tuple[float, float, int] | None = None
    plot: Path | None = None
    json: bool = False
    bound: bool = True
    scaling: bool = True
    beta_steps: int | None = None

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> AnalyzeOptions:
        return cls(a.scenario, a.h, a.mu, a.sweep, a.plot, a.json, not a.no_bound,
                   not a.no_scaling, a.beta_steps)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("analyze", help="is h pathological, and why; gains; feasibility map",
                       description="Theorem 1 (and Corollary 3 with D), the feasible gain "
                                   "interval, the optimal gain, Property 1's bound.",
                       allow_abbrev=False)
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario TOML file or a library name")
    add_model_options(p, steps=False)
    p.add_argument("--sweep", metavar="H0:H1:N", type=sweep_range,
                   help="feasibility over N values of h")
    p.add_argument("--plot", metavar="FILE.png", type=figure_file,
                   help="write the (h, mu) feasibility map")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--no-bound", action="store_true",
                   help="skip Theorems 3-4 (the dense N n x N n F and its beta scan)")
    p.add_argument("--no-scaling", action="store_true",
                   help="skip the comparison with a Fisher-Fuller D (Corollary 3)")
    p.add_argument("--beta-steps", type=positive_int, default=None, metavar="K",
                   help="powers of F the scan for Theorem 3's beta may take")
    p.set_defaults(func=run)


def check_sweep_range(problem: Problem, h0: float, h1: float) -> None:
    """A sweep may not go where e^(Sh) has lost its accuracy (``h ||S||_1 <= MAX_H_NORM``), nor
    below the smallest h Theorem 1 can be computed with (:attr:`Problem.smallest_h`)."""
    h_min = problem.smallest_h
    if h_min is not None and h0 < h_min:
        raise SpecError(f"H0 = {h0:g} is too small to compute with (|lambda_i(H)| h underflows "
                        f"in Theorem 1's alpha_(i,q), eq. (15)); start the sweep at H0 >= "
                        f"{h_min:.3g}", field="--sweep")
    norm = float(abs(problem.S).sum(axis=0).max())
    if h1 * norm > MAX_H_NORM:
        raise SpecError(f"H1 = {h1:g} gives h * ||S||_1 = {h1 * norm:.3g}, beyond {MAX_H_NORM:g} "
                        "where e^(Sh) has no accuracy left; end the sweep at H1 <= "
                        f"{MAX_H_NORM / norm:.3g}", field="--sweep")


def run(args: argparse.Namespace) -> int:
    opts = AnalyzeOptions.from_args(args)
    sc, problem = open_problem(opts.scenario, h=opts.h, mu=opts.mu)
    src = opts.scenario
    limits = machine_limits()
    if opts.sweep is not None:
        check_sweep_range(problem, opts.sweep[0], opts.sweep[1])
    budget.refuse_unless_fits(spectra_costs(problem, way_out=NO_WAY_OUT), limits, source=src)
    plot_costs = []
    if opts.plot is not None:
        lo_h, hi_h = opts.sweep[:2] if opts.sweep else (problem.h * 0.05, problem.h * 2)
        plot_costs = sweep_costs(problem, lo_h, hi_h, 600, scaling=False)
    if opts.sweep is not None:
        h0, h1, n = opts.sweep
        budget.refuse_unless_fits(sweep_costs(problem, h0, h1, n, scaling=opts.scaling)
                                  + plot_costs, limits, source=src, field="--sweep")
        out = sweep(problem, h0, h1, n, scaling=opts.scaling)
        lo_h, hi_h = h0, h1
        renderable = render_sweep(problem.name, out)
    else:
        budget.refuse_unless_fits(analyze_costs(problem, bound=opts.bound, scaling=opts.scaling,
                                                beta_max_steps=opts.beta_steps) + plot_costs,
                                  limits, source=src)
        out = analyze(problem, bound=opts.bound, scaling=opts.scaling,
                      beta_max_steps=opts.beta_steps)
        lo_h, hi_h = problem.h * 0.05, problem.h * 2
        renderable = render_analysis(problem.name, out)
    if opts.plot is not None:
        from etswarm.scenarios.plots.summary import feasibility_map

        out["plot"] = str(feasibility_map(problem.spectra, lo_h, hi_h, opts.plot,
                                          mark=(problem.h, problem.mu), title=problem.name))
    if opts.json:
        print(dumps(out))
    else:
        stdout_console().print(renderable)
    return 0


def _c(pair: list[float]) -> str:
    re, im = pair
    if im == 0:
        return f"{re:.6g}"
    return f"{re:.6g}{im:+.6g}j"


def _ok(x: bool | None) -> str:
    return {True: "[green]yes[/]", False: "[red]NO[/]", None: "—"}[x]


def _theorem3_text(ie: dict[str, Any]) -> Text:
    """Theorems 3-4 in one line, gamma, beta and s*(h) at one precision (10 digits)."""
    if not ie["applicable"]:
        return Text(f"Theorem 3: {ie['reason']}")
    s = s_star_text(ie["s_star"], applicable=True, x=ie["gamma_e_alpha_h"], digits=10)
    cert = "" if ie["beta_certified"] else " (scan capped: a lower bound, see --beta-steps)"
    tau = "" if ie["tau_d_star"] is None else f", tau_d* = {fmt_number(ie['tau_d_star'], 10)}"
    return Text(f"Theorem 3: gamma = {fmt_number(ie['gamma'], 10)}, beta = "
                f"{fmt_number(ie['beta'], 10)}{cert}, s*(h) = {s}{tau}")


def render_analysis(name: str, out: dict[str, Any]) -> RenderableType:
    """The report of ``etswarm analyze`` as rich renderables."""
    verdict = "[green]non-pathological[/]" if out["feasible"] else "[red]PATHOLOGICAL[/]"
    parts: list[RenderableType] = [Text.from_markup(
        f"[bold]{name}[/]: h = {out['h']:.10g} is {verdict} ({out['observer']})")]
    t = Table(title="Theorem 1 conditions", show_header=True)
    t.add_column("condition")
    t.add_column("holds")
    for k in ("phase", "magnitude", "nonzero_spectral_mapping", "gain_intersection"):
        t.add_row(k.replace("_", " "), _ok(out["conditions"][k]))
    g = Table(title="Gains", show_header=False)
    g.add_column("quantity")
    g.add_column("value")
    iv = out["mu_interval"]
    g.add_row("feasible mu interval", fmt_interval(iv, 10))
    g.add_row("optimal mu* (exact minimax)", fmt_number(out["mu_optimal"], 10))
    g.add_row("rho(F(mu*))", fmt_number(out["rho_optimal"], 10))
    g.add_row("optimum at", out["optimum_kind"] + ("" if out["property2_holds"] else
                                                   "  (Property 2 does not hold here)"))
    g.add_row("Property 1 lower bound", fmt_number(out["rho_lower_bound"], 10))
    g.add_row(f"rho(F(mu)) at mu = {out['mu']:g}",
              fmt_number(out["rho_at_mu"], 10) + ("" if out["mu_in_interval"] else
                                             "  [red](mu outside the interval)[/]"))
    eig_H, more_eig = rows_shown(out["eig_H"], "eigenvalues")
    g.add_row("eig(H)", ", ".join(_c(z) for z in eig_H) + (f" {more_eig}" if more_eig else ""))
    g.add_row("eig(S)", ", ".join(_c(z) for z in out["eig_S"]))
    p = Table(title="Eigen-pairs (one per conjugate class)")
    shown, more = rows_shown(out["pairs"], "eigen-pairs")
    for col in ("lambda_i(H)", "lambda_q(S)", "Q", "psi", "I", "II", "III", "(mu_lo, mu_hi)"):
        key = {"lambda_i(H)": "lambda_H", "lambda_q(S)": "lambda_S"}.get(col)
        # an eigenvalue is never cut: its column is as wide as its widest value
        width = max((len(_c(r[key])) for r in shown), default=0) if key else None
        p.add_column(col, min_width=width, no_wrap=key is not None)
    for r in shown:
        iv = r["mu_interval"]
        p.add_row(_c(r["lambda_H"]), _c(r["lambda_S"]), f"Q{r['Q']}", f"{r['psi']:.5g}",
                  _ok(r["phase"]), _ok(r["magnitude"]), _ok(r["nonzero_spectral_mapping"]),
                  fmt_interval(iv, 6, empty="—"))
    parts += [t, g, p] + ([Text(more, style="dim")] if more else [])
    parts += [Text.from_markup(f"[red]•[/] {reason}") for reason in out["reasons"]]
    if out.get("inter_event") is not None:
        parts.append(_theorem3_text(out["inter_event"]))
    cd = out["compare_D"]
    w = cd["with_D"]
    if w is not None:
        d = ", ".join(fmt_number(x, 4) for x in cd["D"])
        parts.append(Text(f"With D = [{d}] ({cd['D_source']}): "
                          f"{'feasible' if w['feasible'] else 'pathological'}, mu interval "
                          f"{fmt_interval(w['mu_interval'], 10)}, rho* = "
                          f"{fmt_number(w['rho_optimal'], 10)}"))
    parts += [Text(note, style="dim") for note in out.get("notes", [])]
    return Group(*parts)


#: the digits of every sampling period a sweep prints (its ends are bisected to 1e-13)
SWEEP_DIGITS = 12


def render_sweep(name: str, out: dict[str, Any]) -> RenderableType:
    """The report of ``etswarm analyze --sweep`` as rich renderables."""
    parts: list[RenderableType] = [Text.from_markup(
        f"[bold]{name}[/]: feasible sampling periods (Theorem 1): "
        f"{100 * out['feasible_fraction']:.1f}% of the {out['points']} points asked")]
    t = Table(title="Feasible intervals of h")
    t.add_column("from")
    t.add_column("to")
    for a, b in out["intervals"]:
        t.add_row(fmt_number(a, SWEEP_DIGITS), fmt_number(b, SWEEP_DIGITS))
    parts.append(t)
    for b in out["boundaries"]:
        word = "enters" if b["enters"] else "leaves"
        parts.append(Text(f"h = {fmt_number(b['h'], SWEEP_DIGITS)} {word} the feasible set: "
                          f"{b['reason']}"))
    if out["isolated_infeasible"]:
        parts.append(Text("isolated pathological points: "
                          + ", ".join(fmt_number(x, SWEEP_DIGITS)
                                      for x in out["isolated_infeasible"])))
    for label in ("with_D", "without_D"):
        if label in out["compare_D"]:
            ivs = out["compare_D"][label]["intervals"]
            parts.append(Text(f"{label.replace('_', ' ')}: "
                              + ", ".join(fmt_interval(iv, SWEEP_DIGITS) for iv in ivs)))
    parts += [Text(note, style="dim") for note in out["notes"]]
    return Group(*parts)
