"""``etswarm experiment``: the grid, the rows against ``etswarm simulate``, Theorem 1's refusals,
seeds, resume after an interruption, the engines, the figures and the command's errors."""

from __future__ import annotations

import json
import math
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from battery_kit import one_line_error, run_cli

import etswarm
from etswarm.protocol.errors import SpecError
from etswarm.scenarios.experiments.columns import (
    FOLLOWER_COLUMNS,
    NONDETERMINISTIC,
    POINT_COLUMNS,
    SWARM_COLUMNS,
)
from etswarm.scenarios.experiments.figures import pareto_front
from etswarm.scenarios.experiments.grid import parse_vary
from etswarm.scenarios.experiments.measures import baseline_period, error_integral, settle_time
from etswarm.scenarios.experiments.point import baseline_problem
from etswarm.scenarios.experiments.runner import ExperimentOptions, row_scenario, run_experiment
from etswarm.scenarios.experiments.table import ExperimentTable
from etswarm.scenarios.library import open_scenario
from etswarm.scenarios.results.verdict import theorem1_verdict

ROOT = Path(__file__).resolve().parents[2]
EX3 = "paper-example-3"


def _same(a: ExperimentTable, b: ExperimentTable) -> None:
    """Row for row equal, but for the columns that measure this machine."""
    assert len(a) == len(b) and len(a.followers) == len(b.followers)
    for ra, rb in zip(a.points, b.points, strict=True):
        da = {k: v for k, v in ra.items() if k not in NONDETERMINISTIC}
        db = {k: v for k, v in rb.items() if k not in NONDETERMINISTIC}
        assert da == db
    assert a.followers == b.followers


def _run(tmp: Path, items: list[str], *, scenario: str = EX3, seeds: int = 1,
         steps: int | None = 2000, **opts: Any) -> ExperimentTable:
    sc = open_scenario(scenario)
    if steps is not None:
        sc = sc.with_overrides(steps=steps)
    opts.setdefault("engine", "serial")
    opts.setdefault("figures", False)
    return run_experiment(sc, parse_vary(items, sc, seeds=seeds), tmp, ExperimentOptions(**opts))


# -- the grid ------------------------------------------------------------------------------------
def test_ranges_lists_and_optimal_are_parsed() -> None:
    sc = open_scenario(EX3)
    g = parse_vary(["trigger.alpha=0.1:0.5:5", "trigger.sigma=log:0.1:10:3",
                    "observer.mu=optimal", "initial.eta=random,zeros"], sc, seeds=2)
    assert g.axes[0].values == pytest.approx((0.1, 0.2, 0.3, 0.4, 0.5))
    assert g.axes[1].values == pytest.approx((0.1, 1.0, 10.0))
    assert g.axes[2].values == ("optimal",) and not g.axes[2].varied
    assert g.axes[3].values == ("random", "zeros")
    assert g.size == 30 and g.rows == 60
    # the model axis (observer.mu) is enumerated outermost, the others keep their order
    assert [a.field for a in g.order] == ["observer.mu", "trigger.alpha", "trigger.sigma",
                                          "initial.eta"]
    assert g.values(0) == {"trigger.alpha": 0.1, "trigger.sigma": 0.1, "observer.mu": "optimal",
                           "initial.eta": "random"}
    assert g.values(1)["initial.eta"] == "zeros" and g.values(2)["trigger.sigma"] == 1.0


@pytest.mark.parametrize(("item", "field", "words"), [
    ("trigger.alpa=0:1:3", "--vary trigger.alpa", "did you mean trigger.alpha?"),
    ("triger.alpha=0:1:3", "--vary triger.alpha", "did you mean trigger.alpha?"),
    ("trigger.alpha=-1,0.5", "--vary trigger.alpha", "-1 is not valid here"),
    ("trigger.alpha=0:1", "--vary trigger.alpha", "expected lo:hi:n"),
    ("trigger.alpha=0:1:1", "--vary trigger.alpha", "integer >= 2"),
    ("trigger.alpha=log:0:1:3", "--vary trigger.alpha", "0 < lo"),
    ("trigger.alpha=a:1:3", "--vary trigger.alpha", "is not a number"),
    ("trigger.sigma=optimal", "--vary trigger.sigma", "observer.mu only"),
    ("observer.h=0.001,,0.002", "--vary observer.h", "empty entry"),
    ("initial.v[5]=1", "--vary initial.v[5]", "out of range"),
    ("run.steps=1.5", "--vary run.steps", "not valid here"),
    ("trigger.kind=expo", "--vary trigger.kind", "unknown trigger kind"),
    ("alpha", "--vary", "FIELD=SPEC"),
])
def test_a_bad_vary_names_the_option_and_the_fix(item: str, field: str, words: str) -> None:
    with pytest.raises(SpecError) as exc:
        parse_vary([item], open_scenario(EX3))
    assert exc.value.field == field and words in exc.value.message


