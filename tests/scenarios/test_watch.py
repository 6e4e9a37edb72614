"""``etswarm watch``: a passive watcher sees every event broadcast and leaves the run undisturbed.

In process (virtual time, so two runs are exactly comparable): the report of a run with a
watcher attached equals the report of the same run without one. Over Zenoh: a watcher process
joins a run of separate processes and hears every broadcast the followers sent.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time

import pytest
from swarmkit import ROOT, example3_problem

from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.monitor import join_run
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runner.swarm import free_tcp_port
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.scenarios.commands.watch import watch_summary
from etswarm.scenarios.report.build import build_report

STEPS = 1500
CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _run(tmp_path, name: str, *, watcher: bool):
    problem = example3_problem(STEPS)
    cfg = RunConfig(run_id="watched", ready_timeout=5.0)
    seen = {}

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), delay=lambda k, p: 0.25e-3)
        task = None
        if watcher:
            async def watch():
                monitor, plan, _ = await join_run(net.session("watcher"), "watched", poll=0.01)
                seen["plan_digest"] = plan.digest
                seen["monitor"] = monitor
            task = asyncio.ensure_future(watch())
        run = await run_in_process_async(problem, cfg, out=tmp_path / name, network=net)
        if task is not None:
            await task
        return run

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    return problem, run, seen


def _comparable(report: dict) -> dict:
    return {k: v for k, v in report.items() if k != "run"}


def test_a_watcher_changes_nothing_and_hears_everything(tmp_path):
    problem, alone, _ = _run(tmp_path, "alone", watcher=False)
    _, watched, seen = _run(tmp_path, "watched", watcher=True)
    a = build_report(alone)[0].to_json()
    b = build_report(watched)[0].to_json()
    assert a["matches_reference"] is True
    assert _comparable(a) == _comparable(b)
    assert seen["plan_digest"] == problem.digest
    summary = watch_summary(seen["monitor"], problem.N)
    for i in range(1, problem.N + 1):
        assert summary["events_heard"][str(i)] == watched.traces[i]["tx_step"].tolist()
    assert summary["done"] == {str(i): True for i in range(problem.N + 1)}


@pytest.mark.swarm
def test_a_watcher_process_over_zenoh(tmp_path):
    port = free_tcp_port()
    run_id = f"watch-{port}"
    runner = subprocess.Popen(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", "1200", "--time-scale",
         "4", "--json", "--run-id", run_id, "--listen", f"tcp/127.0.0.1:{port}", "--lead", "2",
         "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    watcher = None
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "run" / "plan.npz").exists():   # the runner is up
            assert runner.poll() is None and time.monotonic() < deadline, runner.stderr.read()
            time.sleep(0.05)
        watcher = subprocess.Popen(
            [sys.executable, "-c", CLI, "watch", "--run-id", run_id, "--connect",
             f"tcp/127.0.0.1:{port}", "--json", "--timeout", "20"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        out, err = runner.communicate(timeout=90)
        assert runner.returncode == 0, err[-3000:]
        report = json.loads(out)
        w_out, w_err = watcher.communicate(timeout=60)
        assert watcher.returncode == 0, w_err[-3000:]
        seen = json.loads(w_out)
    finally:
        for p in (runner, watcher):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(timeout=10)
    # (a late message on a loaded machine makes a legitimate difference; what this test is
    # about is below: the watcher heard every broadcast)
    assert report["matches_reference"] or report["deadline_misses"] > 0, \
        report["first_difference"]
    import numpy as np

    for i in range(1, 5):
        with np.load(tmp_path / "run" / "agents" / f"agent-{i}.npz") as z:
            assert seen["events_heard"][str(i)] == z["tx_step"].tolist(), i
    assert seen["broadcasts_heard"] == report["total_events"] + 4
