"""The swarm report's verdict (issue 14): one word a script can test, one sentence a person can
read, shown in the printed report (never a raw dict) with a hint when late messages made the
difference; and one count of events and broadcasts in every output (issue 14, "one count
everywhere").

Runs in process, in virtual time: 0.2 ms on the wire is on time, 1.4 ms (more than a step of
1 ms) makes messages late; a tampered trace makes a difference no late message explains.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
from rich.console import Console
from swarmkit import example3_problem

from etswarm.agents.runner.inprocess import run_in_process
from etswarm.agents.runner.runner import RunConfig, SwarmRun
from etswarm.scenarios.commands.cli import main
from etswarm.scenarios.report.build import build_report, write_run_files
from etswarm.scenarios.report.model import VERDICTS, SwarmReport
from etswarm.scenarios.report.render import render_report


def _run(out: Path, delay_ms: float, steps: int = 1200) -> SwarmRun:
    return run_in_process(example3_problem(steps), RunConfig(ready_timeout=5.0), out=out,
                          delay=lambda k, p: delay_ms * 1e-3)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[SwarmRun, SwarmReport]]:
    base = tmp_path_factory.mktemp("verdicts")
    out = {}
    for name, delay in (("on time", 0.2), ("late", 1.4)):
        run = _run(base / name.replace(" ", "-"), delay)
        report, bound = build_report(run)
        write_run_files(run, report, bound)
        out[name] = (run, report)
    return out


def _text(report: SwarmReport, width: int = 110) -> str:
    console = Console(width=width, record=True, color_system=None)
    console.print(render_report(report))
    return console.export_text()


def _tampered(run: SwarmRun) -> SwarmRun:
    """Follower 1's first event after t0 one step later in its trace: a difference that no
    late message explains."""
    tr = dict(run.traces[1])
    tx = np.array(tr["tx_step"])
    tx[1] += 1
    tr["tx_step"] = tx
    return dataclasses.replace(run, traces={**run.traces, 1: tr})


def test_a_run_on_time_is_exact(runs):
    _, r = runs["on time"]
    assert r.verdict == "exact" and r.late == 0
    assert r.verdict_reason.startswith("equals the exact simulator (per-agent): the same 4 "
                                       "events after t0 at the same steps")
    assert r.pace_hint() is None
    js = r.to_json()
    assert (js["verdict"], js["verdict_reason"]) == (r.verdict, r.verdict_reason)


def test_late_messages_explained_by_the_replay(runs):
    _, r = runs["late"]
    assert r.verdict == "exact given its late deliveries"
    assert not r.comparison.matches_reference and r.comparison.matches_replay
    # the first difference in words: follower 3's first event, one step late
    assert r.verdict_reason.startswith(
        "differs from the ideal run at follower 3's 1st event (step 1156 in the swarm, 1155 in "
        f"the ideal run) because {r.late} messages came late ("
        f"{r.broadcasts.deadline_misses_events} broadcasts, "
        f"{r.broadcasts.deadline_misses_samples} leader samples); equals the replay of the "
        "deliveries it saw")
    # 1.4 ms per delivery, 1 ms per step: twice the slowest delivery is 2.8 ms, i.e. 3x
    assert r.pace_hint().startswith("run slower: --time-scale 3 (this run: 1, 1 ms per step")


def test_a_difference_without_late_messages_differs(runs):
    run, _ = runs["on time"]
    r, _ = build_report(_tampered(run))
    assert r.verdict == "differs"
    assert r.verdict_reason == ("differs from the exact simulator at follower 1's 1st event "
                                "(step 579 in the swarm, 578 in the ideal run) although no "
                                "message came late")


def test_a_partial_run_or_a_lost_trace_is_not_checked(runs):
    run, _ = runs["on time"]
    r, _ = build_report(dataclasses.replace(run, partial="interrupted"))
    assert r.verdict == "not checked"
    assert r.verdict_reason.startswith("the run is partial (interrupted): only its first 1200 "
                                       "of 1200 steps, those every agent made, were compared; "
                                       "over those it equals the exact simulator")
    r, _ = build_report(dataclasses.replace(run, trace_sources={**run.trace_sources,
                                                                2: "wire"}))
    assert r.verdict == "not checked"
    assert r.verdict_reason.startswith("follower 2 left no trace (rebuilt from the wire: its "
                                       "events only, not its estimates)")


def test_the_printed_report_says_it_in_words(runs):
    _, late = runs["late"]
    text = _text(late)
    assert "{'" not in text and "'what'" not in text          # never a raw Python dict
    assert "first difference: follower 3's 1st event (step 1156 in the swarm, 1155 in the " \
           "ideal run)" in _text(late, width=250)
    flat = " ".join(text.split())
    assert f"verdict: exact given its late deliveries — {late.verdict_reason}" in flat
    assert "hint: run slower: --time-scale 3" in flat
    assert "hint:" not in _text(runs["on time"][1])


def test_report_dir_shows_the_verdict_and_an_old_report_gets_one(runs, capsys, tmp_path):
    run, r = runs["late"]
    assert main(["report", str(run.run_dir), "--json"]) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["verdict"] == "exact given its late deliveries" and js["verdict"] in VERDICTS
    # a report.json written before the verdict existed: the verdict is made from what it holds
    old = {k: v for k, v in js.items() if k not in ("verdict", "verdict_reason")}
    (tmp_path / "report.json").write_text(json.dumps(old))
    (tmp_path / "plan.npz").write_bytes((run.run_dir / "plan.npz").read_bytes())
    assert main(["report", str(tmp_path), "--json"]) == 0
    again = json.loads(capsys.readouterr().out)
    assert (again["verdict"], again["verdict_reason"]) == (js["verdict"], js["verdict_reason"])


# ------------------------------------------------------------------------- one count everywhere
def test_events_count_after_t0_in_every_output(runs, capsys):
    """``events`` (per follower and per_follower) counts after t0; ``events_with_t0`` with it."""
    assert main(["simulate", "paper-example-3", "--steps", "3000", "--json"]) == 0
    sim = json.loads(capsys.readouterr().out)
    for out in (sim, runs["on time"][1].to_json()):
        for row in out["per_follower"]:
            i = str(row["follower"])
            assert row["events"] == out["events"][i] == row["events_after_t0"]
            assert row["events_with_t0"] == out["events_with_t0"][i] == row["events"] + 1
        assert out["total_events"] == sum(out["events"].values())
        assert out["total_events_with_t0"] == out["total_events"] + out["followers"]


def test_plot_broadcasts_counts_as_the_report(runs, tmp_path):
    """The figure's title gives the report's numbers (after t0), and says the t0 ones apart."""
    from etswarm.scenarios.plots.swarm import broadcast_data, draw_broadcasts, open_run

    run, r = runs["on time"]
    fig = draw_broadcasts(broadcast_data(open_run(run.run_dir)))
    title = fig.axes[0].get_title()
    b = r.broadcasts
    assert f"{b.sent} broadcasts after t0 vs {b.periodic} periodic" in title
    assert f"plus {b.initial} at t0" in title
    assert (b.sent_with_t0, b.periodic_with_t0) == (b.sent + b.initial,
                                                    b.periodic + r.followers)