def test_a_field_given_twice_is_refused() -> None:
    with pytest.raises(SpecError, match="given twice"):
        parse_vary(["trigger.alpha=0.1", "trigger.alpha=0.2"], open_scenario(EX3))


def test_measures_by_hand() -> None:
    e = np.array([4.0, 2.0, 1.0, 0.5, 0.2, 0.3, 0.05])
    assert error_integral(e, 0.1) == pytest.approx(0.1 * (e[:-1] + e[1:]).sum() / 2)
    assert settle_time(e, 0.1, 0.4) == pytest.approx(0.4)        # below 0.4 from step 4 on
    assert settle_time(e, 0.1, 0.25) == pytest.approx(0.6)
    assert settle_time(e, 0.1, 0.01) is None and settle_time(e, 0.1, 10) == 0.0
    assert baseline_period(64, 4, 20000) == 1250 and baseline_period(0, 4, 100) == 101
    assert baseline_period(80000, 4, 20000) == 1
    cost, err = np.array([1, 2, 3, 4, 5.0]), np.array([5, 6, 2, 2, 1.0])
    assert pareto_front(cost, err).tolist() == [0, 2, 4]


# -- rows against the commands -------------------------------------------------------------------
def _simulate_json(sc_path: Path) -> dict[str, Any]:
    code, out, err = run_cli(["simulate", str(sc_path), "--json"])
    assert code == 0, err
    return json.loads(out)


def test_sampled_rows_equal_etswarm_simulate_and_no_bound_is_violated(tmp_path: Path) -> None:
    """The events of a sample of rows (random points, seeds with random initial states) equal
    those `etswarm simulate` reports for the row's own scenario, written out as a file."""
    t = _run(tmp_path / "e", ["trigger.alpha=0.05:2:9", "trigger.sigma=0.5,2",
                              "initial.eta=random"], seeds=2)
    ok = t.where(status="ok")
    assert len(ok) == len(t) == 36
    assert sum(r["bound_violations"] for r in ok) == 0
    for r in random.Random(7).sample(ok, 6):
        sc = row_scenario(t, r["point"], r["seed"])
        path = tmp_path / f"p{r['point']}-{r['seed']}.toml"
        path.write_text(sc.to_toml())
        rep = _simulate_json(path)
        assert rep["total_events"] == r["total_events"]
        assert rep["bound_violations"] == r["bound_violations"] == 0
        assert rep["s_star"] == r["s_star"] or (rep["s_star"] is None and r["s_star"] is None)
        assert rep["final_error"] == pytest.approx(r["final_error"], rel=1e-12)
        mine = {f["follower"]: f["events"] for f in t.followers
                if (f["point"], f["seed"]) == (r["point"], r["seed"])}
        assert {int(k): v for k, v in rep["events"].items()} == mine
    # seeds draw other initial states (eta random): different rows, seed 0 is the scenario
    assert t.where(point=0, seed=0)[0]["final_error"] != t.where(point=0, seed=1)[0]["final_error"]
    assert t.where(point=0, seed=1)[0]["run_seed"] == 1


def test_a_generated_graph_point_equals_simulate(tmp_path: Path) -> None:
    t = _run(tmp_path / "g", ["graph.p=0.03,0.05", "trigger.alpha=0.05,1", "observer.mu=optimal"],
             scenario="random-200",
             steps=150, seeds=2)
    assert {r["status"] for r in t} == {"ok"} and sum(r["bound_violations"] for r in t) == 0
    r = t.where(point=3, seed=1)[0]
    assert r["graph_seed"] == 2 and r["graph.p"] == 0.05
    path = tmp_path / "g.toml"
    path.write_text(row_scenario(t, 3, 1).to_toml())
    assert _simulate_json(path)["total_events"] == r["total_events"]


