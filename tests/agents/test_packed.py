"""Packed agent hosts (agents/runtime/host.py, agents/runtime/steps.py, agents/runtime/packed.py): K
agents in one process, one session and one step loop, and the same run as one agent per process.

In memory and virtual time (fast): every trace of a packed run — states, broadcasts, what each
follower applied when — is identical to the unpacked run's, for K = 1, 4 and all in one; an
injected kill in a packed host ends that agent alone (its restart comes back alone), and the
faulty run matches the per-agent reference. Over Zenoh: SIGKILL of one host process takes down
exactly its agents, the report names them and their process, the others finish (100 followers
on a generated random digraph in 4 packed host processes, against the exact simulator: the
acceptance test of ``test_receive_once.py``, which also checks the processes' counters).
"""

from __future__ import annotations

import asyncio
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from netnskit import A_IP, B_IP
from swarmkit import (
    ROOT,
    alive,
    children_of,
    ended,
    example3_problem,
    random_scenario_toml,
    stop_all,
)

from etswarm.agents.runner.inprocess import run_in_process, run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import LoopClock, VirtualTimeLoop
from etswarm.agents.runtime.options import AgentOptions
from etswarm.agents.runtime.packed import EXIT_DUPLICATE, run_agents_over
from etswarm.protocol.faults import AgentKill, FaultPlan, LinkFault
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.scenarios.report.build import build_report

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _random_problem(tmp_path: Path, N: int, seed: int, steps: int) -> Path:
    """A random digraph written out edge by edge (tests/kits/swarmkit.py), h = 1 ms."""
    path = tmp_path / f"random-{N}.toml"
    path.write_text(random_scenario_toml(N, seed, steps=steps))
    return path


def _comparable(trace: dict) -> tuple:
    """What must not depend on the packing: states, broadcasts, receptions (sender, step,
    index, the step that applied it, late), tick lateness (virtual time: all 0)."""
    rx = tuple(map(tuple, np.column_stack([trace[k] for k in (
        "rx_sender", "rx_step", "rx_index", "rx_applied_step", "rx_late")]).tolist())) \
        if "rx_sender" in trace else ()
    states = trace["v" if trace["agent"] == 0 else "eta"]
    return (np.nan_to_num(states, nan=1e300).tobytes(), tuple(trace["tx_step"].tolist()),
            tuple(sorted(rx)), trace["tick_late_ns"].tobytes(), trace["meta"]["steps_done"],
            trace["meta"]["completed"])


@pytest.fixture(scope="module")
def random12(tmp_path_factory) -> Problem:
    path = _random_problem(tmp_path_factory.mktemp("sc"), 12, 7, 240)
    return Problem.from_scenario(load_scenario(path))


@pytest.mark.parametrize("k", [4, 13])
def test_packed_traces_equal_unpacked_in_memory(random12, tmp_path, k):
    delay = lambda key, payload: 0.3e-3  # noqa: E731 - within the step
    one = run_in_process(random12, RunConfig(ready_timeout=5.0), out=tmp_path / "one",
                         delay=delay)
    packed = run_in_process(random12, RunConfig(ready_timeout=5.0, agents_per_process=k),
                            out=tmp_path / "packed", delay=delay)
    assert sorted(one.traces) == sorted(packed.traces) == list(range(13))
    for i in range(13):
        assert _comparable(one.traces[i]) == _comparable(packed.traces[i]), f"agent {i}"
    assert sum(len(t["tx_step"]) for t in packed.traces.values()) > 13
    report = build_report(packed)[0].to_json()
    assert report["matches_reference"] is True and report["deadline_misses"] == 0
    assert sorted(one.exit_codes) == sorted(packed.exit_codes)


