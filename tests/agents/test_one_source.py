"""One source of each fact (issue 12): the step period (``h``, the time scale and the wall
period, :class:`~etswarm.protocol.pacing.Pacing`) as the runner sends it, the agents record it
and the report shows it; and the one check that agent ids name agents of a run
(:func:`~etswarm.protocol.wire.idranges.check_agent_ids`), the same error everywhere."""

from __future__ import annotations

import pytest
from swarmkit import example3_problem

from etswarm.agents.runner.inprocess import run_in_process
from etswarm.agents.runner.runner import RunConfig, SwarmError
from etswarm.protocol.errors import SpecError
from etswarm.protocol.pacing import Pacing
from etswarm.protocol.wire.idranges import check_agent_ids
from etswarm.scenarios.commands.cli import main
from etswarm.scenarios.report.build import build_report


@pytest.mark.parametrize("h, scale", [(1e-3, 1.0), (1e-3, 2.0), (0.2, 0.37), (1e-4, 5.0)])
def test_a_pacing_is_what_its_period_says(h, scale):
    p = Pacing(h, scale)
    assert p.period_ns == h * scale * 1e9 and p.period_ms == pytest.approx(h * scale * 1e3)
    assert Pacing.of_period(h, p.period_ns).time_scale == pytest.approx(scale, rel=1e-15)
    assert p.wall_seconds(1000) == pytest.approx(1000 * h * scale)


def test_the_runner_the_agents_and_the_report_agree_on_the_period(tmp_path):
    problem = example3_problem(200)
    run = run_in_process(problem, RunConfig(time_scale=2.5, ready_timeout=5.0), out=tmp_path)
    pacing = Pacing(problem.h, 2.5)
    assert run.pacing == pacing and run.start.period_ns == pacing.period_ns
    for tr in run.traces.values():
        assert tr["meta"]["time_scale"] == pytest.approx(2.5, rel=1e-15)
        assert tr["meta"]["period_ns"] == pacing.period_ns
    report, _ = build_report(run)
    assert (report.run.time_scale, report.run.period_ms) == (2.5, pacing.period_ms)


def test_one_id_check_and_one_error(capsys, tmp_path):
    msg = ("agents 5-9 do not exist: the scenario has the leader 0 and followers 1..4; give "
           "{field} in 0..4")
    with pytest.raises(SpecError) as exc:
        check_agent_ids([3, 9, 5, 6, 7, 8], 4, field="--remote")
    assert exc.value.message == msg.format(field="--remote")
    for argv, field in ((["run", "paper-example-3", "--remote", "3-9"], "--remote"),
                        (["host", "--ids", "3-9", "paper-example-3"], "--ids")):
        assert main(argv) == 2
        assert capsys.readouterr().err.strip().endswith(msg.format(field=field))
    assert main(["agent", "--id", "9", "paper-example-3"]) == 2
    assert capsys.readouterr().err.strip().endswith(
        "agent 9 does not exist: the scenario has the leader 0 and followers 1..4; give --id "
        "in 0..4")
    with pytest.raises(SwarmError, match="--remote: agents 5-9 do not exist"):
        run_in_process(example3_problem(10), RunConfig(remote=(5, 6, 7, 8, 9)),
                       out=tmp_path / "run")
