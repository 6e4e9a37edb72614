"""The whole swarm runtime on the in-memory network, in virtual time: the real runner and agent
lifecycles (ready, start, steps, events, abort, trace collection) with no Zenoh and no waiting.

Every test here runs thousands of agent-steps in well under a second of wall time.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest
from swarmkit import example3_problem, reference

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.inprocess import TaskLauncher, run_in_process, run_in_process_async
from etswarm.agents.runner.runner import RunConfig, SwarmError
from etswarm.agents.runtime.clock import LoopClock, VirtualTimeLoop
from etswarm.agents.runtime.options import EXIT_ABORTED, EXIT_OK, AgentOptions
from etswarm.agents.runtime.process import run_agent_over
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.wire.control import control_tag
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import StartMessage, StopMessage, decode
from etswarm.scenarios.report.build import build_report

STEPS = 1200  # Example 3: followers 1, 2 fire at 578, followers 3, 4 at 1155
KEY = bytes(range(32))  # the scripted runner's control key


def _ctl(runner, msg) -> None:
    """Publish a control message as the run's runner does: with its tag."""
    payload = msg.encode()
    runner.publisher(key("r", "ctl")).put(payload, control_tag(KEY, "r", payload))


def _run(problem, tmp_path, **kw):
    return run_in_process(problem, RunConfig(time_scale=1.0, ready_timeout=5.0),
                          out=tmp_path / "run", **kw)


def test_whole_lifecycle_matches_the_reference(tmp_path):
    problem = example3_problem(STEPS)
    run = _run(problem, tmp_path, delay=lambda k, p: 0.2e-3)
    ref = reference(problem, STEPS)
    assert sorted(run.traces) == [0, 1, 2, 3, 4]
    assert all(t["meta"]["completed"] and t["meta"]["steps_done"] == STEPS
               for t in run.traces.values())
    for i, ev in enumerate(ref.event_steps, start=1):
        assert run.traces[i]["tx_step"].tolist() == ev.tolist()
        np.testing.assert_allclose(run.traces[i]["eta"][-1], ref.eta[i - 1], rtol=0, atol=1e-12)
    assert run.exit_codes == {i: EXIT_OK for i in range(5)}
    # the runner heard every event broadcast, the t0 ones included
    assert sorted((r[1], r[2]) for r in run.wire) == sorted(
        (i, int(k)) for i, ev in enumerate(ref.event_steps, start=1) for k in ev)
    report = build_report(run)[0].to_json()
    assert report["matches_reference"] is True and report["deadline_misses"] == 0
    assert report["total_events"] == 4
    # the run directory holds the plan and every trace, written by the agents and the runner
    d = RunDirectory(run.run_dir)
    assert d.load_problem().digest == problem.digest
    assert sorted(d.load_traces()) == [0, 1, 2, 3, 4]


def test_late_broadcasts_are_counted_as_misses(tmp_path):
    def delay(k: str, payload: bytes) -> float:           # follower 1's broadcasts: 2.5 steps
        return 2.5e-3 if k.endswith("/obs/1/eta") else 0.0

    run = _run(example3_problem(700), tmp_path, delay=delay)
    report = build_report(run)[0].to_json()
    # step 578's, at follower 2; its t0 broadcast is made in the pre-roll (agents.steps), 5
    # steps ahead, so it arrives 2.5 steps early instead of 2.5 steps late
    assert report["broadcasts"]["deadline_misses_events"] == 1
    assert report["matches_reference"] is False                      # a late event matters


def test_late_t0_broadcasts_change_nothing(tmp_path):
    # the t0 burst: every follower broadcasts at once (made in the pre-roll, 5 steps ahead),
    # and here every t0 message (and leader sample) arrives 7.5 steps after it was sent: 2.5
    # steps late. The predictors hold the plan's t0 values already, so the run still matches the
    # simulator event for event; the misses are counted.
    def delay(k: str, payload: bytes) -> float:
        data = "/obs/" in k and decode(payload)
        return 7.5e-3 if data and data.step == 0 else 0.0        # type: ignore[union-attr]

    run = _run(example3_problem(STEPS), tmp_path, delay=delay)
    report = build_report(run)[0].to_json()
    assert report["broadcasts"]["deadline_misses_events"] > 0
    assert report["matches_reference"] is True, report["first_difference"]


