"""``etswarm simulate SCENARIO [--steps K] [--h H] [--mu MU] [--out DIR] [--plot F] [--json]``."""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from etswarm.protocol.errors import SpecError
from rich.console import Console
from rich.table import Table

from .argtypes import positive_float
from .library import open_scenario
from .simulation import run_simulation, simulation_report

__all__ = ["add_parser", "render_simulation"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="exact in-process simulation, checked against Theorem 3",
                       description="Simulate the observer network exactly at the sampling "
                                   "instants and compare inter-event steps with s(k,h).")
    p.add_argument("scenario", help="a scenario TOML file or a library name")
    p.add_argument("--steps", type=int, help="horizon in steps (default: the scenario's)")
    p.add_argument("--h", type=positive_float, help="sampling period (default: the scenario's)")
    p.add_argument("--mu", type=positive_float, help="observer gain (default: the scenario's)")
    p.add_argument("--beta-budget", type=positive_float, default=20.0, metavar="S",
                   help="seconds the scan for Theorem 3's beta may take (default 20)")
    p.add_argument("--out", metavar="DIR", help="write result.npz, report.json and a figure")
    p.add_argument("--plot", metavar="FILE.png", help="write the error / inter-event figure")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    sc = open_scenario(args.scenario)
    if args.steps is not None and args.steps < 1:
        raise SpecError(f"must be an integer >= 1, got {args.steps}", field="--steps")
    sc = sc.with_overrides(h=args.h, mu=args.mu, steps=args.steps)
    run_ = run_simulation(sc, beta_time_budget=args.beta_budget)
    out = simulation_report(run_)
    res = run_.result
    bound_curve = None
    if run_.bound is not None and run_.bound.applicable:
        bound_curve = run_.bound.s(np.arange(res.steps + 1))
    if args.out:
        d = Path(args.out)
        d.mkdir(parents=True, exist_ok=True)
        arrays: dict[str, Any] = {"eta": res.eta, "v": res.v, "error": res.error}
        for i, ev in enumerate(res.event_steps):
            arrays[f"events_{i + 1}"] = ev
        if bound_curve is not None:
            arrays["s_bound"] = bound_curve
        np.savez_compressed(d / "result.npz", **arrays)
        (d / "report.json").write_text(json.dumps(out, indent=2))
        (d / "scenario.toml").write_text(sc.to_toml())
        out["out"] = str(d)
        if not args.plot:
            args.plot = str(d / "simulation.png")
    if args.plot and res.error is not None:
        from .plots import simulation_figure
        t = np.arange(res.steps + 1) * res.h
        out["plot"] = str(simulation_figure(t, res.error, list(res.event_steps), bound_curve,
                                            res.h, args.plot, title=sc.name))
    if args.json:
        print(json.dumps(out))
    else:
        render_simulation(Console(), out)
    return 0


def render_simulation(console: Console, out: dict[str, Any]) -> None:
    console.print(f"[bold]{out['scenario']}[/]: {out['steps']} steps of h = {out['h']:g} "
                  f"(mu = {out['mu']:g}) in {out['wall_time_s'] * 1e3:.1f} ms")
    t = Table(title="Per follower (inter-event steps vs Theorem 3)")
    for col in ("follower", "events", "min", "mean", "max", "violations", "min margin"):
        t.add_column(col, justify="right")
    for r in out["per_follower"]:
        mm = r.get("min_margin")
        t.add_row(str(r["follower"]), str(r["events"] - 1), str(r.get("min_step")),
                  f"{r['mean_step']:.2f}" if r.get("mean_step") is not None else "—",
                  str(r.get("max_step")), str(r.get("violations", "—")),
                  f"{mm:.3f}" if isinstance(mm, float) and math.isfinite(mm) else "—")
    console.print(t)
    saving = 100 * out["broadcast_saving"]
    console.print(f"broadcasts: {out['total_events']} event-triggered vs "
                  f"{out['periodic_broadcasts']} periodic ({saving:.2f}% saved)")
    if out["gamma"] is not None:
        s_star = out["s_star"]
        cert = "" if out["beta_certified"] else " (scan capped: a lower bound, see --beta-budget)"
        console.print(f"gamma = {out['gamma']:.10g}, beta = {out['beta']}{cert}, s*(h) = "
                      f"{s_star if s_star is None else f'{s_star:.6g}'}; bound violations: "
                      f"{out['bound_violations']} of {out['bound_checked']} intervals")
    else:
        console.print(f"[dim]{out['bound_reason']}[/]")
    console.print(f"final estimation error max_i ||eta_i - v|| = {out['final_error']:.3e}")