@pytest.mark.parametrize("k", [1, 4])
def test_a_packed_hosts_data_publishers_are_batched_a_lone_agents_are_not(random12, tmp_path,
                                                                         k, monkeypatch):
    from etswarm.agents.transport.memory import MemoryTransport

    asked: dict[str, bool] = {}
    publisher = MemoryTransport.publisher

    def recording(self, key, *, realtime=False, reliable=True, batched=False):
        if realtime:
            asked[key] = batched
        return publisher(self, key, realtime=realtime, reliable=reliable, batched=batched)

    monkeypatch.setattr(MemoryTransport, "publisher", recording)
    run = run_in_process(random12, RunConfig(ready_timeout=5.0, agents_per_process=k),
                         out=tmp_path / "run")
    assert build_report(run)[0].to_json()["matches_reference"] is True
    # hosts of k consecutive ids (the last one of 13 % k): batched where the host has others
    alone = {i for i in range(13) if k == 1 or i // k == 12 // k and 13 % k == 1}
    assert len(asked) == 13, asked
    for key_, batched in asked.items():
        who = int(key_.split("/")[-2])
        assert batched == (who not in alone), (key_, batched)


def test_a_kill_in_a_packed_host_ends_that_agent_alone(tmp_path):
    faults = FaultPlan(links=(LinkFault(drop=0.1),), kills=(AgentKill(2, 400, 700),
                                                           AgentKill(3, 900)), seed=4)
    p = dataclasses.replace(example3_problem(1500), faults=faults)
    run = run_in_process(p, RunConfig(ready_timeout=5.0, agents_per_process=5),
                         out=tmp_path / "run")
    report = build_report(run)[0].to_json()
    assert report["matches_reference"] is True, report["first_difference"]
    assert sorted((x["agent"], x["planned"], x["restarted"]) for x in run.incidents) == \
        [(2, True, True), (3, True, False)]
    assert report["dead_agents"] == [3]
    assert all(x["process_agents"] == [0, 1, 2, 3, 4] for x in run.incidents)
    t2, t3 = run.traces[2], run.traces[3]
    assert t2["meta"]["incarnations"] == [{"from": 0, "to": 400}, {"from": 700, "to": None}]
    assert t3["meta"]["killed_at_step"] == 900 and "ckpt_eta" in t3
    for i in (0, 1, 4):             # the others of the host ran to the end
        assert run.traces[i]["meta"]["completed"] and run.traces[i]["meta"]["steps_done"] == 1500


def test_a_host_of_agents_the_runner_runs_itself_refuses(tmp_path):
    """``etswarm host --ids 1-2`` for agents the runner spawned: exit code 2, nothing declared;
    the run goes on."""
    p = example3_problem(300)
    codes: list[int] = []

    async def main():
        def on_launch(launcher):
            async def intruder():
                opts = AgentOptions(agent_id=1, ids=(1, 2), run_id=launcher.run_id,
                                    ready_timeout=5.0, checkpoint_period=0.0)
                t = launcher.network.session("intruder")
                try:
                    codes.append(await run_agents_over(p, opts, t, LoopClock()))
                finally:
                    t.close()

            asyncio.get_running_loop().call_later(0.05, asyncio.ensure_future, intruder())

        return await run_in_process_async(p, RunConfig(ready_timeout=5.0), out=tmp_path / "r",
                                          on_launch=on_launch)

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    assert codes == [EXIT_DUPLICATE]
    report = build_report(run)[0].to_json()
    assert report["matches_reference"] is True and run.incidents == []


def _run_cli(*argv: str, timeout: float = 240.0) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CLI, *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, cwd=ROOT)


def _finish(proc: subprocess.Popen, timeout: float = 240.0) -> tuple[int, dict, str]:
    _, out, err = ended(proc, timeout)
    try:
        report = json.loads(out)
    except json.JSONDecodeError:
        raise AssertionError(f"no report (exit {proc.returncode}): {err.decode()[-2000:]}") \
            from None
    return proc.returncode, report, err.decode()