def test_a_dying_agent_is_noticed_and_the_rest_carries_on(tmp_path):
    async def main():
        def kill_later(launcher: TaskLauncher) -> None:
            loop = asyncio.get_running_loop()
            loop.call_later(1.0, launcher.kill, 3)   # virtual time: ~0.5 s into the run

        return await run_in_process_async(example3_problem(5000),
                                          RunConfig(ready_timeout=5.0), out=tmp_path / "run",
                                          on_launch=kill_later)

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    assert [(x["agent"], x["planned"]) for x in run.incidents] == [(3, False)]
    died = run.traces[3]["meta"]["steps_done"]
    assert 0 < died < 5000 and not run.traces[3]["meta"]["completed"]
    for i in (0, 1, 2, 4):                          # everybody else ran to the end
        assert run.traces[i]["meta"]["completed"] and run.traces[i]["meta"]["steps_done"] == 5000
    report = build_report(run)[0].to_json()
    assert report["dead_agents"] == [3] and report["partial"] is None
    # the reference has follower 3 die where it was last known to be: the rest matches
    assert report["matches_reference"] is True, report["first_difference"]


def test_missing_agents_are_named(tmp_path):
    cfg = RunConfig(ready_timeout=2.0, remote=(3, 4))
    with pytest.raises(SwarmError, match=r"missing 2, 3, 4 \(never joined: 3, 4; joined but "
                                         r"not ready: 2 \(waits for 3, 4\)\)"):
        run_in_process(example3_problem(100), cfg, out=tmp_path / "run")


def _lone_agent(problem, script, agent_id=1):
    """Agent ``agent_id`` alone on a memory network with a scripted runner; its exit code and
    what it published."""
    async def main():
        net = MemoryNetwork(asyncio.get_running_loop())
        runner = net.session("runner")
        runner.token(key("r", "alive", "runner"))
        for j in problem.out_neighbours(agent_id):   # its listeners are "there"
            runner.token(key("r", "alive", j))
        agent = net.session("agent")
        task = asyncio.ensure_future(run_agent_over(
            problem, AgentOptions(agent_id=agent_id, run_id="r", ready_timeout=2.0,
                                  control_key=KEY),
            agent, LoopClock()))
        await script(net, runner)
        code = await asyncio.wait_for(task, 60.0)
        agent.close()
        return code, net.sent

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        return r.run(main())


def test_stop_before_start_aborts_the_agent():
    async def script(net, runner):
        await asyncio.sleep(1.0)
        _ctl(runner, StopMessage(1))

    code, sent = _lone_agent(example3_problem(100), script)
    assert code == EXIT_ABORTED
    assert not any("/obs/" in k for k, _ in sent)                # never started: never sent


def test_runner_gone_mid_run_aborts_the_agent():
    problem = example3_problem(10_000)

    async def script(net, runner):
        await asyncio.sleep(0.5)
        now = round(asyncio.get_running_loop().time() * 1e9)
        _ctl(runner, StartMessage(now + 10**8, problem.steps, 1e6, 1.0, problem.digest))
        await asyncio.sleep(1.0)                                 # ~900 steps in
        runner.close()                                           # its liveliness vanishes

    code, sent = _lone_agent(problem, script)
    assert code == EXIT_ABORTED
    assert sum(1 for k, _ in sent if k.endswith("/obs/1/eta")) >= 1   # it ran, then stopped


def test_wrong_digest_is_refused():
    problem = example3_problem(100)

    async def script(net, runner):
        await asyncio.sleep(0.5)
        now = round(asyncio.get_running_loop().time() * 1e9)
        _ctl(runner, StartMessage(now + 10**8, 100, 1e6, 1.0, problem.digest ^ 1))

    code, _ = _lone_agent(problem, script)
    assert code == 1                                             # EXIT_FAILED: not my scenario
