"""The Python API of etswarm, for notebooks and scripts (re-exported by ``import etswarm``).

>>> import etswarm
>>> p = etswarm.load("paper-example-3")            # a Problem: the numbers of one run
>>> a = etswarm.analyze(p)                          # Theorem 1, gains, Theorems 3-4
>>> a.feasible, [round(x, 4) for x in a.mu_interval], round(a.bound.s_star, 4)
(True, [0.0, 666.6666], 4.5972)
>>> r = etswarm.simulate(p)                         # exact, in process
>>> r.total_events, r.event_steps[0][:3].tolist()
(64, [0, 578, 1938])

Every function returns typed results — :class:`~etswarm.protocol.problem.Problem`,
:class:`Analysis`, :class:`Sweep`, :class:`~etswarm.protocol.sim.result.SimulationResult`,
:class:`~etswarm.agents.runner.runner.SwarmRun` (with its report), :class:`RunRecord` — with numpy
arrays inside and short reprs; the ``--json`` dicts of the command line are one method away
(``Analysis.to_dict``, ``Sweep.to_dict``); tables (:class:`~etswarm.protocol.sim.tables.Table`:
``SimulationResult.events_table()``, ``inter_event_table()``, ``error_table()``,
``Sweep.table()``) offer ``to_pandas()`` when pandas is installed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.runner import RunConfig, SwarmRun
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import SimulationResult
from etswarm.protocol.sim.simulator import simulate as _simulate
from etswarm.protocol.theory.bound_check import BoundCheck, check_inter_event_steps
from etswarm.protocol.theory.bounds import InterEventBound, theorem3_bound
from etswarm.protocol.theory.sampling import SamplingReport, analyze_sampling
from etswarm.scenarios.library import API_NAMES, open_problem
from etswarm.scenarios.results import analysis
from etswarm.scenarios.results.verdict import RefusalError, refuse_or_force

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from etswarm.protocol.sim.tables import Table
    from etswarm.scenarios.experiments.table import ExperimentTable

__all__ = ["load", "analyze", "sweep", "simulate", "check_bound", "run", "open_run",
           "experiment", "open_experiment", "Analysis", "Sweep", "RunRecord", "RefusalError"]


def load(scenario: str | Path, *, h: float | None = None, mu: float | None = None,
         steps: int | None = None) -> Problem:
    """The :class:`~etswarm.protocol.problem.Problem` of a scenario file or library name
    (``"paper-example-1"`` ... ``"paper-example-3-alpha2"``, ``"random-200"``,
    ``"random-1000"``), with overrides."""
    return open_problem(str(scenario), h=h, mu=mu, steps=steps, names=API_NAMES)[1]


@dataclass(frozen=True)
class Analysis:
    """Theorem 1 (Corollary 3 with ``D``) at the problem's ``h``, the gains and Theorem 3."""

    problem: Problem
    sampling: SamplingReport          # conditions I-IV, reasons, per eigen-pair quantities
    mu_optimal: float                 # argmin rho(F(mu)), exact
    rho_optimal: float
    optimum_kind: str                 # "vertex", "intersection" (Property 2) or "boundary"
    rho_lower_bound: float            # Property 1
    rho_at_mu: float                  # rho(F(mu)) at the problem's mu
    bound: InterEventBound | None     # Theorems 3-4 (None: periodic trigger)

    @property
    def feasible(self) -> bool:
        """Some mu > 0 makes F(mu) Schur (the problem's h is not pathological)."""
        return self.sampling.feasible

    @property
    def mu_interval(self) -> tuple[float, float] | None:
        return self.sampling.mu_interval

    @property
    def reasons(self) -> list[str]:
        """Why h is pathological: which condition fails for which eigen-pair."""
        return self.sampling.reasons

    def to_dict(self) -> dict[str, Any]:
        """The ``etswarm analyze --json`` object."""
        return analysis.analyze(self.problem)

    def __repr__(self) -> str:
        iv = self.mu_interval
        ivs = "None" if iv is None else f"({iv[0]:.6g}, {iv[1]:.6g})"
        b = self.bound
        s = "" if b is None else \
            f", s_star={'none' if b.s_star is None else format(b.s_star, '.6g')}"
        return (f"Analysis({self.problem.name!r}, h={self.problem.h:g}, "
                f"feasible={self.feasible}, mu_interval={ivs}, "
                f"mu_optimal={self.mu_optimal:.6g}, rho_optimal={self.rho_optimal:.6g}{s})")


