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


def test_two_runs_side_by_side_say_what_was_run(runs, capsys):
    """Issue 14: the time scale, h and mu of both runs (and how their agents ran), so that a
    difference is read against what differed."""
    (a, ra), (b, rb) = runs
    m = _json(capsys, ["report", str(a), str(b), "--json"])["measures"]
    assert m["h"] == [ra["h"], rb["h"], 0.0] and m["mu"] == [1.5, 1.5, 0.0]
    assert m["time scale"] == [1.0, 1.0, 0.0] and m["ms per step"][:2] == [1.0, 1.0]
    assert m["agents ran as"] == ["in-process", "in-process", None]
    assert main(["report", str(a), str(b)]) == 0
    rows = {line.split("│")[1].strip(): [c.strip() for c in line.split("│")[2:4]]
            for line in capsys.readouterr().out.splitlines() if line.count("│") >= 4}
    assert rows["h"] == ["0.001", "0.001"] and rows["mu"] == ["1.5", "1.5"]
    assert rows["time scale"] == ["1", "1"] and rows["agents ran as"] == ["in-process"] * 2


@pytest.mark.parametrize("argv, needle", [
    (["report", "/nonexistent/run"], "no such run directory"),
    (["report", "."], "not a run directory"),
])
def test_bad_run_directory_is_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err and err.count("\n") == 1
