"""``etswarm report RUN_DIR [RUN_B] [--json]``: a finished run's report, or two side by side.

One run directory: the tables ``etswarm run`` printed at the end (``--json``: the same object
as ``etswarm run --json``), from ``report.json`` — or rebuilt from the agents' traces when there
is none. Two: the runs' main measures side by side (events, bound margins, deadline misses,
latency, error) with their difference.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console, Group, RenderableType
from rich.table import Table

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.collect import assemble_traces
from etswarm.agents.runner.runner import SwarmRun
from etswarm.protocol import budget
from etswarm.protocol.errors import SpecError
from etswarm.protocol.wire.messages import StartMessage
from etswarm.scenarios.report.build import build_report
from etswarm.scenarios.report.model import SwarmReport
from etswarm.scenarios.report.render import render_report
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
    """A :class:`~etswarm.agents.runner.runner.SwarmRun` rebuilt from a run directory's files (after
    a runner that was killed: the agents' own traces, and the plan; ``partial`` says which
    agents did not complete)."""
    d = RunDirectory(path)
    problem = d.load_problem()
    found = d.load_traces()
    damaged = sorted(f"agents/{p.name}" for p in d.agents.glob("agent-*.npz")
                     if (m := re.fullmatch(r"agent-(\d+)\.npz", p.name)) is not None
                     and int(m.group(1)) not in found)
    if damaged:
        raise SpecError(f"{damaged[0]} is not a readable trace (damaged); remove it to rebuild "
                        "the report without that agent's record", source=str(path))
    if not found and not list(d.agents.glob("agent-*.npz.journal")):
        raise SpecError("no readable agent trace in agents/ (the run never started, or its "
                        "traces are damaged): nothing to report; give another run directory",
                        source=str(path))
    if not found:       # journals only (every process killed from outside)
        found = {i: t for i, t in assemble_traces(
            problem, problem.steps, {}, {i: d.trace(i) for i in range(problem.N + 1)}, [],
            {})[0].items() if t["meta"].get("rebuilt_from") == "journal"}
    meta = next(t["meta"] for _, t in sorted(found.items()))
    steps = int(meta["steps"])
    start = StartMessage(int(meta["epoch_ns"]), steps, float(meta["period_ns"]),
                         float(meta["window"]), int(meta["digest"], 16))
    traces, sources = assemble_traces(problem, steps, {},
                                      {i: d.trace(i) for i in range(problem.N + 1)}, [], meta)
    unfinished = sorted(i for i, t in traces.items() if not t["meta"].get("completed"))
    partial = (f"rebuilt from the traces; agents {', '.join(map(str, unfinished))} did not "
               "complete" if unfinished else None)
    return SwarmRun(d.path, str(meta["run_id"]), problem.with_steps(steps), start,
                    float(meta["time_scale"]), traces, [], {}, telemetry=d.load_telemetry(),
                    trace_sources=sources, partial=partial)


def load_report(path: Path) -> SwarmReport:
    """``report.json`` of a run directory, or the report rebuilt from its traces."""
    if not path.is_dir():
        raise SpecError("no such run directory; give the directory 'etswarm run' wrote",
                        source=str(path))
    f = path / "report.json"
    rebuild = "remove it and run 'etswarm report' again to rebuild it from the traces"
    if f.is_file():
        try:
            out = json.loads(f.read_text())
        except (OSError, ValueError) as exc:
            raise SpecError(f"report.json is unreadable ({exc}); {rebuild}",
                            source=str(path)) from None
        if not isinstance(out, dict) or not out.keys() >= REPORT_KEYS:
            missing = sorted(REPORT_KEYS - out.keys()) if isinstance(out, dict) else ["all"]
            raise SpecError(f"report.json is not a report of a run (it lacks {', '.join(missing)})"
                            f"; {rebuild}", source=str(path))
        try:
            return SwarmReport.from_json(out, source=str(path))
        except SpecError as exc:
            raise SpecError(f"{exc.message}; {rebuild}", source=str(path)) from None
    if not (path / "plan.npz").is_file():
        raise SpecError("not a run directory (no report.json, no plan.npz); give the directory "
                        "'etswarm run' wrote", source=str(path))
    try:
        run = swarm_run_from_dir(path)
    except SpecError:
        raise
    except (OSError, ValueError, KeyError, TypeError, zipfile.BadZipFile) as exc:
        raise SpecError(f"cannot read the run's plan or traces ({exc}); the run directory is "
                        "damaged: give another one", source=str(path)) from None
    budget.refuse_unless_fits(simulate_costs(run.problem, bound=True, beta_max_steps=None,
                                             figure=False), machine_limits(),
                              source=str(path))
    report = build_report(run)[0]
    RunDirectory(path).write("report.json", dumps(report.to_json(), indent=2) + "\n")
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
    reports = [load_report(p) for p in opts.runs]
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
        (Console() if sys.stdout.isatty() else Console(width=110)).print(renderable)
    return 0
