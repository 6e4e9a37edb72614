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


def test_etswarm_report_does_not_call_an_in_process_run_processes(in_process_run, capsys):
    _, out = in_process_run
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
