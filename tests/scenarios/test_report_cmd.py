"""``etswarm report``: a finished run re-rendered, rebuilt from its traces, two runs compared."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from swarmkit import example3_problem

from etswarm.agents.runner.inprocess import run_in_process
from etswarm.agents.runner.runner import RunConfig
from etswarm.scenarios.commands.cli import main
from etswarm.scenarios.report.build import build_report, write_run_files


def _run(out: Path, delay_ms: float) -> dict:
    run = run_in_process(example3_problem(1200), RunConfig(ready_timeout=5.0), out=out,
                         delay=lambda k, p: delay_ms * 1e-3)
    rep, bound = build_report(run)
    write_run_files(run, rep, bound)
    report = rep.to_json()
    return report


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    base = tmp_path_factory.mktemp("reports")
    return (base / "a", _run(base / "a", 0.2)), (base / "b", _run(base / "b", 1.4))


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_report_re_renders_a_run(runs, capsys):
    (a, report), _ = runs
    assert _json(capsys, ["report", str(a), "--json"]) == json.loads((a / "report.json")
                                                                    .read_text())
    assert main(["report", str(a)]) == 0
    text = capsys.readouterr().out
    assert "matches reference simulator" in text and "Theorem 3 bound check" in text


def test_report_is_rebuilt_from_the_traces(runs, capsys, tmp_path):
    (a, report), _ = runs
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(a, copy)
    (copy / "report.json").unlink()
    rebuilt = _json(capsys, ["report", str(copy), "--json"])
    for k in ("events", "total_events", "bound_violations", "deadline_misses", "latency_us",
              "matches_reference", "final_error"):
        assert rebuilt[k] == report[k], k


def test_two_runs_side_by_side(runs, capsys):
    (a, ra), (b, rb) = runs
    out = _json(capsys, ["report", str(a), str(b), "--json"])
    m = out["measures"]
    assert out["runs"] == [str(a), str(b)]
    assert m["events after t0"] == [ra["total_events"], rb["total_events"],
                                    rb["total_events"] - ra["total_events"]]
    assert m["deadline misses"][:2] == [ra["deadline_misses"], rb["deadline_misses"]]
    assert m["deadline misses"][1] > m["deadline misses"][0]         # 1.4 ms late: misses
    assert m["latency p50 (µs)"][0] == pytest.approx(200.0)
    assert m["matches the simulator"] == [True, rb["matches_reference"], None]
    assert main(["report", str(a), str(b)]) == 0
    assert "B − A" in capsys.readouterr().out


@pytest.mark.parametrize("argv, needle", [
    (["report", "/nonexistent/run"], "no such run directory"),
    (["report", "."], "not a run directory"),
])
def test_bad_run_directory_is_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.count("\n") == 1
