"""Speed of ``etswarm experiment`` (docs/experiments.md), the engines side by side in one run.

* Example 3 (20 000 steps each) over ``trigger.alpha = 0.05:0.5:100`` x ``trigger.sigma =
  log:0.25:4:100``: 10^4 points with the local engine on two workers (target 60 s), the whole
  pipeline of a row (the scenario validated, Theorem 1, Theorem 3's bound from the per-model
  cache, the exact simulation, the check, the measures, the periodic baseline from its cache);
* points per second on the first 400 of those points with the local engine on 1 and on 2
  workers and the Dask engine on a two-worker ``LocalCluster`` (skipped without Dask);
* a generated 200-follower graph (``random-200``, 2000 steps) over ``observer.mu =
  log:2:14.5:20`` x ``trigger.alpha = log:0.01:1:20``: 400 points, 20 distinct models (Theorem
  3's structured constants once per mu), target 120 s.

The load average is reported beside them: the machine may be shared.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from etswarm.scenarios.experiments.grid import parse_vary
from etswarm.scenarios.experiments.runner import ExperimentOptions, run_experiment
from etswarm.scenarios.library import open_scenario

EX3_GRID = ["trigger.alpha=0.05:0.5:100", "trigger.sigma=log:0.25:4:100"]
N200_GRID = ["observer.mu=log:2:14.5:20", "trigger.alpha=log:0.01:1:20"]


def _time(scenario: str, items: list[str], *, steps: int, engine: str, workers: int,
          first: int | None = None, scheduler: str | None = None) -> tuple[float, int, int]:
    """Wall seconds, rows and bound violations of one experiment (``first``: about the first
    ``first`` points of the grid, its outermost axis cut short)."""
    sc = open_scenario(scenario).with_overrides(steps=steps)
    grid = parse_vary(items, sc)
    if first is not None:        # the first points of the grid: its leading axis cut short
        a0 = grid.order[0]
        keep = max(1, first // (grid.size // len(a0.values)))
        items = [i if not i.startswith(a0.field + "=") else
                 f"{a0.field}=" + ",".join(repr(v) for v in a0.values[:keep]) for i in items]
        grid = parse_vary(items, sc)
    out = Path(tempfile.mkdtemp(prefix="etswarm-bench-exp-"))
    try:
        t0 = time.perf_counter()
        table = run_experiment(sc, grid, out / "e",
                               ExperimentOptions(engine=engine, workers=workers,
                                                 scheduler=scheduler, figures=False))
        wall = time.perf_counter() - t0
    finally:
        shutil.rmtree(out, ignore_errors=True)
    violations = sum(int(r.get("bound_violations") or 0) for r in table.points)
    return wall, len(table), violations


def _dask_rows() -> list[dict[str, Any]]:
    """Points per second on a two-worker LocalCluster (started before the clock runs)."""
    label = "Example 3, 400 points: dask, LocalCluster of 2 workers"
    try:
        from distributed import LocalCluster
    except ImportError:
        return [{"name": label, "value": float("nan"), "unit": "points/s",
                 "target": "skipped: pip install 'etswarm[cluster]'"}]
    t0 = time.perf_counter()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        start = time.perf_counter() - t0
        wall, n, _ = _time("paper-example-3", EX3_GRID, steps=20000, engine="dask", workers=2,
                           first=400, scheduler=cluster.scheduler_address)
    return [{"name": f"{label} (cluster started)", "value": n / wall, "unit": "points/s"},
            {"name": "  ... starting the LocalCluster", "value": start, "unit": "s"}]


def run() -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = [{"name": "load average (1 min) at the start",
                                   "value": os.getloadavg()[0], "unit": ""}]
    for label, engine, workers in (("local, 1 worker", "local", 1),
                                   ("local, 2 workers", "local", 2)):
        wall, n, _ = _time("paper-example-3", EX3_GRID, steps=20000, engine=engine,
                           workers=workers, first=400)
        rows.append({"name": f"Example 3, {n} points: {label} (pool start included)",
                     "value": n / wall, "unit": "points/s"})
    rows += _dask_rows()
    wall, n, bad = _time("paper-example-3", EX3_GRID, steps=20000, engine="local", workers=2)
    rows.append({"name": f"Example 3, {n} points x 20000 steps, local, 2 workers",
                 "value": wall, "unit": "s", "target": "60 s", "ok": wall <= 60})
    rows.append({"name": "  ... bound violations over the grid", "value": bad, "unit": "",
                 "target": "0", "ok": bad == 0})
    wall, n, bad = _time("random-200", N200_GRID, steps=2000, engine="local", workers=2)
    rows.append({"name": f"random-200, 20 x 20 = {n} points x 2000 steps, local, 2 workers",
                 "value": wall, "unit": "s", "target": "120 s", "ok": wall <= 120})
    rows.append({"name": "  ... bound violations over the grid", "value": bad, "unit": "",
                 "target": "0", "ok": bad == 0})
    rows.append({"name": "load average (1 min) at the end", "value": os.getloadavg()[0],
                 "unit": ""})
    return rows