def analyze(problem: Problem) -> Analysis:
    """Analyse ``problem`` (see :class:`Analysis`)."""
    import numpy as np

    from etswarm.protocol.theory.gains import optimal_gain, property1_bound, rho_at
    from etswarm.protocol.theory.sampling import pair_geometry

    geo = pair_geometry(problem.spectra, np.array([problem.h]))
    og = optimal_gain(geo)
    return Analysis(problem, analyze_sampling(problem.spectra, problem.h), float(og.mu[0]),
                    float(og.rho[0]), str(og.kind[0]), float(property1_bound(geo)[0]),
                    float(rho_at(geo, problem.mu)[0]), theorem3_bound(problem))


@dataclass(frozen=True, eq=False)
class Sweep:
    """Theorem 1 over ``points`` sampling periods ``h`` of ``[h0, h1]`` (:func:`sweep`).

    Per ``h`` (arrays of ``points`` values): ``feasible``, the gain interval ``mu_lo``,
    ``mu_hi`` (NaN where infeasible), ``mu_optimal`` and ``rho_optimal``; over the range: the
    exact feasible ``intervals`` (boundaries bisected to 1e-13), the ``boundaries`` (dicts:
    ``h``, ``enters``, ``conditions``, ``reason``), the ``isolated_infeasible`` points,
    ``feasible_fraction`` (of the ``points``), ``grid_points`` (the internal grid the
    boundaries were found on, at least 4096: not the sweep's points), ``notes`` and
    ``compare_D``. :meth:`to_dict` is the ``etswarm analyze --sweep --json`` object,
    :meth:`table` the per-``h`` columns (``.to_pandas()`` with pandas).
    """

    name: str
    h: np.ndarray
    feasible: np.ndarray
    mu_lo: np.ndarray
    mu_hi: np.ndarray
    mu_optimal: np.ndarray
    rho_optimal: np.ndarray
    intervals: list[tuple[float, float]]
    boundaries: list[dict[str, Any]]
    isolated_infeasible: list[float]
    feasible_fraction: float
    grid_points: int
    notes: list[str]
    compare_D: dict[str, Any]   # noqa: N815 (the JSON key)
    data: dict[str, Any]

    @classmethod
    def from_dict(cls, name: str, d: dict[str, Any]) -> Sweep:
        def arr(key: str, dtype: Any = float) -> np.ndarray:
            a = np.array([np.nan if x is None else x for x in d[key]], dtype=dtype)
            a.setflags(write=False)
            return a

        return cls(name, arr("h"), arr("feasible", bool), arr("mu_lo"), arr("mu_hi"),
                   arr("mu_optimal"), arr("rho_optimal"),
                   [(float(a), float(b)) for a, b in d["intervals"]], list(d["boundaries"]),
                   list(d["isolated_infeasible"]), float(d["feasible_fraction"]),
                   int(d["grid_points"]), list(d["notes"]), dict(d["compare_D"]), d)

    @property
    def points(self) -> int:
        """The number of sampling periods asked (the length of every per-``h`` array)."""
        return int(self.h.size)

    def __len__(self) -> int:
        return self.points

    def __repr__(self) -> str:
        ivs = ", ".join(f"({a:.6g}, {b:.6g})" for a, b in self.intervals[:3])
        more = f", ... {len(self.intervals) - 3} more" if len(self.intervals) > 3 else ""
        return (f"Sweep({self.name!r}, points={self.points}, h=[{self.h[0]:.6g}, "
                f"{self.h[-1]:.6g}], feasible_fraction={self.feasible_fraction:.4g}, "
                f"intervals=[{ivs}{more}])")

    def table(self) -> Table:
        """The per-``h`` columns: ``h``, ``feasible``, ``mu_lo``, ``mu_hi``, ``mu_optimal``,
        ``rho_optimal``."""
        from etswarm.protocol.sim.tables import Table

        return Table("sweep", {"h": self.h, "feasible": self.feasible, "mu_lo": self.mu_lo,
                               "mu_hi": self.mu_hi, "mu_optimal": self.mu_optimal,
                               "rho_optimal": self.rho_optimal})

    def to_pandas(self) -> Any:
        """:meth:`table` as a ``pandas.DataFrame`` (needs pandas)."""
        return self.table().to_pandas()

    def to_dict(self) -> dict[str, Any]:
        """The ``etswarm analyze --sweep --json`` object."""
        return json.loads(json.dumps(self.data))


def sweep(problem: Problem, h0: float, h1: float, n: int, *, scaling: bool = True) -> Sweep:
    """Theorem 1 at ``n`` sampling periods evenly spaced over ``[h0, h1]`` (ends included) and
    the exact feasible set there (:class:`Sweep`: ``len(result) == n``), with a diagonal
    scaling ``D`` compared unless ``scaling=False`` — ``etswarm analyze --sweep H0:H1:N``.

    >>> import etswarm
    >>> s = etswarm.sweep(etswarm.load("paper-example-1"), 0.01, 0.1, 200)
    >>> s.points, len(s.h), float(s.h[0]), float(s.h[-1])
    (200, 200, 0.01, 0.1)
    """
    return Sweep.from_dict(problem.name, analysis.sweep(problem, h0, h1, n, scaling=scaling))


