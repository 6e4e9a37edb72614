"""One experiment from start to end: the spec, the output directory (or its resumption), the
engine, the rows as they finish, the swarm points, the manifest.

:func:`run_experiment` is what ``etswarm experiment`` and :func:`etswarm.experiment` call. Rows
are written as they finish (:class:`.table.TableWriter`); ``KeyboardInterrupt`` ends the engine,
marks the manifest ``interrupted`` and is raised again, every finished row kept.
"""

from __future__ import annotations

import datetime
import json
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from etswarm.protocol.errors import SpecError
from etswarm.protocol.spec.scenario import Scenario, parse_scenario
from etswarm.scenarios.experiments.engines import default_workers, run_engine
from etswarm.scenarios.experiments.grid import Grid
from etswarm.scenarios.experiments.point import DEFAULT_TOLERANCE, ExperimentSpec
from etswarm.scenarios.experiments.table import MANIFEST, ExperimentTable, TableWriter

__all__ = ["ExperimentOptions", "Progress", "run_experiment", "FORMAT", "COUNT_DEFINITION",
           "SEED_MAPPING", "read_manifest", "scenario_of_manifest", "row_scenario"]

FORMAT = "etswarm-experiment-1"
COUNT_DEFINITION = ("events: broadcasts after t0, as etswarm simulate's events/total_events "
                    "(every follower's 0-th event at step 0 is not counted)")
SEED_MAPPING = ("seed s (0..K-1) adds s to run.seed (initial.eta = \"random\"), to graph.seed "
                "of a generated graph and to faults.seed when there are faults; seed 0 is the "
                "point's scenario as written")


@dataclass(frozen=True)
class ExperimentOptions:
    """How to run the grid (none of these change a row, except ``force``, ``tolerance`` and
    ``baseline``, which are part of the experiment and fixed on resume)."""

    engine: str = "local"
    workers: int | None = None
    scheduler: str | None = None
    force: bool = False
    tolerance: float = DEFAULT_TOLERANCE
    baseline: bool = True
    swarm: int = 0
    swarm_points: tuple[int, ...] = ()
    swarm_time_scale: float = 1.0
    figures: bool = True


@dataclass
class Progress:
    """What a progress display shows, updated after each chunk."""

    total: int
    done: int = 0
    skipped: int = 0
    computed: int = 0
    started: float = field(default_factory=time.perf_counter)
    phase: str = "points"

    @property
    def rate(self) -> float:
        """Rows computed per second in this session."""
        dt = time.perf_counter() - self.started
        return self.computed / dt if dt > 0 else 0.0


def _now() -> str:
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")


def read_manifest(directory: Path) -> dict[str, Any]:
    path = directory / MANIFEST
    if not path.is_file():
        raise SpecError(f"has no {MANIFEST}: not an experiment directory; give the --out of an "
                        "earlier etswarm experiment", field="--resume")
    try:
        m = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise SpecError(f"{MANIFEST} is not valid JSON ({exc}); the directory is damaged",
                        field="--resume") from None
    if m.get("format") != FORMAT:
        raise SpecError(f"{MANIFEST} is of format {m.get('format')!r}, not {FORMAT}",
                        field="--resume")
    return m


def _notes(scenario: Scenario, grid: Grid) -> list[str]:
    notes = []
    random = (scenario.initial.eta == "random" or scenario.graph.generate is not None
              or scenario.faults is not None
              or any(a.field in ("initial.eta", "graph.generate", "faults.drop", "faults.delay")
                     for a in grid.axes))
    if grid.seeds > 1 and not random:
        notes.append(f"the scenario draws nothing at random (initial.eta is not \"random\", the "
                     f"graph is not generated, no faults): its {grid.seeds} seeds give equal "
                     "rows; add --vary initial.eta=random to vary the initial states")
    return notes


def _manifest(scenario: Scenario, spec: ExperimentSpec, opts: ExperimentOptions,
              workers: int) -> dict[str, Any]:
    from etswarm.scenarios.version import installed_version

    return {
        "format": FORMAT, "etswarm_version": installed_version(),
        "scenario": {"name": scenario.name, "source": scenario.source,
                     "toml": scenario.to_toml()},
        "grid": spec.grid.to_dict(), "seeds": spec.grid.seeds, "seed_mapping": SEED_MAPPING,
        "options": {"force": spec.force, "tolerance": spec.tolerance,
                    "baseline": spec.baseline},
        "count_definition": COUNT_DEFINITION,
        "engine": {"name": opts.engine, "workers": workers, "scheduler": opts.scheduler},
        "status": "running", "started": _now(), "sessions": [],
        "notes": _notes(scenario, spec.grid),
    }


