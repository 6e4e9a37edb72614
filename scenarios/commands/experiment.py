"""``etswarm experiment SCENARIO --vary FIELD=SPEC ... [--seeds K] --out DIR``: a grid of points.

Every point x seed is simulated exactly and checked against Theorems 1 and 3; the rows are
written to ``DIR`` as they finish (``docs/experiments.md``), a progress bar shows on a terminal
(not with ``--json``), Ctrl-C keeps every finished row (exit 130) and ``--resume DIR`` computes
only what is missing. Exit codes: 0 done, 1 done with a bound violation (a finding), 2 bad
input, 130 interrupted.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from etswarm.agents.argchecks import argtype
from etswarm.protocol.errors import SpecError
from etswarm.scenarios.commands import argtypes as at
from etswarm.scenarios.experiments.engines import ENGINES
from etswarm.scenarios.experiments.files import merge_vary, open_experiment
from etswarm.scenarios.experiments.grid import parse_vary
from etswarm.scenarios.experiments.point import DEFAULT_TOLERANCE
from etswarm.scenarios.experiments.runner import (
    ExperimentOptions,
    Progress,
    read_manifest,
    run_experiment,
    scenario_of_manifest,
)
from etswarm.scenarios.experiments.table import ExperimentTable
from etswarm.scenarios.results.jsonout import dumps

__all__ = ["add_parser", "run", "EXIT_CODES"]

EXIT_CODES = {0: "every row computed, no bound violation",
              1: "every row computed, and some interval violates Theorem 3 (a finding: see "
                 "bound_violations in points.csv)",
              2: "bad input (one line names the option or field and the fix)",
              130: "interrupted: every finished row is kept; --resume DIR completes it"}


def _points(text: str) -> tuple[int, ...]:
    try:
        out = tuple(int(t) for t in text.split(","))
    except ValueError:
        raise ValueError(f"expected point numbers such as 0,17,42, got {text!r}") from None
    if any(p < 0 for p in out):
        raise ValueError(f"point numbers are >= 0, got {text!r}")
    return out


def _scheduler(text: str) -> str:
    if not text.startswith(("tcp://", "tls://", "inproc://", "ucx://")) or ":" not in text[6:]:
        raise ValueError(f"expected a Dask scheduler address such as tcp://10.0.0.5:8786, got "
                         f"{text!r}")
    return text


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "experiment", help="a grid of scenarios: triggering rates against Theorems 1 and 3",
        description="Vary scenario fields over a grid (and seeds), simulate every point "
                    "exactly, check it against Theorem 1 and Theorem 3, compare it with "
                    "periodic broadcasting at the same rate, and write the tables, a manifest "
                    "and figures to --out (docs/experiments.md).",
        epilog="exit codes: " + "; ".join(f"{k}: {v}" for k, v in EXIT_CODES.items()),
        allow_abbrev=False)
    p.add_argument("scenario", metavar="SCENARIO", nargs="?",
                   help="a scenario (TOML file or library name) or an experiment file "
                        "(e.g. example-3-alpha-sigma)")
    p.add_argument("--vary", action="append", default=[], metavar="FIELD=SPEC",
                   help="a scenario field and its values: lo:hi:n, log:lo:hi:n, a,b,c, or "
                        "observer.mu=optimal (repeat for more axes)")
    p.add_argument("--seeds", type=at.positive_int, default=None, metavar="K",
                   help="K seeds per point: seed s adds s to run.seed (random initial states), "
                        "graph.seed (generated graphs) and faults.seed (default 1)")
    p.add_argument("--steps", type=at.positive_int, default=None, metavar="K",
                   help="horizon in steps of every point (default: the scenario's)")
    p.add_argument("--out", type=at.output_dir, default=None, metavar="DIR",
                   help="the experiment directory (new, or empty)")
    p.add_argument("--resume", type=at.output_dir, default=None, metavar="DIR",
                   help="complete the interrupted experiment in DIR (computes only the "
                        "missing rows)")
    p.add_argument("--engine", choices=ENGINES, default="local",
                   help="local: a process pool (default); dask: a Dask cluster (--scheduler, "
                        "or a LocalCluster; pip install 'etswarm[cluster]'); serial: this "
                        "process")
    p.add_argument("--workers", type=at.positive_int, default=None, metavar="N",
                   help="worker processes of the local pool or LocalCluster (default: one per "
                        "core)")
    p.add_argument("--scheduler", type=argtype(_scheduler, "scheduler"), default=None,
                   metavar="tcp://HOST:PORT", help="an existing Dask scheduler (--engine dask)")
    at.add_force_option(p)
    p.add_argument("--tolerance", type=at.positive_float, default=DEFAULT_TOLERANCE,
                   metavar="TOL", help="settle_time is the first t after which max_i "
                   f"||eta_i - v|| <= TOL (default {DEFAULT_TOLERANCE:g})")
    p.add_argument("--no-baseline", action="store_true",
                   help="skip the periodic baseline (one more simulation per distinct period)")
    p.add_argument("--swarm", type=at.positive_int, default=0, metavar="K",
                   help="also run K points (spread over the grid) as real swarms, one after "
                        "another, and put them beside the simulator in their rows")
    p.add_argument("--swarm-points", type=argtype(_points, "points"), default=(),
                   metavar="P,Q", help="the points to run as swarms (instead of spreading K)")
    p.add_argument("--swarm-time-scale", type=at.positive_float, default=1.0, metavar="X",
                   help="wall seconds per model second of the swarm runs (default 1)")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    p.add_argument("--json", action="store_true",
                   help="no progress bar; print one JSON object at the end")
    p.set_defaults(func=run)


def _progress_bar(enabled: bool) -> Any:
    """A rich progress bar on stderr (rows, points/s, skipped, ETA), or ``None``."""
    if not enabled:
        return None
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.progress import Progress as Bar

    return Bar(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TextColumn("{task.fields[rate]:.1f} points/s"),
               TextColumn("skipped {task.fields[skipped]}"), TimeElapsedColumn(),
               TextColumn("ETA"), TimeRemainingColumn(),
               console=Console(stderr=True), transient=False)


def _inputs(args: argparse.Namespace) -> tuple[Any, Any, Path, bool]:
    """The base scenario, the grid, the directory and whether it is a resumption."""
    if args.resume is not None:
        if args.out is not None and Path(args.out) != Path(args.resume):
            raise SpecError("give --out or --resume, not both", field="--out")
        manifest = read_manifest(Path(args.resume))
        from etswarm.scenarios.experiments.grid import Grid

        grid = Grid.from_dict(manifest["grid"])
        if args.vary or args.seeds is not None or args.scenario is not None:
            raise SpecError("--resume takes the scenario, --vary and --seeds from the "
                            "directory's manifest; drop them", field="--resume")
        return scenario_of_manifest(manifest), grid, Path(args.resume), True
    if args.scenario is None:
        raise SpecError("missing SCENARIO; give a scenario, an experiment file or --resume DIR",
                        field="SCENARIO")
    if args.out is None:
        raise SpecError("missing --out DIR: the experiment's tables and figures go there",
                        field="--out")
    exp = open_experiment(args.scenario)
    sc = exp.scenario if args.steps is None else exp.scenario.with_overrides(steps=args.steps)
    items = merge_vary(exp.vary, args.vary)
    if not items:
        raise SpecError("nothing varies; give --vary FIELD=SPEC, e.g. --vary "
                        "trigger.alpha=0.05:2:40", field="--vary")
    seeds = args.seeds if args.seeds is not None else (exp.seeds or 1)
    return sc, parse_vary(items, sc, seeds=seeds), Path(args.out), False


def run(args: argparse.Namespace) -> int:
    sc, grid, out, resume = _inputs(args)
    opts = ExperimentOptions(engine=args.engine, workers=args.workers,
                             scheduler=args.scheduler, force=args.force,
                             tolerance=args.tolerance, baseline=not args.no_baseline,
                             swarm=args.swarm, swarm_points=tuple(args.swarm_points),
                             swarm_time_scale=args.swarm_time_scale,
                             figures=not args.no_figures)
    if args.scheduler is not None and args.engine != "dask":
        raise SpecError("goes with --engine dask", field="--scheduler")
    if resume:     # the experiment's own options, whatever this command line says
        m = read_manifest(out)["options"]
        opts = ExperimentOptions(**{**opts.__dict__, "force": m["force"],
                                    "tolerance": m["tolerance"], "baseline": m["baseline"]})
    bar = _progress_bar(not args.json and sys.stderr.isatty())
    task = None

    def show(p: Progress) -> None:
        if bar is not None:
            bar.update(task, completed=p.done, rate=p.rate, skipped=p.skipped)

    try:
        if bar is not None:
            bar.start()
            task = bar.add_task(sc.name, total=grid.rows, completed=0, rate=0.0, skipped=0)
        table = run_experiment(sc, grid, out, opts, resume=resume, progress=show)
    except KeyboardInterrupt:
        if bar is not None:
            bar.stop()
        try:
            kept = len(ExperimentTable.read(out))
        except (SpecError, OSError, ValueError):
            kept = 0
        print(f"etswarm: interrupted: {kept} of {grid.rows} rows are in {out}; "
              f"'etswarm experiment --resume {out}' computes the rest", file=sys.stderr)
        return 130
    finally:
        if bar is not None:
            bar.stop()
    summary = table.manifest.get("summary", {})
    if args.json:
        print(dumps({"out": str(out), "rows": len(table), "summary": summary,
                     "figures": table.manifest.get("figures"),
                     "notes": table.manifest.get("notes", []),
                     "sessions": table.manifest.get("sessions", [])}))
    else:
        _print_summary(table, out)
    return 1 if summary.get("bound_violations") else 0


def _print_summary(table: ExperimentTable, out: Path) -> None:
    from rich.console import Console

    m = table.manifest
    s = m.get("summary", {})
    last = (m.get("sessions") or [{}])[-1]
    con = Console()
    status = ", ".join(f"{v} {k}" for k, v in s.get("status", {}).items())
    con.print(f"[bold]{m['scenario']['name']}[/]: {s.get('rows')} rows ({status}) in {out}")
    rps = last.get("rows_per_s")
    con.print(f"computed {last.get('rows_computed')} rows in {last.get('wall_s', 0):.1f} s"
              + (f" ({rps:.1f} rows/s, engine {last.get('engine')}, "
                 f"{last.get('workers')} workers)" if rps else ""))
    tight = s.get("min_tightness")
    con.print(f"Theorem 3: {s.get('bound_violations')} violations in "
              f"{s.get('bound_checked')} intervals"
              + (f"; smallest s/s(k,h) = {tight:.3g}" if tight is not None else ""))
    for note in m.get("notes", []):
        con.print(f"[yellow]note:[/] {note}")
    figs = m.get("figures") or {}
    if figs:
        con.print("figures: " + ", ".join(sorted(figs)) + f" in {out / 'figures'}")
