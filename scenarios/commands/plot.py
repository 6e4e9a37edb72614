"""``etswarm plot FIGURE SOURCE... [--out PREFIX] [--json]``: figures as PNG, SVG and CSV.

One subcommand per figure; each writes ``PREFIX.png`` (300 dpi), ``PREFIX.svg`` and
``PREFIX.csv`` (the plotted data) and prints their paths (``--json``: one JSON object).
``PREFIX`` is ``--out`` (a name ending in ``.png``, ``.svg`` or ``.csv`` is taken as one of
the three files': ``--out s4.png`` writes ``s4.png``, ``s4.svg``, ``s4.csv``), by default
``figures/<scenario>-<figure>`` for a scenario's figure and ``RUN_DIR/<figure>`` for a run
directory's (:func:`default_prefix`):

* ``map SCENARIO [--h0 H0] [--h1 H1]`` — the (h, mu) feasibility map (paper Figs. 3, 6);
* ``rho SCENARIO [--h H] [--mu MU]`` — rho(F(mu)) and the parabolas |z_{i,q}(mu)|;
* ``errors SCENARIO... [--steps K]`` — estimation errors (Figs. 4, 7, 9);
* ``steps SCENARIO... [--steps K]`` — inter-event steps against Theorem 3 (Fig. 10);
* ``broadcasts RUN_DIR`` and ``latency RUN_DIR`` — from a swarm run directory.
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.scenarios.commands.argtypes import output_file, positive_float, positive_int
from etswarm.scenarios.library import open_problem
from etswarm.scenarios.results.costs import (
    NO_WAY_OUT,
    bound_costs,
    simulate_costs,
    spectra_costs,
    sweep_costs,
)
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.limits import machine_limits

if TYPE_CHECKING:  # matplotlib is imported only when a figure is made, not for --help
    from matplotlib.figure import Figure

    from etswarm.scenarios.plots.style import FigureFiles, Table
    from etswarm.scenarios.plots.theory import MuScale

    Made = tuple[str, Callable[[], Figure], Table, list[str]]

__all__ = ["add_parser", "PlotOptions", "FIGURES", "make_figure", "PlotOutput"]

#: figure -> (what it takes, help)
FIGURES: dict[str, tuple[str, str]] = {
    "map": ("scenario", "the (h, mu) feasibility map: rho < 1, pathological h, mu_lo, mu_hi, "
                        "mu* (paper Figs. 3, 6)"),
    "rho": ("scenario", "rho(F(mu)) against mu at one h with the parabolas |z_{i,q}(mu)|, the "
                        "feasible interval, mu* and Property 1's bound"),
    "errors": ("scenarios", "estimation errors ||eta_i - v|| over time, one panel per scenario "
                            "(paper Figs. 4, 7, 9)"),
    "steps": ("scenarios", "inter-event steps against Theorem 3's s(k,h) and s*(h), one panel "
                           "per scenario (paper Fig. 10)"),
    "broadcasts": ("run", "cumulative broadcasts of a swarm run against periodic broadcasting"),
    "latency": ("run", "delivery latency, deadline misses and tick lateness of a swarm run"),
}
WIDTHS = {"single": 3.5, "double": 7.2}   # in: figstyle.SINGLE, figstyle.DOUBLE


@dataclass(frozen=True)
class PlotOptions:
    figure: str
    sources: tuple[str, ...]
    out: Path | None = None
    json: bool = False
    width: str | None = None           # single | double (default: by figure)
    h0: float | None = None
    h1: float | None = None
    h: float | None = None
    mu: float | None = None
    mu_scale: MuScale = "auto"
    steps: int | None = None
    beta_steps: int | None = None

    @classmethod
    def from_args(cls, a: argparse.Namespace) -> PlotOptions:
        src = a.source if isinstance(a.source, list) else [a.source]
        return cls(a.figure, tuple(src), Path(a.out) if a.out else None, a.json, a.width,
                   getattr(a, "h0", None), getattr(a, "h1", None), getattr(a, "h", None),
                   getattr(a, "mu", None), getattr(a, "mu_scale", "auto"),
                   getattr(a, "steps", None), getattr(a, "beta_steps", None))


@dataclass(frozen=True)
class PlotOutput:
    figure: str
    files: FigureFiles
    notes: list[str]

    def as_dict(self) -> dict[str, Any]:
        return {"figure": self.figure, "files": self.files.as_dict(), "notes": self.notes}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plot", help="figures (PNG, SVG and a CSV of the plotted data)",
                       description="Write a figure as PREFIX.png, PREFIX.svg and PREFIX.csv "
                                   "(exactly the plotted data) and print the three paths. "
                                   "PREFIX is --out, or by default figures/<scenario>-<figure> "
                                   "(a folder made in the current directory) for a scenario's "
                                   "figure and RUN_DIR/<figure> for a run's.",
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       allow_abbrev=False)
    figs = p.add_subparsers(dest="figure", required=True, metavar="FIGURE")
    usages: list[str] = []
    for name, (takes, text) in FIGURES.items():
        f = figs.add_parser(name, help=text, description=text, allow_abbrev=False)
        if takes == "scenario":
            f.add_argument("source", metavar="SCENARIO", help="a scenario TOML file or a "
                                                              "library name")
        elif takes == "scenarios":
            f.add_argument("source", metavar="SCENARIO", nargs="+",
                           help="scenario TOML files or library names, one panel each")
        else:
            f.add_argument("source", metavar="RUN_DIR", help="a run directory of 'etswarm run'")
        f.add_argument("--out", metavar="PREFIX", type=output_file,
                       help="write PREFIX.png, .svg, .csv (PREFIX may end in one of them: "
                            "--out s4.png is s4.png, s4.svg, s4.csv; default "
                            + (f"RUN_DIR/{name}" if takes == "run"
                               else f"figures/<scenario>-{name}") + ")")
        f.add_argument("--json", action="store_true", help="print one JSON object")
        f.add_argument("--width", choices=tuple(WIDTHS), default=None,
                       help="single (3.5 in) or double column (7.2 in)")
        if name == "map":
            f.add_argument("--h0", type=positive_float, help="smallest h (default 0.05 h)")
            f.add_argument("--h1", type=positive_float, help="largest h (default 2 h)")
        if name == "rho":
            f.add_argument("--h", type=positive_float, help="sampling period (default: the "
                                                           "scenario's)")
            f.add_argument("--mu", type=positive_float, help="gain to mark (default: the "
                                                            "scenario's)")
        if name in ("map", "rho"):
            f.add_argument("--mu-scale", choices=("auto", "log", "linear"), default="auto",
                           help="mu axis (auto: log when the gains span more than a decade)")
        if name in ("errors", "steps"):
            f.add_argument("--steps", type=positive_int, help="horizon in steps (default: "
                                                              "each scenario's)")
        if name == "steps":
            f.add_argument("--beta-steps", type=positive_int, metavar="K",
                           help="powers of F the scan for Theorem 3's beta may take")
        f.set_defaults(func=run)
        usage = " ".join(f.format_usage().split()).removeprefix("usage: ")
        usages.append(textwrap.fill(usage.replace(" [-h]", ""), 78, initial_indent="  ",
                                    subsequent_indent="      ", break_on_hyphens=False))
    p.epilog = "each figure's options (etswarm plot FIGURE --help says more):\n" + \
        "\n".join(usages)


def _map(o: PlotOptions, width: float) -> Made:
    from etswarm.scenarios.plots.theory import draw_map, map_data

    _, p = open_problem(o.sources[0])
    h0 = o.h0 if o.h0 is not None else 0.05 * p.h
    h1 = o.h1 if o.h1 is not None else max(2 * p.h, 2 * h0)
    if not h0 < h1:
        raise SpecError(f"need H0 < H1, got {h0:g} and {h1:g}; give --h0 below --h1",
                        field="--h0" if o.h0 is not None else "--h1")
    from etswarm.scenarios.commands.analyze import check_sweep_range

    check_sweep_range(p, h0, h1)
    budget.refuse_unless_fits(spectra_costs(p, way_out=NO_WAY_OUT), machine_limits(),
                              source=o.sources[0])
    budget.refuse_unless_fits(sweep_costs(p, h0, h1, 600, scaling=False)
                              + [budget.figure(600 * 400)], machine_limits(),
                              source=o.sources[0])
    d = map_data(p.spectra, h0, h1, name=p.name, mark=(p.h, p.mu), mu_scale=o.mu_scale)
    return p.name, lambda: draw_map(d, width=width), d.table(), []


def _rho(o: PlotOptions, width: float) -> Made:
    from etswarm.scenarios.plots.theory import draw_rho, rho_data

    _, p = open_problem(o.sources[0], h=o.h, mu=o.mu)
    budget.refuse_unless_fits(spectra_costs(p, way_out=NO_WAY_OUT), machine_limits(),
                              source=o.sources[0])
    d = rho_data(p.spectra, p.h, name=p.name, mu=p.mu, mu_scale=o.mu_scale)
    notes = [] if d.interval else [f"h = {p.h:g} is pathological: no mu > 0 (Theorem 1)"]
    return p.name, lambda: draw_rho(d, width=width), d.table(), notes


def _problems(o: PlotOptions, *, bound: bool) -> list[Problem]:
    """The panels' problems, each refused (one line, naming it) if it will not fit."""
    out = []
    steps_field = "--steps" if o.steps is not None else "run.steps"
    for s in o.sources:
        p = open_problem(s, steps=o.steps)[1]
        costs = spectra_costs(p, way_out=NO_WAY_OUT)
        costs += simulate_costs(p, bound=False, beta_max_steps=None, figure=True,
                                steps_field=steps_field)
        if bound:
            costs += bound_costs(p, o.beta_steps, way_out="this figure needs Theorem 3's "
                                 "bound: draw 'plot errors' instead, which needs none")
        budget.refuse_unless_fits(costs, machine_limits(), source=s)
        out.append(p)
    return out