def test_a_pathological_h_and_an_infeasible_mu_get_rows_that_say_so(tmp_path: Path) -> None:
    # paper-example-2: h = 0.035 feasible (mu 17 in (16.39, 17.60)), h = 0.04 pathological
    t = _run(tmp_path / "e2", ["observer.h=0.035,0.04", "observer.mu=17,30"],
             scenario="paper-example-2", steps=None)
    by = {(r["observer.h"], r["observer.mu"]): r for r in t}
    assert by[(0.035, 17)]["status"] == "ok"
    assert by[(0.035, 30)]["status"] == "infeasible_mu"
    assert "outside the feasible interval" in by[(0.035, 30)]["reason"]
    bad = by[(0.04, 17)]
    assert bad["status"] == "pathological" and bad["total_events"] is None
    v = theorem1_verdict(etswarm.load("paper-example-2-pathological"), search=False)
    assert all(reason in bad["reason"] for reason in v.reasons) and v.reasons
    # --force runs them; the row says forced, with the reason
    f = _run(tmp_path / "e2f", ["observer.h=0.04"], scenario="paper-example-2", steps=50,
             force=True)
    assert f.points[0]["forced"] == 1 and f.points[0]["status"] in ("ok", "diverged")
    assert "pathological" in f.points[0]["reason"]


def test_mu_optimal_is_mu_star_at_each_h(tmp_path: Path) -> None:
    t = _run(tmp_path / "m", ["observer.h=0.001,0.01", "observer.mu=optimal"], steps=500)
    for r in t:
        p = etswarm.load(EX3, h=r["h"])
        assert r["mu"] == pytest.approx(theorem1_verdict(p, search=False).mu_optimal, rel=1e-12)
        assert r["mu"] == r["mu_optimal"] and r["status"] == "ok"


def test_the_baseline_is_the_simulator_with_every_follower_every_m_steps() -> None:
    p = etswarm.load(EX3, steps=400)
    res = etswarm.simulate(baseline_problem(p, 7))
    assert all(np.array_equal(ev, np.arange(0, 401, 7)) for ev in res.event_steps)
    res1 = etswarm.simulate(baseline_problem(p, 1))
    assert res1.total_events == 4 * 400


# -- resume --------------------------------------------------------------------------------------
def test_an_interrupted_experiment_resumes_to_the_uninterrupted_table(tmp_path: Path) -> None:
    items = ["trigger.alpha=0.05:2:6", "trigger.sigma=0.5,1,2"]
    full = _run(tmp_path / "full", items)
    calls = []

    def stop(p: Any) -> None:
        calls.append(p.done)
        if p.done >= 5:
            raise KeyboardInterrupt

    sc = open_scenario(EX3).with_overrides(steps=2000)
    grid = parse_vary(items, sc)
    part = tmp_path / "part"
    with pytest.raises(KeyboardInterrupt):
        run_experiment(sc, grid, part, ExperimentOptions(engine="serial", figures=False),
                       progress=stop)
    kept = ExperimentTable.read(part)
    assert 5 <= len(kept) < len(full)
    assert json.loads((part / "manifest.json").read_text())["status"] == "interrupted"
    # a kill mid-line leaves a cut last line: it is dropped and recomputed
    with open(part / "points.csv", "a") as f:
        f.write("17,0,0.05,0.5,ok,,0,0.0")
    resumed = run_experiment(sc, grid, part, ExperimentOptions(engine="serial", figures=False),
                             resume=True)
    _same(resumed, full)
    m = json.loads((part / "manifest.json").read_text())
    assert m["status"] == "complete" and len(m["sessions"]) == 2
    assert m["sessions"][1]["rows_to_compute"] == len(full) - len(kept)


def test_resume_refuses_another_grid_and_out_refuses_a_used_directory(tmp_path: Path) -> None:
    sc = open_scenario(EX3).with_overrides(steps=300)
    _run(tmp_path / "a", ["trigger.alpha=0.1,0.2"], steps=300)
    with pytest.raises(SpecError, match="another grid"):
        run_experiment(sc, parse_vary(["trigger.alpha=0.1,0.3"], sc), tmp_path / "a",
                       ExperimentOptions(engine="serial", figures=False), resume=True)
    with pytest.raises(SpecError, match="--resume"):
        _run(tmp_path / "a", ["trigger.alpha=0.1,0.2"], steps=300)


