"""``etswarm simulate SCENARIO [--steps K] [--h H] [--mu MU] [--out DIR] [--plot F] [--json]``.

A pathological h or a gain outside the feasible interval is refused (:mod:`.verdict`) unless
``--force``; the work is estimated first (:mod:`.costs`) and refused with a way out when it will
not fit (fewer ``--steps``, ``--beta-steps``, ``--no-bound``).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from etswarm.agents.records.rundir import atomic_write
from etswarm.protocol import budget
from etswarm.protocol.spec.scenario import Scenario
from etswarm.scenarios.commands.argtypes import (
    add_bound_options,
    add_force_option,
    add_model_options,
    figure_file,
    output_dir,
)
from etswarm.scenarios.commands.fault_options import add_fault_arguments, fault_overrides
from etswarm.scenarios.library import open_problem
from etswarm.scenarios.results.console import rows_shown, stdout_console
from etswarm.scenarios.results.costs import CHECK_WAY_OUT, simulate_costs, spectra_costs
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.limits import machine_limits
from etswarm.scenarios.results.numbers import VACUOUS, fmt_number, s_star_text
from etswarm.scenarios.results.simulation import SimulationRun, run_simulation, run_summary
from etswarm.scenarios.results.summary import RunSummary, Theorem3Check
from etswarm.scenarios.results.verdict import forced_keys, refuse_or_force

__all__ = ["add_parser", "SimulateOptions", "render_simulation", "write_simulation"]


@dataclass(frozen=True)
class SimulateOptions:
    scenario: str
    steps: int | None = None
    h: float | None = None
    mu: float | None = None
    beta_steps: int | None = None
    out: Path | None = None
    plot: Path | None = None
    json: bool = False
    keepalive: int | None = None
    faults: dict[str, Any] | None = None
    force: bool = False
    bound: bool = True

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> SimulateOptions:
        keepalive, faults = fault_overrides(a)
        return cls(a.scenario, a.steps, a.h, a.mu, a.beta_steps, a.out, a.plot, a.json,
                   keepalive, faults, a.force, not a.no_bound)


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="exact in-process simulation, checked against Theorem 3",
                       description="Simulate the observer network exactly at the sampling "
                                   "instants and compare inter-event steps with s(k,h).",
                       allow_abbrev=False)
    p.add_argument("scenario", metavar="SCENARIO", help="a scenario TOML file or a library name")
    add_model_options(p)
    add_bound_options(p)
    add_force_option(p)
    p.add_argument("--out", metavar="DIR", type=output_dir,
                   help="write result.npz, report.json and a figure")
    p.add_argument("--plot", metavar="FILE.png", type=figure_file,
                   help="write the error / inter-event figure")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    add_fault_arguments(p)
    p.set_defaults(func=run)


def write_simulation(out: Path, sim: SimulationRun, report: dict[str, Any], scenario: Scenario
                     ) -> list[Path]:
    """``result.npz`` (arrays), ``report.json`` and ``scenario.toml`` in ``out``; their
    paths."""
    import io

    out.mkdir(parents=True, exist_ok=True)
    res = sim.result
    arrays: dict[str, Any] = {"eta": res.eta, "v": res.v, "error": res.error}
    for i, ev in enumerate(res.event_steps):
        arrays[f"events_{i + 1}"] = ev
    if sim.bound is not None and sim.bound.applicable:
        arrays["s_bound"] = sim.bound.s(np.arange(res.steps + 1))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    atomic_write(out / "result.npz", buf.getvalue())
    atomic_write(out / "report.json", dumps(report, indent=2))
    atomic_write(out / "scenario.toml", scenario.to_toml())
    return [out / "result.npz", out / "report.json", out / "scenario.toml"]


def run(args: argparse.Namespace) -> int:
    opts = SimulateOptions.from_args(args)
    sc, problem = open_problem(opts.scenario, h=opts.h, mu=opts.mu, steps=opts.steps,
                               keepalive=opts.keepalive, faults=opts.faults)
    steps_field = "--steps" if opts.steps is not None else "run.steps"
    limits = machine_limits()
    check = [] if opts.force else spectra_costs(problem, way_out=CHECK_WAY_OUT)
    budget.refuse_unless_fits(check + simulate_costs(problem, bound=False, beta_max_steps=None,
                                                     figure=False, steps_field=steps_field),
                              limits, source=opts.scenario)
    forced = refuse_or_force(problem, force=opts.force, action="simulate",
                             source=opts.scenario, limits=limits,
                             overridden={"observer.h": opts.h is not None,
                                         "observer.mu": opts.mu is not None})
    budget.refuse_unless_fits(simulate_costs(problem, bound=opts.bound,
                                             beta_max_steps=opts.beta_steps,
                                             figure=opts.plot is not None or opts.out is not None,
                                             steps_field=steps_field), limits,
                              source=opts.scenario)
    sim = run_simulation(problem, beta_max_steps=opts.beta_steps, bound=opts.bound)
    summary = run_summary(sim)
    out = summary.to_json()
    out.update(forced_keys(forced))
    plot = opts.plot
    written: list[Path] = []
    if opts.out is not None:
        written = write_simulation(opts.out, sim, out, sc)
        out["out"] = str(opts.out)
        plot = plot or opts.out / "simulation.png"
    res = sim.result
    if plot is not None and res.error is not None:
        from etswarm.scenarios.plots.summary import simulation_figure

        curve = sim.bound.s(np.arange(res.steps + 1)) \
            if sim.bound is not None and sim.bound.applicable else None
        t = np.arange(res.steps + 1) * res.h
        written.append(simulation_figure(t, res.error, list(res.event_steps), curve, res.h,
                                         plot, title=problem.name))
        out["plot"] = str(written[-1])
    if written:
        out["files"] = [str(p) for p in written]
    if opts.json:
        print(dumps(out))
    else:
        stdout_console().print(render_simulation(summary, forced))
        for p in written:                 # every file written, one path a line
            print(f"wrote {p}")
    return 0


def _followers_table(summary: RunSummary) -> tuple[Table, str | None]:
    t = Table(title="Per follower (inter-event steps vs Theorem 3; events after t0)")
    for col in ("follower", "events", "min", "mean", "max", "violations", "min margin"):
        t.add_column(col, justify="right")
    shown, more = rows_shown(summary.per_follower, "followers")
    for r in shown:
        chk = r.check
        t.add_row(str(r.follower), str(r.events), fmt_number(r.min_step),
                  fmt_number(r.mean_step), fmt_number(r.max_step),
                  fmt_number(chk.violations if chk else None),
                  fmt_number(chk.min_margin if chk else None))
    return t, more


def _theorem3_line(t3: Theorem3Check) -> Text:
    """gamma, beta and s*(h) at one precision (10 digits), or why there is no bound."""
    if t3.gamma is None:
        return Text(t3.bound_reason, style="dim")
    cert = "" if t3.beta_certified else " (scan capped: a lower bound, see --beta-steps)"
    vac = f" — {VACUOUS}" if t3.bound_vacuous else ""
    s_star = s_star_text(t3.s_star, applicable=t3.bound_applicable, x=t3.x, digits=10)
    return Text(f"gamma = {fmt_number(t3.gamma, 10)}, beta = {fmt_number(t3.beta, 10)}{cert}, "
                f"s*(h) = {s_star}; bound violations: {t3.bound_violations} of "
                f"{t3.bound_checked} intervals{vac}")


def render_simulation(summary: RunSummary, forced: list[str] | None = None) -> RenderableType:
    """The report of ``etswarm simulate`` as rich renderables."""
    head = Text.from_markup(
        f"[bold]{summary.scenario}[/]: {summary.steps} steps of h = {summary.h:g} "
        f"(mu = {summary.mu:g}) in {summary.wall_time_s * 1e3:.1f} ms")
    t, more = _followers_table(summary)
    c = summary.counts
    saving = 100 * c.broadcast_saving if c.broadcast_saving is not None else None
    lines: list[RenderableType] = [head, t] + ([Text(more, style="dim")] if more else []) + [Text(
        f"broadcasts after t0: {c.total_events} event-triggered vs {c.periodic_broadcasts} "
        f"periodic ({fmt_number(saving, 4)} % saved; plus {summary.followers} at t0)")]
    lines.append(_theorem3_line(summary.theorem3))
    lines.append(Text("final estimation error max_i ||eta_i - v|| = "
                      + fmt_number(summary.final_error, 4, none="not finite")))
    if forced:
        lines.append(Text("forced (--force): " + "; ".join(forced), style="bold red"))
    return Group(*lines)
