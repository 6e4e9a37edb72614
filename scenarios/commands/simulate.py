"""``etswarm simulate SCENARIO [--steps K] [--h H] [--mu MU] [--out DIR] [--plot F] [--json]``.

A pathological h or a gain outside the feasible interval is refused (:mod:`.verdict`) unless
``--force``; the work is estimated first (:mod:`.costs`) and refused with a way out when it will
not fit (fewer ``--steps``, ``--beta-steps``, ``--no-bound``).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console, Group, RenderableType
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
from etswarm.scenarios.report.render import rows_shown
from etswarm.scenarios.results.costs import CHECK_WAY_OUT, simulate_costs, spectra_costs
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.limits import machine_limits
from etswarm.scenarios.results.simulation import SimulationRun, run_simulation, simulation_report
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
                     ) -> None:
    """``result.npz`` (arrays), ``report.json`` and ``scenario.toml`` in ``out``."""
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
    out = simulation_report(sim)
    out.update(forced_keys(forced))
    plot = opts.plot
    if opts.out is not None:
        write_simulation(opts.out, sim, out, sc)
        out["out"] = str(opts.out)
        plot = plot or opts.out / "simulation.png"
    res = sim.result
    if plot is not None and res.error is not None:
        from etswarm.scenarios.plots.summary import simulation_figure

        curve = sim.bound.s(np.arange(res.steps + 1)) \
            if sim.bound is not None and sim.bound.applicable else None
        t = np.arange(res.steps + 1) * res.h
        out["plot"] = str(simulation_figure(t, res.error, list(res.event_steps), curve, res.h,
                                            plot, title=problem.name))
    if opts.json:
        print(dumps(out))
    else:
        Console().print(render_simulation(out))
    return 0


def render_simulation(out: dict[str, Any]) -> RenderableType:
    """The report of ``etswarm simulate`` as rich renderables."""
    head = Text.from_markup(
        f"[bold]{out['scenario']}[/]: {out['steps']} steps of h = {out['h']:g} "
        f"(mu = {out['mu']:g}) in {out['wall_time_s'] * 1e3:.1f} ms")
    t = Table(title="Per follower (inter-event steps vs Theorem 3)")
    for col in ("follower", "events", "min", "mean", "max", "violations", "min margin"):
        t.add_column(col, justify="right")
    shown, more = rows_shown(out["per_follower"], "followers")
    for r in shown:
        mm = r.get("min_margin")
        t.add_row(str(r["follower"]), str(r["events"] - 1), str(r.get("min_step")),
                  f"{r['mean_step']:.2f}" if r.get("mean_step") is not None else "—",
                  str(r.get("max_step")), str(r.get("violations", "—")),
                  f"{mm:.3f}" if isinstance(mm, float) and math.isfinite(mm) else "—")
    saving = 100 * out["broadcast_saving"]
    lines: list[RenderableType] = [head, t] + ([Text(more, style="dim")] if more else []) + [Text(
        f"broadcasts: {out['total_events']} event-triggered vs "
        f"{out['periodic_broadcasts']} periodic ({saving:.2f}% saved)")]
    if out["gamma"] is not None:
        s_star = out["s_star"]
        cert = "" if out["beta_certified"] else " (scan capped: a lower bound, see --beta-steps)"
        lines.append(Text(
            f"gamma = {out['gamma']:.10g}, beta = {out['beta']}{cert}, s*(h) = "
            f"{s_star if s_star is None else f'{s_star:.6g}'}; bound violations: "
            f"{out['bound_violations']} of {out['bound_checked']} intervals"))
    else:
        lines.append(Text(out["bound_reason"], style="dim"))
    fe = out["final_error"]
    lines.append(Text("final estimation error max_i ||eta_i - v|| = "
                      + (f"{fe:.3e}" if fe is not None else "not finite")))
    if out.get("forced"):
        lines.append(Text("forced (--force): " + "; ".join(out["forced_reasons"]),
                          style="bold red"))
    return Group(*lines)
