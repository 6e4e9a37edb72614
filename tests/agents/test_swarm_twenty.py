"""20 followers on a random digraph as 21 processes on localhost; the report checks the bound."""

import pytest
from swarmkit import random_scenario_toml

from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runner.swarm import run_swarm
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import parse_scenario
from etswarm.scenarios.report.build import build_report, write_run_files

#: every test here starts processes or real Zenoh sessions
pytestmark = [pytest.mark.swarm, pytest.mark.slow]

STEPS = 250
TIME_SCALE = 20  # 20 ms per step: the t0 burst of 21 processes on 2 cores fits


@pytest.fixture(scope="module")
def twenty(tmp_path_factory):
    sc = parse_scenario(random_scenario_toml(20, seed=7, steps=STEPS))
    out = tmp_path_factory.mktemp("twenty") / "run"
    run = run_swarm(Problem.from_scenario(sc), RunConfig(time_scale=TIME_SCALE, out=out,
                                                         ready_timeout=60))
    rep, bound = build_report(run)
    write_run_files(run, rep, bound)
    report = rep.to_json()
    return run, report


def test_all_agents_ran(twenty):
    run, report = twenty
    assert report["agents"] == 21 and sorted(run.traces) == list(range(21))
    assert all(t["meta"]["completed"] for t in run.traces.values())
    assert all(rc == 0 for rc in run.exit_codes.values()), run.exit_codes


def test_report_shows_the_bound_check(twenty):
    run, report = twenty
    assert report["bound_applicable"] is True
    assert report["bound_checked"] == report["total_events"] > 0
    assert report["bound_violations"] == 0
    assert len(report["per_follower"]) == 20
    assert all("min_margin" in f for f in report["per_follower"])
    assert (run.run_dir / "events.csv").read_text().count("\n") == \
        report["total_events"] + 20 + 1


def test_matches_reference_or_the_replay_of_its_late_messages(twenty):
    run, report = twenty
    if report["deadline_misses"]:      # a loaded machine: late messages, as they came
        assert report["matches_replay"] is True, report["replay_first_difference"]
    else:
        assert report["matches_reference"] is True, report["first_difference"]
