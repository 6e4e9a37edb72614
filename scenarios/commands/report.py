"""``etswarm report RUN_DIR [RUN_B] [--json]``: a finished run's report, or two side by side.

One run directory: the tables ``etswarm run`` printed at the end (``--json``: the same object
as ``etswarm run --json``), from ``report.json`` — or rebuilt from the agents' traces when there
is none. Two: the runs' main measures side by side (what was run: steps, h, mu, time scale,
processes or in process; then events, bound margins, deadline misses, latency, error) with their
difference.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Group, RenderableType
from rich.table import Table

from etswarm.agents.records.atomic import write_failure
from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.runner import SwarmRun
from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.scenarios.report.build import build_report
from etswarm.scenarios.report.model import SwarmReport
from etswarm.scenarios.report.rebuild import read_report_json, rebuild_run
from etswarm.scenarios.report.render import render_report
from etswarm.scenarios.results.console import stdout_console
from etswarm.scenarios.results.costs import simulate_costs
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.limits import machine_limits

__all__ = ["add_parser", "run", "load_report", "swarm_run_from_dir", "compare_reports",
           "render_compare", "COMPARED", "REPORT_KEYS"]

#: the keys a report.json must have to be rendered
REPORT_KEYS = frozenset({"run", "scenario", "steps", "h", "agents", "broadcasts", "latency_us",
                         "tick_jitter_us", "matches_reference", "first_difference", "gamma",
                         "beta", "s_star", "deadline_misses", "final_error", "per_follower",
                         "error"})

#: (label, path into the report) of the measures compared side by side
COMPARED: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("steps", ("steps",)),
    ("h", ("h",)),
    ("mu", ("mu",)),
    ("time scale", ("run", "time_scale")),
    ("ms per step", ("run", "period_ms")),
    ("agents ran as", ("run", "mode")),
    ("followers", ("followers",)),
    ("events after t0", ("total_events",)),
    ("broadcast saving", ("broadcast_saving",)),
    ("bound violations", ("bound_violations",)),
    ("bound checked intervals", ("bound_checked",)),
    ("smallest bound margin", ("bound_min_margin",)),
    ("s*(h)", ("s_star",)),
    ("deadline misses", ("deadline_misses",)),
    ("  of event broadcasts", ("broadcasts", "deadline_misses_events")),
    ("latency p50 (µs)", ("latency_us", "p50")),
    ("latency p99 (µs)", ("latency_us", "p99")),
    ("tick jitter p99 (µs)", ("tick_jitter_us", "p99")),
    ("final error max |eta - v|", ("final_error",)),
    ("matches the simulator", ("matches_reference",)),
    ("verdict", ("verdict",)),
)


@dataclass(frozen=True)
class ReportOptions:
    runs: tuple[Path, ...]
    json: bool


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="a finished run's report, or two runs side by side",
                       description=__doc__.split("\n\n")[0] if __doc__ else None,
                       allow_abbrev=False)
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="one or two run directories")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def swarm_run_from_dir(path: Path) -> SwarmRun:
    """A :class:`~etswarm.agents.runner.runner.SwarmRun` rebuilt from a run directory's files
    (:func:`~etswarm.scenarios.report.rebuild.rebuild_run`: the plan and the checked traces;
    ``partial`` says which agents did not complete and which were left out)."""
    return rebuild_run(path).run


def _cross_check(path: Path, out: dict[str, Any]) -> None:
    """A saved report must be this directory's: its run id, scenario and steps against the
    key file and the plan (when they are readable)."""
    rebuild = "remove it and run 'etswarm report' again to rebuild it from the traces"
    run_id = RunDirectory(path).control_run_id()
    got = out.get("run", {}).get("run_id") if isinstance(out.get("run"), dict) else None
    if run_id is not None and got != run_id:
        raise SpecError(f"report.json is another run's (run id {got!r}; this directory's is "
                        f"{run_id!r}); {rebuild}", source=str(path))
    try:
        plan = Problem.load(path / "plan.npz")
    except (OSError, ValueError):
        return                  # the report is the record; the plan is not needed to show it
    if out.get("scenario") != plan.name or out.get("steps") != plan.steps:
        raise SpecError(f"report.json is of {out.get('scenario')!r}, {out.get('steps')!r} steps; "
                        f"this directory's plan is {plan.name!r}, {plan.steps} steps; {rebuild}",
                        source=str(path))


def load_report(path: Path, notes: list[str] | None = None,
                failures: list[str] | None = None) -> SwarmReport:
    """``report.json`` of a run directory, or the report rebuilt from its traces (and saved).
    ``notes`` gets one line per record the rebuild did not use; ``failures`` one per follower
    it left out and one if the report could not be saved."""
    notes = notes if notes is not None else []
    failures = failures if failures is not None else []
    if not path.is_dir():
        raise SpecError("no such run directory; give the directory 'etswarm run' wrote",
                        source=str(path))
    f = path / "report.json"
    rebuild = "remove it and run 'etswarm report' again to rebuild it from the traces"
    if f.exists() or f.is_symlink():
        out = read_report_json(path)
        if not isinstance(out, dict) or not out.keys() >= REPORT_KEYS:
            missing = sorted(REPORT_KEYS - out.keys()) if isinstance(out, dict) else ["all"]
            raise SpecError(f"report.json is not a report of a run (it lacks {', '.join(missing)})"
                            f"; {rebuild}", source=str(path))
        _cross_check(path, out)
        try:
            report = SwarmReport.from_json(out, source=str(path))
        except SpecError as exc:
            raise SpecError(f"{exc.message}; {rebuild}", source=str(path)) from None
        if report.records.left_out:
            failures.append(f"{path}: followers left out")
        return report
    rebuilt = rebuild_run(path)
    run = rebuilt.run
    notes += [f"{path}/{line}" for line in rebuilt.notes]
    failures += [f"{path}: follower {i} left out" for i in sorted(run.left_out)]
    budget.refuse_unless_fits(simulate_costs(run.problem, bound=True, beta_max_steps=None,
                                             figure=False), machine_limits(),
                              source=str(path))
    report = build_report(run)[0]
    try:
        RunDirectory(path).write("report.json", dumps(report.to_json(), indent=2) + "\n")
    except OSError as exc:
        notes.append(f"{write_failure(path / 'report.json', exc)}: the report is shown, not "
                     "saved")
        failures.append("not saved")
        return report
    print(f"etswarm: no report.json in {path}: rebuilt from the agents' traces and saved"
          + (" (partial)" if report.comparison.partial else ""), file=sys.stderr)
    return report


def _get(report: dict[str, Any], keys: tuple[str, ...]) -> Any:
    x: Any = report
    for k in keys:
        x = x.get(k) if isinstance(x, dict) else None
    return x


def compare_reports(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """The compared measures of two reports: ``{label: [a, b, b - a]}`` (difference ``None``
    where it means nothing)."""
    out: dict[str, Any] = {}
    for label, keys in COMPARED:
        x, y = _get(a, keys), _get(b, keys)
        num = all(isinstance(v, int | float) and not isinstance(v, bool) for v in (x, y))
        out[label] = [x, y, (y - x) if num else None]
    return out


def _cell(x: Any) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "NO"
    if isinstance(x, float):
        return f"{x:.6g}"
    return str(x)


def render_compare(names: tuple[str, str], measures: dict[str, Any]) -> RenderableType:
    t = Table(title="two runs side by side", title_justify="left")
    t.add_column("measure")
    for n in names:
        t.add_column(n, justify="right")
    t.add_column("B − A", justify="right")
    for label, (x, y, d) in measures.items():
        t.add_row(label, _cell(x), _cell(y), _cell(d))
    return Group(t)


def run(args: argparse.Namespace) -> int:
    opts = ReportOptions(tuple(Path(p) for p in args.runs), args.json)
    if len(opts.runs) > 2:
        raise SpecError(f"give one run directory, or two to compare; got {len(opts.runs)}",
                        field="RUN_DIR")
    if any(not str(p) or not a for p, a in zip(opts.runs, args.runs, strict=True)):
        raise SpecError("is empty; give a run directory", field="RUN_DIR")
    notes: list[str] = []
    failures: list[str] = []
    reports = [load_report(p, notes, failures) for p in opts.runs]
    if len(reports) == 1:
        out: dict[str, Any] = reports[0].to_json()
        renderable = render_report(reports[0])
    else:
        names = (str(opts.runs[0]), str(opts.runs[1]))
        out = {"runs": list(names),
               "measures": compare_reports(*(r.to_json() for r in reports))}
        renderable = render_compare(names, out["measures"])
    if opts.json:
        print(dumps(out))
    else:
        stdout_console().print(renderable)
    for line in notes:          # what was left out, or not saved: after the report, one line each
        print(f"etswarm: {line}", file=sys.stderr)
    return 1 if failures else 0
