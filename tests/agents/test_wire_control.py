"""Control messages bound to the run's runner: the key record and its 0600 file, the agent's
``--control-key-file`` (bad input is one line, exit 2), the spawned agents' argv, and trust on
first use from the runner's plan queryable (one key: taken; two different keys: refused; none:
refused with the way out)."""

from __future__ import annotations

import asyncio
import logging
import stat
import subprocess
import sys

import pytest
from swarmkit import LIBRARY, ROOT, example3_problem, reference

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runner.swarm import _agent_argv
from etswarm.agents.runtime.clock import LoopClock, VirtualTimeLoop
from etswarm.agents.runtime.control import (
    ControlKeyError,
    read_control_key_file,
    write_control_key_file,
)
from etswarm.agents.runtime.process import EXIT_FAILED, EXIT_OK, AgentOptions, run_agent_over
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.wire.control import CONTROL_KEY_MARK, ControlKeyRecord, control_tag
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import MessageError, StartMessage, StopMessage

KEY = bytes(range(32))


def test_key_record_round_trip_and_refusals():
    rec = ControlKeyRecord("run-1", KEY, 0xABC)
    assert ControlKeyRecord.decode(rec.encode()) == rec
    assert ControlKeyRecord.decode(ControlKeyRecord("r", KEY).encode()).digest is None
    for bad in ("", "etswarm-control-key-1 run=r digest=- key=00", "hello\n",
                rec.encode().replace("run-1", "a/b"), b"\xff\xfe"):
        with pytest.raises(MessageError):
            ControlKeyRecord.decode(bad)
    with pytest.raises(MessageError, match="32 bytes"):
        ControlKeyRecord("r", b"short")


def test_key_file_is_private_and_checked(tmp_path, caplog):
    path = write_control_key_file(tmp_path / "control.key", ControlKeyRecord("r1", KEY, 7))
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    assert read_control_key_file(path, "r1", 7) == KEY
    with pytest.raises(ControlKeyError, match="key of run 'r1', not of --run-id 'r2'"):
        read_control_key_file(path, "r2", 7)
    with pytest.raises(ControlKeyError, match="for plan 0000000000000007"):
        read_control_key_file(path, "r1", 8)
    with pytest.raises(ControlKeyError, match="cannot read it"):
        read_control_key_file(tmp_path / "missing.key", "r1", 7)
    (tmp_path / "junk.key").write_text("junk")
    with pytest.raises(ControlKeyError, match="not an etswarm control key record"):
        read_control_key_file(tmp_path / "junk.key", "r1", 7)
    path.chmod(0o644)
    with caplog.at_level(logging.WARNING):
        assert read_control_key_file(path, "r1", 7) == KEY
    assert "chmod 600" in caplog.text