# -- the command ---------------------------------------------------------------------------------
def test_the_command_writes_tables_manifest_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "cmd"
    code, stdout, err = run_cli(["experiment", EX3, "--vary", "trigger.alpha=0.1:1.5:4",
                                 "--vary", "trigger.sigma=log:0.5:2:3", "--seeds", "2",
                                 "--vary", "initial.eta=random", "--steps", "1500",
                                 "--engine", "serial", "--out", str(out), "--json"])
    assert code == 0, err
    rep = json.loads(stdout)
    assert rep["rows"] == 24 and rep["summary"]["bound_violations"] == 0
    assert set(rep["figures"]) == {"rate-trigger-alpha", "rate-trigger-sigma",
                                   "tightness-trigger-alpha", "tightness-trigger-sigma",
                                   "seeds-trigger-alpha", "seeds-trigger-sigma", "heatmap",
                                   "pareto"}
    for files in rep["figures"].values():
        assert all(Path(f).is_file() and Path(f).stat().st_size > 0 for f in files.values())
    m = json.loads((out / "manifest.json").read_text())
    assert m["grid"]["rows"] == 24 and m["seeds"] == 2 and m["etswarm_version"]
    assert m["engine"]["name"] == "serial" and "count_definition" in m
    head = (out / "points.csv").read_text().splitlines()[0].split(",")
    assert head[:5] == ["point", "seed", "trigger.alpha", "trigger.sigma", "initial.eta"]
    assert (out / "scenario.toml").is_file()
    # --resume of a finished experiment computes nothing and leaves the same table
    before = ExperimentTable.read(out)
    code, stdout, err = run_cli(["experiment", "--resume", str(out), "--json",
                                 "--engine", "serial", "--no-figures"])
    assert code == 0, err and json.loads(stdout)["sessions"][-1]["rows_to_compute"] == 0
    _same(ExperimentTable.read(out), before)


def test_the_library_experiment_file_runs(tmp_path: Path) -> None:
    code, stdout, err = run_cli(["experiment", "example-3-alpha-sigma", "--steps", "300",
                                 "--vary", "trigger.alpha=0.25,2", "--engine", "serial",
                                 "--no-figures", "--out", str(tmp_path / "lib"), "--json"])
    assert code == 0, err
    assert json.loads(stdout)["rows"] == 2 * 5      # alpha replaced, the file's 5 sigmas kept


@pytest.mark.parametrize(("argv", "field"), [
    (["experiment", EX3, "--out", "{D}"], "--vary"),
    (["experiment", EX3, "--vary", "trigger.alpha=1,2"], "--out"),
    (["experiment", "--vary", "trigger.alpha=1,2", "--out", "{D}"], "SCENARIO"),
    (["experiment", EX3, "--vary", "trigger.alpa=1", "--out", "{D}"], "--vary trigger.alpa"),
    (["experiment", EX3, "--vary", "trigger.alpha=1", "--out", "{D}", "--scheduler",
      "tcp://127.0.0.1:1"], "--scheduler"),
    (["experiment", EX3, "--vary", "trigger.alpha=1", "--out", "{D}", "--scheduler", "bad"],
     "--scheduler"),
    (["experiment", "--resume", "{D}"], "--resume"),
    (["experiment", EX3, "--vary", "trigger.alpha=1", "--out", "{D}", "--seeds", "0"],
     "--seeds"),
])
def test_bad_input_is_one_line_naming_the_field(argv: list[str], field: str,
                                                tmp_path: Path) -> None:
    argv = [a.replace("{D}", str(tmp_path / "x")) for a in argv]
    line = one_line_error(*run_cli(argv)[::2])
    assert field in line, line


def test_dask_missing_says_how_to_install(tmp_path: Path, monkeypatch: pytest.MonkeyPatch
                                          ) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "distributed", None)
    line = one_line_error(*run_cli(["experiment", EX3, "--vary", "trigger.alpha=1", "--steps",
                                    "100", "--out", str(tmp_path / "d"), "--engine", "dask",
                                    "--no-figures"])[::2])
    assert "pip install 'etswarm[cluster]'" in line and "--engine dask" in line


def test_the_typed_table(tmp_path: Path) -> None:
    t = etswarm.experiment(EX3, {"trigger.alpha": [0.25, 2.0]}, steps=500, engine="serial",
                           out=tmp_path / "api")
    assert isinstance(t, etswarm.ExperimentTable) and len(t) == 2
    assert t.column("trigger.alpha") == [0.25, 2.0]
    text = t.to_csv(tmp_path / "copy.csv")
    assert (tmp_path / "copy.csv").read_text() == text == (tmp_path / "api/points.csv").read_text()
    assert t.to_csv(followers=True).count("\n") == 1 + 2 * 4
    for method in (t.to_pandas, t.to_polars):
        try:
            frame = method()
        except ImportError as exc:
            assert "pip install" in str(exc)
        else:
            assert len(frame) == 2
    assert etswarm.open_experiment(tmp_path / "api").points == t.points


