"""``--swarm K``: some points of an experiment run again as real swarms, one after another.

Each chosen point's scenario runs through the runner of ``etswarm run``
(:func:`~etswarm.agents.runner.swarm.run_swarm`: the leader and N followers as processes over
Zenoh on this host) and its report (:func:`~etswarm.scenarios.report.build.build_report`) is
written to ``DIR/swarm/point-P-seed-S/``; its measures go into the point's row beside the
simulator's (:data:`.columns.SWARM_COLUMNS`). When no message was late the swarm's events equal
the simulator's; otherwise the report's replay comparison (``matches_replay``) says whether the
swarm did what the observer does with the deliveries it observed. The results are kept in
``DIR/swarm.json``, so a resumed experiment does not run a finished swarm point again.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from etswarm.agents.records.rundir import atomic_write
from etswarm.agents.runner.runner import RunConfig, SwarmError
from etswarm.agents.runner.swarm import run_swarm
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.scenarios.experiments.grid import OPTIMAL
from etswarm.scenarios.experiments.point import ExperimentSpec, point_scenario
from etswarm.scenarios.experiments.table import TableWriter

__all__ = ["choose_swarm_points", "run_swarm_points", "SWARM_FILE"]

SWARM_FILE = "swarm.json"


def choose_swarm_points(rows: list[dict[str, Any]], k: int, named: tuple[int, ...] = ()
                        ) -> list[tuple[int, int]]:
    """The ``(point, seed)`` to run: the ``named`` points (seed 0), else ``k`` simulated rows of
    seed 0 spread evenly over the grid (first and last included)."""
    ok = sorted((r["point"], r["seed"]) for r in rows
                if r.get("status") == "ok" and not r.get("forced") and r["seed"] == 0)
    if named:
        have = {p for p, _ in ok}
        bad = [p for p in named if p not in have]
        if bad:
            raise SpecError(f"point {bad[0]} is not a simulated point of this grid (status ok, "
                            "not forced); give points listed in points.csv",
                            field="--swarm-points")
        return [(p, 0) for p in named]
    if k <= 0 or not ok:
        return []
    idx = np.unique(np.linspace(0, len(ok) - 1, min(k, len(ok))).round().astype(int))
    return [ok[i] for i in idx]


def _one(spec: ExperimentSpec, row: dict[str, Any], out: Path, time_scale: float
         ) -> dict[str, Any]:
    from etswarm.scenarios.report.build import build_report, write_run_files

    point, seed = row["point"], row["seed"]
    optimal = spec.grid.values(point).get("observer.mu") == OPTIMAL
    sc = point_scenario(spec, point, seed, row["mu"] if optimal else None)
    problem = Problem.from_scenario(sc)
    run_dir = out / "swarm" / f"point-{point}-seed-{seed}"
    cfg = RunConfig(out=run_dir, time_scale=time_scale, overwrite=True)
    try:
        result = run_swarm(problem, cfg, scenario_toml=sc.to_toml())
    except SwarmError as exc:
        return {"swarm_run_dir": str(run_dir), "swarm_error": str(exc)}
    typed, bound = build_report(result)
    write_run_files(result, typed, bound)
    report = typed.to_json()            # the report's keys, as report.json has them
    first = report.get("first_difference")
    return {
        "swarm_total_events": report["total_events"],
        "swarm_events_equal": first is None or first.get("what") != "events",
        "swarm_matches_reference": report["matches_reference"],
        "swarm_deadline_misses": report["deadline_misses"],
        "swarm_matches_replay": report.get("matches_replay"),
        "swarm_bound_violations": report["bound_violations"],
        "swarm_run_dir": str(result.run_dir),
    }


def run_swarm_points(spec: ExperimentSpec, writer: TableWriter, opts: Any, out: Path
                     ) -> dict[tuple[int, int], dict[str, Any]]:
    """Run the chosen points as swarms (those not yet in ``swarm.json``); their columns by
    ``(point, seed)``."""
    path = out / SWARM_FILE
    done: dict[str, dict[str, Any]] = json.loads(path.read_text()) if path.is_file() else {}
    rows = list(writer.done.values())
    by_key = {(r["point"], r["seed"]): r for r in rows}
    for key in choose_swarm_points(rows, opts.swarm, tuple(opts.swarm_points)):
        name = f"{key[0]}:{key[1]}"
        if name in done:
            continue
        done[name] = _one(spec, by_key[key], out, opts.swarm_time_scale)
        atomic_write(path, json.dumps(done, indent=2))
    return {(int(k.split(":")[0]), int(k.split(":")[1])): v for k, v in done.items()}