def simulate(problem: Problem, *, record_errors: bool = True, force: bool = False
             ) -> SimulationResult:
    """The exact simulation of the observer network (event steps, states, error norms).

    A pathological ``h`` or a ``mu`` outside the feasible interval (Theorem 1: the error does
    not converge) raises :class:`RefusalError` (a ``ValueError``) naming the failing conditions,
    the nearest feasible ``h`` or the interval and ``mu*``; ``force=True`` simulates anyway.
    """
    refuse_or_force(problem, force=force, action="simulate", source=problem.name,
                    names={"observer.h": "h", "observer.mu": "mu"},
                    overridden={"observer.h": True, "observer.mu": True})
    return _simulate(problem, record_errors=record_errors)


def check_bound(problem: Problem, result: SimulationResult) -> BoundCheck | None:
    """Theorem 3's check of a result's inter-event steps (``None`` for a periodic trigger)."""
    bound = theorem3_bound(problem)
    return None if bound is None else check_inter_event_steps(result.event_steps, bound,
                                                              horizon=result.steps)


def run(problem: Problem, *, out: str | Path, in_process: bool = False, force: bool = False,
        figure: bool = True, **config: Any) -> SwarmRun:
    """Run ``problem`` as a swarm: real processes over Zenoh, or (``in_process=True``) the same
    runtime in this process over the in-memory network in virtual time. ``config`` takes the
    fields of :class:`~etswarm.agents.runner.runner.RunConfig` (``time_scale``, ``window``...).
    Like :func:`simulate`, a pathological ``h`` or an infeasible ``mu`` raises
    :class:`RefusalError` unless ``force=True``.

    Either way the run directory ``out`` gets what ``etswarm run`` writes there — the traces,
    ``report.json``, ``events.csv``, ``error.csv``, ``wire.csv`` and (``figure``) ``report.png``
    — and the report says how the agents ran (``run.mode``: ``"processes"`` or
    ``"in-process"``; ``run.virtual_time``). The returned run carries its report
    (``.report``, a :class:`~etswarm.scenarios.report.model.SwarmReport`) and its verdict
    (``.verdict``); ``.write_errors`` lists the files that could not be written."""
    from etswarm.scenarios.report.build import build_report, write_run_files

    forced = refuse_or_force(problem, force=force, action="run", source=problem.name,
                             names={"observer.h": "h", "observer.mu": "mu"},
                             overridden={"observer.h": True, "observer.mu": True})
    cfg = RunConfig(out=Path(out), **config)
    if in_process:
        from etswarm.agents.runner.inprocess import run_in_process

        result = run_in_process(problem, cfg, out=out)
    else:
        from etswarm.agents.runner.swarm import run_swarm

        result = run_swarm(problem, cfg)
    report, bound = build_report(result, secure=cfg.secure or "off", forced=forced)
    result.write_errors += write_run_files(result, report, bound, figure=figure)
    result.report = report
    return result


@dataclass(frozen=True)
class RunRecord:
    """A finished run directory: its problem, every agent's trace and its report."""

    path: Path
    problem: Problem
    traces: dict[int, dict[str, Any]]
    report: dict[str, Any] | None

    @property
    def verdict(self) -> str | None:
        """The report's verdict (``None``: no ``report.json``)."""
        return None if self.report is None else self.report.get("verdict")

    def _event_steps(self) -> list[np.ndarray]:
        return [np.asarray(self.traces[i]["tx_step"], dtype=np.int64)
                for i in range(1, self.problem.N + 1)]

    def events_table(self) -> Table:
        """Every broadcast of every follower as the agents recorded it (``follower``, ``l``,
        ``step``, ``t``, ``inter_event_steps``; ``.to_pandas()`` with pandas)."""
        from etswarm.protocol.sim.tables import events_table

        return events_table(self._event_steps(), self.problem.h)

    def inter_event_table(self) -> Table:
        """Every inter-event interval of every follower, from the traces."""
        from etswarm.protocol.sim.tables import inter_event_table

        return inter_event_table(self._event_steps(), self.problem.h)

    def error_table(self) -> Table:
        r""":math:`\|\eta_i(t_k) - v(t_k)\|` of every follower at every step, from the traces."""
        from etswarm.protocol.sim.tables import error_table

        v = np.asarray(self.traces[0]["v"])
        with np.errstate(over="ignore", invalid="ignore"):
            err = np.stack([np.linalg.norm(np.asarray(self.traces[i]["eta"]) - v, axis=1)
                            for i in range(1, self.problem.N + 1)], axis=1)
        return error_table(err, self.problem.h)

    def __repr__(self) -> str:
        v = "no report" if self.report is None else f"verdict={self.verdict!r}"
        return (f"RunRecord('{self.path}', {self.problem.name!r}, agents={len(self.traces)}, "
                f"steps={self.problem.steps}, {v})")