def _errors(o: PlotOptions, width: float) -> Made:
    from etswarm.scenarios.plots.sim import draw_errors, error_panel, errors_table

    panels = [error_panel(p) for p in _problems(o, bound=False)]
    notes = [f"{q.name}: {q.note}".replace("\n", " ") for q in panels if q.note]
    name = "+".join(q.name for q in panels)
    return name, lambda: draw_errors(panels, width=width), errors_table(panels), notes


def _steps(o: PlotOptions, width: float) -> Made:
    from etswarm.scenarios.plots.sim import draw_steps, every_step, steps_panel, steps_table

    panels = [steps_panel(p, beta_max_steps=o.beta_steps) for p in _problems(o, bound=True)]
    notes = [f"{q.name}: {q.note}".replace("\n", " ") for q in panels if q.note]
    notes += [f"{q.name}: every step is an event (every s^i_l is 1), drawn as words, not "
              "points" for q in panels if every_step(q)]
    notes += [f"{q.name}: {q.reason}" for q in panels if q.curve is None]
    name = "+".join(q.name for q in panels)
    return name, lambda: draw_steps(panels, width=width), steps_table(panels), notes


def _broadcasts(o: PlotOptions, width: float) -> Made:
    from etswarm.scenarios.plots.swarm import broadcast_data, draw_broadcasts, open_run

    d = broadcast_data(open_run(o.sources[0]))
    return Path(o.sources[0]).name, lambda: draw_broadcasts(d, width=width), d.table(), []