def test_every_column_is_documented() -> None:
    doc = (ROOT / "docs" / "experiments.md").read_text()
    for name in (*POINT_COLUMNS, *SWARM_COLUMNS, *FOLLOWER_COLUMNS):
        assert f"`{name}`" in doc, name


# -- engines -------------------------------------------------------------------------------------
@pytest.mark.swarm
def test_the_local_pool_gives_the_serial_table(tmp_path: Path) -> None:
    items = ["trigger.alpha=0.05:2:5", "observer.h=0.001,0.002", "observer.mu=optimal"]
    a = _run(tmp_path / "serial", items, steps=1500)
    b = _run(tmp_path / "local", items, steps=1500, engine="local", workers=2)
    _same(a, b)


def _dask() -> Any:
    return pytest.importorskip("distributed", reason="dask[distributed] is not installed "
                               "(pip install 'etswarm[cluster]')")


@pytest.mark.swarm
def test_a_dask_local_cluster_gives_the_local_table(tmp_path: Path) -> None:
    _dask()
    items = ["trigger.alpha=0.05:2:4", "trigger.sigma=0.5,1"]
    a = _run(tmp_path / "serial", items, steps=1500)
    b = _run(tmp_path / "dask", items, steps=1500, engine="dask", workers=2)
    _same(a, b)
    assert json.loads((tmp_path / "dask/manifest.json").read_text())["engine"]["name"] == "dask"


@pytest.mark.swarm
@pytest.mark.slow
def test_dask_processes_on_loopback_lose_no_row_when_a_worker_dies(tmp_path: Path) -> None:
    """A `dask scheduler` and two `dask worker` processes on 127.0.0.1; one worker is killed
    (by its PID) while the grid runs: the scheduler runs its tasks again on the other, and the
    table equals the serial engine's."""
    import os
    import signal
    import subprocess
    import sys
    import time

    _dask()
    bindir = Path(sys.executable).parent
    sched_file = tmp_path / "scheduler.json"
    procs: list[subprocess.Popen[bytes]] = []
    env = {**os.environ, "DASK_DISTRIBUTED__WORKER__DAEMON": "False"}

    def start(*argv: str) -> subprocess.Popen[bytes]:
        p = subprocess.Popen([str(bindir / "dask"), *argv], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, env=env, start_new_session=True)
        procs.append(p)
        return p

    try:
        start("scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
              "--scheduler-file", str(sched_file))
        deadline = time.monotonic() + 60
        while not sched_file.is_file() and time.monotonic() < deadline:
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        workers = [start("worker", address, "--nthreads", "1", "--no-nanny", "--no-dashboard",
                         "--host", "127.0.0.1") for _ in range(2)]
        items = ["trigger.alpha=0.05:2:12", "trigger.sigma=0.5,1,2"]
        sc = open_scenario(EX3).with_overrides(steps=4000)
        grid = parse_vary(items, sc)
        killed = []

        def kill_one(p: Any) -> None:
            if not killed and p.done >= 3:
                os.kill(workers[0].pid, signal.SIGKILL)
                killed.append(p.done)

        got = run_experiment(sc, grid, tmp_path / "cluster",
                             ExperimentOptions(engine="dask", scheduler=address, figures=False),
                             progress=kill_one)
        assert killed and killed[0] < len(got) == grid.rows
        _same(got, _run(tmp_path / "serial", items, steps=4000))
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=5)


@pytest.mark.swarm
def test_swarm_points_sit_beside_the_simulator(tmp_path: Path) -> None:
    t = _run(tmp_path / "sw", ["trigger.alpha=0.25,2"], steps=300, swarm=1, swarm_time_scale=2.0)
    swarm = [r for r in t if r["swarm_run_dir"]]
    assert len(swarm) == 1
    r = swarm[0]
    assert r["swarm_matches_reference"] in (0, 1)
    if not r["swarm_deadline_misses"]:
        assert r["swarm_events_equal"] == 1 and r["swarm_total_events"] == r["total_events"]
    else:
        assert r["swarm_matches_replay"] in (0, 1, None)
    assert (Path(r["swarm_run_dir"]) / "report.json").is_file()
    assert math.isfinite(float(r["total_events"]))
    shutil.rmtree(tmp_path / "sw", ignore_errors=True)