def open_run(path: str | Path) -> RunRecord:
    """Read a run directory written by ``etswarm run`` (or :func:`run`)."""
    d = RunDirectory(path)
    report = json.loads((d.path / "report.json").read_text()) \
        if (d.path / "report.json").is_file() else None
    return RunRecord(d.path, d.load_problem(), d.load_traces(), report)


def _vary_items(vary: Mapping[str, Any] | Sequence[str]) -> list[str]:
    """``{"trigger.alpha": "0.05:2:40", "observer.h": [0.001, 0.002]}`` or
    ``["trigger.alpha=0.05:2:40"]`` -> the ``--vary`` items."""
    if isinstance(vary, str):
        return [vary]
    if not hasattr(vary, "items"):
        return [str(v) for v in vary]
    out = []
    for field, spec in vary.items():  # type: ignore[union-attr]
        if isinstance(spec, str):
            out.append(f"{field}={spec}")
        else:
            out.append(f"{field}=" + ",".join(repr(v) if isinstance(v, float) else str(v)
                                              for v in spec))
    return out


def experiment(scenario: str | Path, vary: Mapping[str, Any] | Sequence[str], *,
               seeds: int = 1, out: str | Path | None = None, steps: int | None = None,
               engine: str = "local", workers: int | None = None,
               scheduler: str | None = None, force: bool = False, tolerance: float = 1e-2,
               baseline: bool = True, swarm: int = 0, figures: bool = False,
               resume: bool = False) -> ExperimentTable:
    """A grid of scenario fields, each point x seed simulated exactly and checked against
    Theorems 1 and 3 (``etswarm experiment``, ``docs/experiments.md``).

    ``vary`` maps fields to a range (``"0.05:2:40"``, ``"log:1e-4:1e-2:20"``), a list of values,
    or ``"optimal"`` (``observer.mu``); ``out`` is the experiment directory (default: a new
    temporary one, ``table.manifest["out"]``); ``engine`` is ``"local"`` (a process pool),
    ``"dask"`` (``scheduler`` or a LocalCluster) or ``"serial"``. Returns the typed table:
    ``table.points`` (rows as dicts), ``table.to_csv()``, ``table.to_pandas()``,
    ``table.to_polars()``.

    >>> import etswarm
    >>> t = etswarm.experiment("paper-example-3", {"trigger.alpha": [0.25, 2.0]}, steps=3000,
    ...                        engine="serial")
    >>> [(r["trigger.alpha"], r["total_events"], r["bound_violations"]) for r in t]
    [(0.25, 8, 0), (2.0, 108, 0)]
    """
    import tempfile

    from etswarm.scenarios.experiments.files import merge_vary
    from etswarm.scenarios.experiments.files import open_experiment as _open
    from etswarm.scenarios.experiments.grid import Grid, parse_vary
    from etswarm.scenarios.experiments.runner import (
        ExperimentOptions,
        read_manifest,
        run_experiment,
        scenario_of_manifest,
    )

    opts = ExperimentOptions(engine=engine, workers=workers, scheduler=scheduler, force=force,
                             tolerance=tolerance, baseline=baseline, swarm=swarm,
                             figures=figures)
    if resume:
        if out is None:
            raise ValueError("resume=True needs out=, the directory to complete")
        m = read_manifest(Path(out))
        return run_experiment(scenario_of_manifest(m), Grid.from_dict(m["grid"]), Path(out),
                              opts, resume=True)
    exp = _open(str(scenario))
    sc = exp.scenario if steps is None else exp.scenario.with_overrides(steps=steps)
    grid = parse_vary(merge_vary(exp.vary, _vary_items(vary)), sc, seeds=seeds)
    where = Path(out) if out is not None else Path(tempfile.mkdtemp(prefix="etswarm-exp-"))
    return run_experiment(sc, grid, where, opts)


def open_experiment(path: str | Path) -> ExperimentTable:
    """The table of an experiment directory written by ``etswarm experiment``."""
    from etswarm.scenarios.experiments.table import ExperimentTable

    return ExperimentTable.read(path)