def _summary(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    status = Counter(str(r.get("status")) for r in rows)
    ok = [r for r in rows if r.get("status") in ("ok",)]
    return {"rows": len(rows), "status": dict(sorted(status.items())),
            "bound_violations": int(sum(int(r.get("bound_violations") or 0) for r in ok)),
            "bound_checked": int(sum(int(r.get("bound_checked") or 0) for r in ok)),
            "min_tightness": min((r["tightness"] for r in ok if r.get("tightness") is not None),
                                 default=None)}


def run_experiment(scenario: Scenario, grid: Grid, out: Path, opts: ExperimentOptions, *,
                   resume: bool = False,
                   progress: Callable[[Progress], None] | None = None) -> ExperimentTable:
    """Run (or, ``resume``, complete) the experiment into ``out`` and return its table."""
    spec = ExperimentSpec(scenario.model_dump(by_alias=True, exclude_none=True),
                          scenario.name, grid, force=opts.force, tolerance=opts.tolerance,
                          baseline=opts.baseline)
    workers = 1 if opts.engine == "serial" else (opts.workers or default_workers())
    if resume:
        manifest = read_manifest(out)
        mine = _manifest(scenario, spec, opts, workers)
        for key in ("grid", "options"):
            if manifest.get(key) != json.loads(json.dumps(mine[key])):
                raise SpecError(f"the experiment in this directory has another {key}; resume "
                                "it without changing the scenario, --vary, --seeds, --force, "
                                "--tolerance or --no-baseline", field="--resume")
        if manifest["scenario"]["toml"] != mine["scenario"]["toml"]:
            raise SpecError("the experiment in this directory has another scenario; resume it "
                            "with the same one", field="--resume")
        manifest.update(engine=mine["engine"], status="running")
    else:
        manifest = _manifest(scenario, spec, opts, workers)
    writer = TableWriter(out, grid, manifest, resume=resume)
    (out / "scenario.toml").write_text(scenario.to_toml())
    pending = [j for j in grid.jobs() if j not in writer.done]
    prog = Progress(total=grid.rows, done=len(writer.done),
                    skipped=sum(1 for r in writer.done.values() if r.get("status") != "ok"))
    session: dict[str, Any] = {"started": _now(), "engine": opts.engine, "workers": workers,
                               "scheduler": opts.scheduler, "rows_before": len(writer.done),
                               "rows_to_compute": len(pending)}
    manifest["sessions"].append(session)
    writer.write_manifest()
    t0 = time.perf_counter()
    status = "interrupted"
    try:
        for chunk in run_engine(opts.engine, spec, pending, workers=workers,
                                scheduler=opts.scheduler):
            for row, followers in chunk:
                writer.add(row, followers)
                prog.done += 1
                prog.computed += 1
                prog.skipped += row.get("status") != "ok"
            if progress is not None:
                progress(prog)
        status = "simulated"
    finally:
        wall = time.perf_counter() - t0
        session.update(finished=_now(), wall_s=wall, rows_computed=prog.computed,
                       rows_per_s=prog.computed / wall if wall > 0 else None)
        manifest.update(status=status, summary=_summary(list(writer.done.values())))
        writer.write_manifest()
    swarm: dict[tuple[int, int], dict[str, Any]] = {}
    if opts.swarm or opts.swarm_points:
        from etswarm.scenarios.experiments.swarm import run_swarm_points

        prog.phase = "swarm"
        swarm = run_swarm_points(spec, writer, opts, out)
    writer.finish(swarm)
    table = ExperimentTable.read(out)
    manifest.update(status="complete", finished=_now(), summary=_summary(table.points))
    if opts.figures:
        from etswarm.scenarios.experiments.figures import experiment_figures

        manifest["figures"] = experiment_figures(table, out / "figures")
    writer.write_manifest()
    return ExperimentTable.read(out)


def scenario_of_manifest(manifest: dict[str, Any]) -> Scenario:
    """The base scenario an experiment directory was made from."""
    sc = manifest["scenario"]
    return parse_scenario(sc["toml"], sc.get("source") or sc["name"])


def row_scenario(table: ExperimentTable, point: int, seed: int = 0) -> Scenario:
    """The scenario of row ``(point, seed)`` of an experiment (the one ``etswarm simulate``
    takes to reproduce the row; ``observer.mu=optimal`` resolved to the row's ``mu``)."""
    from etswarm.scenarios.experiments.grid import OPTIMAL
    from etswarm.scenarios.experiments.point import point_scenario

    base = scenario_of_manifest(table.manifest)
    grid = Grid.from_dict(table.manifest["grid"])
    opts = table.manifest.get("options", {})
    spec = ExperimentSpec(base.model_dump(by_alias=True, exclude_none=True), base.name, grid,
                          force=bool(opts.get("force")))
    rows = table.where(point=point, seed=seed)
    mu = rows[0].get("mu") if rows else None
    optimal = grid.values(point).get("observer.mu") == OPTIMAL
    if optimal and mu is None:
        raise SpecError(f"row ({point}, {seed}) has no mu (its h is pathological or the row is "
                        "missing)", field="point")
    return point_scenario(spec, point, seed, float(mu) if optimal else None)
