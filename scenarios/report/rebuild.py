"""A run directory read back: its plan, its checked traces, its telemetry, its ``report.json``
— each file named, with its real cause, when it cannot be used.

:func:`open_plan` reads ``plan.npz`` within its own size (:meth:`Problem.load`: a plan that is
not an archive, a truncated one, a decompression bomb, a link to a device or to a text file are
refused by name, never handed to numpy's pickle reader). :func:`rebuild_run` turns the
directory into the :class:`~etswarm.agents.runner.runner.SwarmRun` the report is built from:
every agent trace checked against the plan and the run
(:mod:`etswarm.agents.records.validate`), a follower whose records are all refused (or that
has none) *left out* — the report then says so and checks only the others — and one line for
each record refused (:attr:`Rebuilt.notes`). :func:`read_report_json` reads a saved report
within bounds (size, nesting). Used by ``etswarm report``, ``etswarm watch RUN_DIR`` and
``etswarm plot broadcasts|latency``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.records.validate import TraceSet
from etswarm.agents.runner.collect import assemble_traces
from etswarm.agents.runner.runner import SwarmRun
from etswarm.protocol.archive import ArchiveError, describe_os_error, read_regular
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.messages import StartMessage

__all__ = ["Rebuilt", "open_plan", "read_traces", "read_telemetry", "rebuild_run",
           "plan_mismatch", "usable_records",
           "read_report_json",
           "REPORT_MAX_BYTES", "TELEMETRY_RATE_HZ"]

#: the largest ``report.json`` read (a report of 1000 followers is a few MB)
REPORT_MAX_BYTES = 64 << 20
#: agents send telemetry 4 times a second; a reader allows this many rows per agent-second
TELEMETRY_RATE_HZ = 8


@dataclass
class Rebuilt:
    """A run rebuilt from its directory, and what the rebuild could not use (one line each,
    naming the file and the cause)."""

    run: SwarmRun
    notes: list[str] = field(default_factory=list)


def open_plan(path: Path) -> Problem:
    """``RUN/plan.npz``, or :class:`SpecError` naming it and the cause (``source`` = the run
    directory as given)."""
    plan = path / "plan.npz"
    if not (plan.exists() or plan.is_symlink()):
        raise SpecError("not a run directory (no plan.npz); give the directory 'etswarm run' "
                        "wrote", source=str(path))
    try:
        return Problem.load(plan)
    except OSError as exc:
        raise SpecError(f"plan.npz cannot be read: {describe_os_error(exc)}; give a run "
                        "directory you can read", source=str(path)) from None
    except SpecError as exc:
        raise SpecError(f"plan.npz: {exc.message}; the run directory is damaged: give another "
                        "one", source=str(path)) from None


def read_traces(path: Path, problem: Problem) -> TraceSet:
    """Every agent's record in ``RUN/agents``, checked (:meth:`RunDirectory.read_traces`)."""
    d = RunDirectory(path)
    if not d.agents.is_dir():
        raise SpecError("no agents/ directory (no agent trace): the run never started, nothing "
                        "to report; give another run directory", source=str(path))
    return d.read_traces(problem)


def plan_mismatch(ts: TraceSet, problem: Problem, path: Path) -> SpecError | None:
    """When every agent's records are refused as of another plan (``meta.digest``,
    ``meta.steps``), the plan is the odd one out: the error that names ``plan.npz``."""
    lines = [ts.rejected.get(i) for i in range(problem.N + 1)]
    if ts.traces or not all(lines) or not all(
            ("meta.digest:" in x or "meta.steps:" in x) for ls in lines for x in ls or []):
        return None
    return SpecError(f"plan.npz is not the plan these traces ran: all {problem.N + 1} agents' "
                     f"records disagree with it (e.g. {lines[0][0]}); give the run's own "
                     "plan.npz, or another run directory", source=str(path))


def read_telemetry(d: RunDirectory, problem: Problem, ts: TraceSet, notes: list[str]
                   ) -> list[Any]:
    """``telemetry.csv``, at most the rows such a run can have; a damaged one is left out
    (a line in ``notes``): the report does not need it, a replay shows less."""
    duration = (problem.steps + 20) * (ts.period_ns or 0.0) / 1e9 + 120.0
    rows = int(TELEMETRY_RATE_HZ * (problem.N + 1) * duration) + 1000
    try:
        return d.load_telemetry(max_rows=rows)
    except OSError as exc:
        notes.append(f"telemetry.csv: not read: {describe_os_error(exc)}")
    except ValueError as exc:           # ArchiveError too
        notes.append(f"telemetry.csv: not read: {exc}")
    return []