def _host_pid(runner_pid: int, ids: str, timeout: float = 60.0) -> int:
    """The runner's child that hosts ``ids`` (bounded wait)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for pid in children_of(runner_pid):
            try:
                cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            except OSError:
                continue
            if b"--ids" in cmd and cmd[cmd.index(b"--ids") + 1] == ids.encode():
                return pid
        time.sleep(0.05)
    raise AssertionError(f"no host of {ids} within {timeout} s")


@pytest.mark.swarm
def test_sigkill_of_a_packed_host_takes_down_its_agents_only(tmp_path):
    sc = _random_problem(tmp_path, 23, 5, 1500)
    out = tmp_path / "run"
    runner = _run_cli("run", str(sc), "--agents-per-process", "8", "--time-scale", "2",
                      "--json", "--no-bound", "--out", str(out))
    pids: list[int] = []
    try:
        victim = _host_pid(runner.pid, "8-15")
        pids = children_of(runner.pid)
        log = out / "agents" / "host-8-15.log"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and " running: " not in (
                log.read_text() if log.is_file() else ""):
            time.sleep(0.05)
        time.sleep(0.5)                           # well into the run (3 s of steps)
        os.kill(victim, signal.SIGKILL)
        code, report, err = _finish(runner)
    finally:
        for p in [runner.pid, *pids]:
            if alive(p) and p != runner.pid:
                os.kill(p, signal.SIGKILL)
        if runner.poll() is None:
            runner.kill()
            runner.wait(5)
    assert code == 1                               # agents died that the scenario did not kill
    dead = sorted(x["agent"] for x in report["incidents"])
    assert dead == list(range(8, 16)), report["incidents"]
    assert all(not x["planned"] and x["pid"] == victim and x["process_agents"] == dead
               for x in report["incidents"])
    assert any("SIGKILL" in x["cause"] for x in report["incidents"])
    assert report["dead_agents"] == dead
    traces = {int(p.stem.split("-")[1]) for p in (out / "agents").glob("agent-*.npz")}
    assert traces >= set(range(24)) - set(dead)


@pytest.mark.swarm
@pytest.mark.slow
def test_two_hosts_runner_and_etswarm_host(tmp_path, two_hosts):
    """Host A: the runner and agents 0-10 (2 packed processes); host B: ``etswarm host --ids
    11-20`` (2 packed processes); the report matches the reference."""
    ns_a, ns_b = two_hosts
    sc = _random_problem(tmp_path, 20, 3, 400)
    run_id, port = f"packed-netns-{os.getpid()}", 7448
    runner = subprocess.Popen(
        ["ip", "netns", "exec", ns_a, sys.executable, "-c", CLI, "run", str(sc),
         "--time-scale", "20", "--json", "--no-bound", "--agents-per-process", "6",
         "--listen", f"tcp/{A_IP}:{port}", "--agent-listen", f"tcp/{A_IP}:0",
         "--remote", "11-20", "--run-id", run_id, "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)
    (tmp_path / "b").mkdir()
    host = subprocess.Popen(
        ["ip", "netns", "exec", ns_b, sys.executable, "-c", CLI, "host", str(sc),
         "--ids", "11-20", "--agents-per-process", "5", "--connect", f"tcp/{A_IP}:{port}",
         "--listen", f"tcp/{B_IP}:0", "--run-id", run_id, "--trace-dir", str(tmp_path / "b")],
        stdout=subprocess.DEVNULL, stderr=open(tmp_path / "host.log", "w"),  # noqa: SIM115
        cwd=ROOT)
    try:
        code, report, err = _finish(runner, timeout=120)
        assert host.wait(timeout=30) == 0, (tmp_path / "host.log").read_text()[-2000:]
    finally:
        stop_all([runner, host])
    assert report["agents"] == 21 and report["incidents"] == []
    assert sorted(p.name for p in (tmp_path / "b").glob("host-*.log")) == \
        ["host-11-15.log", "host-16-20.log"]
    assert sorted(p.name for p in (tmp_path / "run" / "agents").glob("host-*.log")) == \
        ["host-0-5.log", "host-6-10.log"]
    assert {f"agent-{i}.npz" for i in range(11, 21)} <= {p.name for p in
                                                         (tmp_path / "b").iterdir()}
    if report["deadline_misses"]:      # a loaded machine: late messages, as they came
        assert report["matches_replay"] is True, report["replay_first_difference"]
    else:
        assert code == 0 and report["matches_reference"] is True, report["first_difference"]
