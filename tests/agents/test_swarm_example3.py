"""Example 3 as a real swarm of 5 processes over Zenoh, checked event-for-event (CLI, --json)."""

import json
import subprocess
import sys

import numpy as np
import pytest
from swarmkit import ROOT, assert_exact_or_explained, example3_problem, reference

#: every test here starts processes or real Zenoh sessions
pytestmark = [pytest.mark.swarm, pytest.mark.slow]

STEPS = 1200          # events: followers 1, 2 at step 578, followers 3, 4 at 1155
TIME_SCALE = 8        # 8 ms of wall time per step: ~10 s
CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"
SIMULATE_KEYS = {"steps", "events", "total_events", "periodic_broadcasts", "gamma", "beta",
                 "s_star", "bound_violations", "min_inter_event_steps", "final_error"}


@pytest.fixture(scope="module")
def swarm_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("ex3") / "run"
    proc = subprocess.run(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", str(STEPS),
         "--time-scale", str(TIME_SCALE), "--json", "--out", str(out)],
        capture_output=True, text=True, cwd=ROOT, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout), out


def test_report_keys(swarm_run):
    report, _ = swarm_run
    assert SIMULATE_KEYS | {"deadline_misses", "latency_us", "agents", "matches_reference"} \
        <= set(report)
    assert set(report["latency_us"]) >= {"p50", "p99"}
    assert report["agents"] == 5 and report["steps"] == STEPS
    assert report["periodic_broadcasts"] == 4 * STEPS


def test_matches_reference_event_for_event(swarm_run):
    report, out = swarm_run
    # a late leader sample changes nothing (v's prediction is exact); a late event does, and a
    # loaded machine may deliver one late: then the replay of what the agents received must
    # explain the run, and the event-for-event check against the simulator does not apply
    assert_exact_or_explained(report)
    if report["broadcasts"]["deadline_misses_events"]:
        return
    assert report["matches_reference"] is True, report["first_difference"]
    assert report["first_difference"] is None
    ref = reference(example3_problem(STEPS), STEPS)
    assert report["events"] == {str(i + 1): len(e) - 1 for i, e in enumerate(ref.event_steps)}
    assert report["total_events"] == 4
    for i, ev in enumerate(ref.event_steps, start=1):
        with np.load(out / "agents" / f"agent-{i}.npz") as z:
            assert z["tx_step"].tolist() == ev.tolist()
            np.testing.assert_allclose(z["eta"][-1], ref.eta[i - 1], rtol=0, atol=1e-9)


def test_run_directory(swarm_run):
    report, out = swarm_run
    for name in ("scenario.toml", "plan.npz", "report.json", "events.csv", "error.csv",
                 "wire.csv"):
        assert (out / name).is_file(), name
    written = json.loads((out / "report.json").read_text())     # the report it printed
    assert (written["verdict"], written["matches_reference"]) == \
        (report["verdict"], report["matches_reference"])
    ev = np.genfromtxt(out / "events.csv", delimiter=",", names=True)
    assert len(ev) == 4 + 4 and set(ev["follower"].astype(int)) == {1, 2, 3, 4}
    err = np.genfromtxt(out / "error.csv", delimiter=",", names=True)
    assert len(err) == STEPS + 1
    last = max(err[f"e{i}"][-1] for i in range(1, 5))
    assert last == pytest.approx(report["final_error"], rel=1e-9)
    with np.load(out / "agents" / "agent-0.npz") as z:
        assert str(z["role"]) == "leader" and z["v"].shape == (STEPS + 1, 2)


def test_bound_and_measures_reported(swarm_run):
    report, _ = swarm_run
    assert report["bound_applicable"] and report["bound_checked"] == 4
    assert report["bound_violations"] == 0
    assert report["s_star"] == pytest.approx(4.597, abs=0.01)
    assert report["latency_us"]["p50"] > 0 and report["latency_us"]["count"] > STEPS
    assert report["tick_jitter_us"]["p50"] is not None
    assert 0.99 < report["broadcasts"]["saving"] <= 1.0


def test_report_renders(swarm_run):
    from rich.console import Console

    from etswarm.scenarios.report.model import SwarmReport
    from etswarm.scenarios.report.render import render_report

    report, _ = swarm_run
    console = Console(width=110, record=True, color_system=None)
    console.print(render_report(SwarmReport.from_json(report)))
    text = console.export_text()
    assert "matches reference simulator" in text and "yes" in text
    assert "Theorem 3 bound check" in text and "4 intervals, 0 violations" in text
    assert "deadline misses" in text and "tick jitter" in text
