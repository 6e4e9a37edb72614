"""The Python API at first contact (issue 14): ``etswarm.run(..., in_process=True)`` writes the run
directory and ``report.json`` ``etswarm run`` writes, labelled in-process, and returns its report
and verdict; the names the docstrings use are exported; results print short."""

from __future__ import annotations

from pathlib import Path

import pytest
from rich.console import Console

import etswarm
from etswarm.scenarios.commands.cli import main

STEPS = 600


@pytest.fixture(scope="module")
def problem():
    return etswarm.load("paper-example-3", steps=STEPS)


@pytest.fixture(scope="module")
def in_process_run(problem, tmp_path_factory):
    out = tmp_path_factory.mktemp("api") / "run"
    return etswarm.run(problem, out=out, in_process=True, figure=False), out


def test_an_in_process_run_writes_the_report_of_a_run_labelled_in_process(in_process_run):
    s, out = in_process_run
    assert s.report is not None and s.verdict == "exact" == s.report.verdict
    assert s.write_errors == []
    for name in ("plan.npz", "report.json", "events.csv", "error.csv", "wire.csv"):
        assert (out / name).is_file(), name
    rec = etswarm.open_run(out)
    assert rec.report is not None
    assert rec.report["run"]["mode"] == "in-process" and rec.report["run"]["virtual_time"] is True
    assert rec.report["verdict"] == "exact" and rec.report["steps"] == STEPS