@pytest.mark.swarm
def test_agent_cli_refuses_a_bad_key_file_in_one_line(tmp_path):
    (tmp_path / "k").write_text("not a key\n")
    proc = subprocess.run(
        [sys.executable, "-m", "etswarm.agents", str(LIBRARY / "paper-example-3.toml"), "--id",
         "1", "--run-id", "r1", "--control-key-file", str(tmp_path / "k")],
        capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("etswarm: error: --control-key-file "), lines
    assert "Traceback" not in proc.stderr


def test_spawned_agents_get_the_key_file_by_path(tmp_path):
    d = RunDirectory(tmp_path / "run")
    argv = _agent_argv(RunConfig(), d, "r1", 2, "tcp/127.0.0.1:1", False)
    i = argv.index("--control-key-file")
    assert argv[i + 1] == str(d.path / "control.key")
    assert not any(KEY.hex() in a for a in argv)          # the secret itself is never an arg


# -- trust on first use ----------------------------------------------------------------------
def _lone_agent(problem, servers, *, start=True):
    """Agent 1 without a key on a memory network with a scripted runner whose plan queryable
    serves the records in ``servers[0]`` (and a second session serving ``servers[1:]``)."""
    async def main():
        net = MemoryNetwork(asyncio.get_running_loop())
        runner = net.session("runner")
        sessions = [runner] + [net.session(f"other-{j}") for j in range(1, len(servers))]
        for s, recs in zip(sessions, servers, strict=True):
            def answer(q, recs=recs):
                for rec in recs:
                    q.reply(key("r", "plan"), rec.encode().encode(), CONTROL_KEY_MARK)
                q.drop()
            s.queryable(key("r", "plan"), answer)
        runner.token(key("r", "alive", "runner"))
        for j in problem.out_neighbours(1):
            runner.token(key("r", "alive", j))
        agent = net.session("agent")
        task = asyncio.ensure_future(run_agent_over(
            problem, AgentOptions(agent_id=1, run_id="r", ready_timeout=2.0,
                                  linger_timeout=1.0), agent, LoopClock()))
        await asyncio.sleep(0.5)
        if start:
            now = round(asyncio.get_running_loop().time() * 1e9)
            ctl = runner.publisher(key("r", "ctl"))
            for msg in (StartMessage(now + 10**7, problem.steps, 1e6, 1.0, problem.digest),):
                p = msg.encode()
                ctl.put(p, control_tag(KEY, "r", p))
            await asyncio.sleep(0.5)
            p = StopMessage(0).encode()
            ctl.put(p, control_tag(KEY, "r", p))
        code = await asyncio.wait_for(task, 30.0)
        agent.close()
        return code, net.sent

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        return r.run(main())


def test_a_remote_agent_takes_the_key_the_runner_serves(caplog):
    problem = example3_problem(100)
    with caplog.at_level(logging.INFO):
        code, sent = _lone_agent(problem, [[ControlKeyRecord("r", KEY, problem.digest)]])
    assert code == EXIT_OK
    assert "trust on first use" in caplog.text
    assert any(k.endswith("/obs/1/eta") for k, _ in sent)


def test_a_remote_agent_refuses_two_different_keys(caplog):
    problem = example3_problem(100)
    recs = [[ControlKeyRecord("r", KEY, problem.digest)],
            [ControlKeyRecord("r", bytes(32), problem.digest)]]
    code, sent = _lone_agent(problem, recs, start=False)
    assert code == EXIT_FAILED
    assert "2 sessions serve different control keys" in caplog.text
    assert not any("/obs/" in k for k, _ in sent)


def test_a_remote_agent_ignores_keys_of_other_runs_and_plans(caplog):
    problem = example3_problem(100)
    recs = [[ControlKeyRecord("other", KEY, problem.digest),
             ControlKeyRecord("r", KEY, problem.digest ^ 1)]]
    code, _ = _lone_agent(problem, recs, start=False)
    assert code == EXIT_FAILED
    assert "serves no control key" in caplog.text and "--control-key-file" in caplog.text


def test_in_process_remote_agent_joins_by_trust_on_first_use(tmp_path):
    """The real runner with ``remote=(3,)`` serves the key with the plan; agent 3, started
    without one, fetches it and the run matches the reference."""
    problem = example3_problem(600)

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), delay=lambda k, p: 1e-4)
        opts = AgentOptions(agent_id=3, run_id="tofu", ready_timeout=10.0)
        remote = asyncio.ensure_future(run_agent_over(problem, opts, net.session("remote-3"),
                                                      LoopClock()))
        run = await run_in_process_async(problem, RunConfig(run_id="tofu", ready_timeout=5.0,
                                                            remote=(3,)),
                                         out=tmp_path / "run", network=net)
        return run, await remote

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run, code = r.run(main())
    assert code == EXIT_OK
    ref = reference(problem, 600)
    for i, ev in enumerate(ref.event_steps, start=1):
        assert run.traces[i]["tx_step"].tolist() == ev.tolist()
    assert all(t["meta"]["invalid"] == 0 for t in run.traces.values())