def _latency(o: PlotOptions, width: float) -> Made:
    from etswarm.scenarios.plots.swarm import draw_latency, latency_data, open_run

    d = latency_data(open_run(o.sources[0]))
    return Path(o.sources[0]).name, lambda: draw_latency(d, width=width), d.table(), []


_MAKERS: dict[str, Callable[[PlotOptions, float], Made]] = {
    "map": _map, "rho": _rho, "errors": _errors, "steps": _steps,
    "broadcasts": _broadcasts, "latency": _latency,
}


def _default_width(o: PlotOptions) -> float:
    if o.width is not None:
        return WIDTHS[o.width]
    if o.figure == "latency" or (o.figure in ("errors", "steps") and len(o.sources) > 1):
        return WIDTHS["double"]
    return WIDTHS["single"]


def make_figure(o: PlotOptions) -> PlotOutput:
    """Compute the figure's data, draw it and write its three files."""
    from etswarm.scenarios.plots.style import write_figure

    prefix = o.out
    if prefix is None:                          # checked before the work, like --out
        if FIGURES[o.figure][0] != "run":
            _writable(FIGURES_DIR / o.figure, f"{FIGURES_DIR}/")   # the name comes later
        elif Path(o.sources[0]).is_dir():       # what is not, open_run explains
            prefix = default_prefix(o, "")
    name, draw, table, notes = _MAKERS[o.figure](o, _default_width(o))
    if prefix is None:
        prefix = default_prefix(o, name)
    return PlotOutput(o.figure, write_figure(prefix, draw, table), notes)


#: where ``etswarm plot`` writes a scenario's figure without --out
FIGURES_DIR = Path("figures")


def default_prefix(o: PlotOptions, name: str) -> Path:
    """Without ``--out``: ``RUN_DIR/<figure>`` for a run's figure, ``figures/<name>-<figure>``
    for a scenario's (never files loose in the current directory), checked writable."""
    if FIGURES[o.figure][0] == "run":
        prefix = Path(o.sources[0]) / o.figure
    else:
        prefix = FIGURES_DIR / f"{name}-{o.figure}"
    _writable(prefix, room=4)
    return prefix


def _writable(path: Path, text: str | None = None, room: int = 0) -> None:
    from etswarm.scenarios.commands.argtypes import check_writable

    try:
        check_writable(path, text or str(path), room=room)
    except ValueError as exc:
        raise SpecError(f"{exc} (the default place; or give --out PREFIX)",
                        field="--out") from None


def run(args: argparse.Namespace) -> int:
    out = make_figure(PlotOptions.from_args(args))
    if args.json:
        print(dumps(out.as_dict()))
        return 0
    for n in out.notes:
        print(f"note: {n}", file=sys.stderr)
    for path in (out.files.png, out.files.svg, out.files.csv):
        print(path)
    return 0