def test_etswarm_report_does_not_call_an_in_process_run_processes(in_process_run, capsys,
                                                                  monkeypatch):
    _, out = in_process_run
    monkeypatch.setenv("COLUMNS", "200")        # a row of the table on one line, not wrapped
    assert main(["report", str(out)]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "agents (processes)" not in text and "agents (in process)" in text
    assert "ms of virtual time per step" in text


def test_a_process_report_still_says_processes():
    """The label of a report of real processes, and of one that does not know (rebuilt)."""
    import json

    from report_golden import GOLDEN

    from etswarm.scenarios.report.model import SwarmReport
    from etswarm.scenarios.report.render import render_report

    js = json.loads((GOLDEN / "report-cli-run.json").read_text())
    js["run"]["mode"], js["run"]["virtual_time"] = "processes", False
    console = Console(width=200, record=True, color_system=None)
    console.print(render_report(SwarmReport.from_json(js)))
    text = console.export_text()
    assert "agents (processes)" in text and "virtual" not in text
    del js["run"]["mode"], js["run"]["virtual_time"]
    assert "mode" not in SwarmReport.from_json(js).to_json()["run"]   # not known: not said


def test_refusal_error_is_exported_and_raised(problem):
    assert "RefusalError" in etswarm.__all__
    with pytest.raises(etswarm.RefusalError, match="mu"):
        etswarm.simulate(etswarm.load("paper-example-3", mu=1e6, steps=10))
    assert issubclass(etswarm.RefusalError, ValueError)


def test_results_print_short(problem, in_process_run):
    s, out = in_process_run
    r = etswarm.simulate(problem)
    a = etswarm.analyze(problem)
    rec = etswarm.open_run(out)
    for obj in (problem, problem.topology, r, a, s, rec, etswarm.check_bound(problem, r),
                a.bound, a.sampling, s.report, problem.spectra):
        text = repr(obj)
        assert len(text) < 400, (type(obj).__name__, len(text))
        assert " object at 0x" not in text and "array(" not in text, text
        assert "Problem(name=" not in text or obj is problem, text
    assert repr(problem).startswith("Problem('paper-example-3'")
    assert "N=4" in repr(problem) and "n=2" in repr(problem) and "steps=600" in repr(problem)
    assert repr(problem.topology) == "Topology(N=4, edges=7, leader_links=2)"
    assert "total_events=" in repr(r) and "steps=600" in repr(r)
    assert "feasible=True" in repr(a) and "mu_optimal=" in repr(a)
    assert repr(s).startswith("SwarmRun('paper-example-3', in-process, virtual time, agents=5")
    assert "verdict='exact'" in repr(s) and "verdict='exact'" in repr(rec)
    assert Path(str(out)).name in repr(rec)


# --------------------------------------------------------------------------- sweep
def test_a_sweep_is_typed_and_has_the_points_asked(capsys):
    """n = 500 gave 500 values of h but said 4096 (the internal grid's size, at least 4096,
    reported as the sweep's): now ``points`` is n, and the grid is named as the internal one."""
    s = etswarm.sweep(etswarm.load("paper-example-3"), 1e-4, 0.1, 500)
    assert isinstance(s, etswarm.Sweep) and not isinstance(s, dict)
    assert s.points == len(s) == 500 == s.h.size == s.feasible.size == s.mu_optimal.size
    assert s.h[0] == 1e-4 and s.h[-1] == 0.1 and s.intervals == [(1e-4, 0.1)]
    assert s.grid_points == 4096 and s.to_dict()["points"] == 500
    assert "points=500" in repr(s) and len(repr(s)) < 300
    from etswarm.protocol.theory.sweep import sweep_periods

    ps = repr(sweep_periods(etswarm.load("paper-example-3").spectra, 1e-4, 0.1, 500))
    assert ps.startswith("PeriodSweep(points=500") and "array(" not in ps
    assert main(["analyze", "paper-example-3", "--sweep", "1e-4:0.1:500", "--json"]) == 0
    import json

    js = json.loads(capsys.readouterr().out)
    assert js["points"] == 500 == len(js["h"]) and js["grid_points"] == 4096
    assert main(["analyze", "paper-example-3", "--sweep", "1e-4:0.1:500"]) == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "of the 500 points asked" in text and "% of the grid" not in text
    assert text.count("4096") == 1 and "internal grid of 4096 points" in text


# --------------------------------------------------------------------------- tables
def test_tables_of_a_simulation(problem):
    r = etswarm.simulate(problem)
    ev, ie, err = r.events_table(), r.inter_event_table(), r.error_table()
    assert len(ev) == sum(len(e) for e in r.event_steps)
    assert len(ie) == r.total_events
    assert ie["steps"].tolist() == [int(x) for i in range(1, 5) for x in r.inter_event_steps(i)]
    assert len(err) == STEPS + 1 and list(err.columns)[:3] == ["step", "t", "e1"]
    assert ev.to_csv().splitlines()[0] == "follower,l,step,t,inter_event_steps"
    assert "Table('events'" in repr(ev)


def test_tables_to_pandas(problem):
    pd = pytest.importorskip("pandas")
    r = etswarm.simulate(problem)
    df = r.events_table().to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns)[:3] == ["follower", "l", "step"]
    assert len(r.error_table().to_pandas()) == STEPS + 1
    assert len(r.inter_event_table().to_pandas()) == r.total_events
    sw = etswarm.sweep(problem, 1e-4, 0.01, 50).to_pandas()
    assert len(sw) == 50 and "mu_optimal" in sw.columns


def test_tables_of_a_run_match_the_simulation(problem, in_process_run):
    _, out = in_process_run
    rec, r = etswarm.open_run(out), etswarm.simulate(problem)
    assert rec.events_table()["step"].tolist() == r.events_table()["step"].tolist()
    assert rec.inter_event_table()["steps"].tolist() == r.inter_event_table()["steps"].tolist()
    import numpy as np

    np.testing.assert_allclose(rec.error_table()["e1"], r.error_table()["e1"], rtol=1e-9,
                               atol=1e-12)
    pd = pytest.importorskip("pandas")
    assert isinstance(rec.events_table().to_pandas(), pd.DataFrame)


def test_to_pandas_without_pandas_says_how_to_get_it(problem, monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "pandas", None)        # as if it were not installed
    with pytest.raises(ImportError, match="pip install pandas"):
        etswarm.simulate(problem).events_table().to_pandas()