def usable_records(path: Path, purpose: str) -> tuple[Problem, TraceSet]:
    """The plan and the checked traces of the run directory ``path``, for ``purpose``
    (``"report"`` or ``"replay"``); :class:`SpecError` naming the file when the traces are of
    another plan, or when no trace is usable (the first reason, and how many more)."""
    problem = open_plan(path)
    ts = read_traces(path, problem)
    if (wrong_plan := plan_mismatch(ts, problem, path)) is not None:
        raise wrong_plan
    if ts.traces:
        return problem, ts
    reasons = [line for lines in ts.rejected.values() for line in lines]
    to = " to replay" if purpose == "replay" else ""
    if reasons:
        more = f" (and {len(reasons) - 1} more)" if len(reasons) > 1 and not to else ""
        raise SpecError(f"no usable agent trace{to}: {reasons[0]}{more}; give a run directory "
                        "whose traces are whole", source=str(path))
    if to:
        raise SpecError("the run directory holds no agent trace to replay; give a run that "
                        "started", source=str(path))
    raise SpecError("no agent trace in agents/ (the run never started): nothing to report; "
                    "give another run directory", source=str(path))


def rebuild_run(path: Path) -> Rebuilt:
    """The :class:`SwarmRun` of the run directory ``path`` (module docstring): ``partial``
    says which agents did not complete and which were left out; ``left_out`` and ``rejected``
    name them; :attr:`Rebuilt.notes` has one line per record not used."""
    problem, ts = usable_records(path, "report")
    first = ts.traces[min(ts.traces)]["meta"]
    assert ts.epoch_ns is not None and ts.period_ns is not None and ts.window is not None
    meta = {"run_id": ts.run_id, "steps": problem.steps, "h": problem.h,
            "epoch_ns": int(ts.epoch_ns), "period_ns": ts.period_ns, "window": ts.window,
            "digest": f"{problem.digest:016x}", "time_scale": first["time_scale"],
            "scenario": problem.name}
    got = assemble_traces(problem, {}, ts, [], meta)
    left_out = {i: got.rejected.get(i) or f"agents/agent-{i}.npz: missing"
                for i in range(1, problem.N + 1) if got.sources[i] == "wire"}
    notes = []
    for i in range(problem.N + 1):
        if i in left_out:
            notes.append(f"{left_out[i]}; follower {i} is left out of the report")
        elif i == 0 and got.sources[0] == "wire":
            notes.append((got.rejected.get(0) or "agents/agent-0.npz: missing")
                         + "; the leader's samples are rebuilt from the plan (exact)")
        elif i in got.rejected:
            notes.append(f"{got.rejected[i]}; not used (agent {i}'s other record is)")
    notes += ts.ignored
    unfinished = sorted(i for i, t in got.traces.items()
                        if not t["meta"].get("completed") and i not in left_out)
    parts = ["rebuilt from the traces"]
    if unfinished:
        parts.append(f"agents {', '.join(map(str, unfinished))} did not complete")
    if got.sources[0] == "wire":
        parts.append("the leader's samples rebuilt from the plan (its record: "
                     f"{got.rejected.get(0) or 'missing'})")
    if left_out:
        who = "follower" if len(left_out) == 1 else "followers"
        parts.append(f"{who} {', '.join(map(str, sorted(left_out)))} left out (no usable "
                     "record: " + "; ".join(left_out[i] for i in sorted(left_out)) + ")")
    partial = "; ".join(parts) if len(parts) > 1 else None
    start = StartMessage(int(ts.epoch_ns), problem.steps, float(ts.period_ns),
                         float(ts.window), problem.digest)
    d = RunDirectory(path)
    telemetry = read_telemetry(d, problem, ts, notes)
    run = SwarmRun(d.path, str(ts.run_id), problem, start, float(first["time_scale"]),
                   got.traces, [], {}, telemetry=telemetry, trace_sources=got.sources,
                   partial=partial, rejected=got.rejected, left_out=left_out)
    return Rebuilt(run, notes)


def read_report_json(path: Path) -> Any:
    """``RUN/report.json`` parsed (a regular file of at most :data:`REPORT_MAX_BYTES`, UTF-8,
    JSON nested within reason), or :class:`SpecError` naming the cause."""
    rebuild = "remove it and run 'etswarm report' again to rebuild it from the traces"
    try:
        text = read_regular(path / "report.json", REPORT_MAX_BYTES).decode()
        return json.loads(text)
    except OSError as exc:
        raise SpecError(f"report.json cannot be read: {describe_os_error(exc)}; {rebuild}",
                        source=str(path)) from None
    except ArchiveError as exc:
        raise SpecError(f"report.json {exc}; {rebuild}", source=str(path)) from None
    except UnicodeDecodeError:
        raise SpecError(f"report.json is not UTF-8 text; {rebuild}", source=str(path)) from None
    except RecursionError:
        raise SpecError(f"report.json is nested too deep to be a report; {rebuild}",
                        source=str(path)) from None
    except ValueError as exc:
        raise SpecError(f"report.json is unreadable ({exc}); {rebuild}",
                        source=str(path)) from None
