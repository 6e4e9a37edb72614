"""No process is left behind: killing the runner mid-run takes every agent with it, and the run
directory stays readable: every agent's trace says how far it got, and the report (written by
the runner on SIGINT/SIGTERM, rebuilt by ``etswarm report`` after SIGKILL) is marked partial."""

import json
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from swarmkit import ROOT, alive, children_of

from etswarm.agents.records.trace import load_trace

#: every test here starts processes or real Zenoh sessions
pytestmark = pytest.mark.swarm

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _start_runner(out, *extra):
    return subprocess.Popen(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", "100000",
         "--time-scale", "1", "--json", "--out", str(out), *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, cwd=ROOT)


def _wait_running(runner, out, n_agents=5, timeout=60.0):
    """Bounded wait until every agent's log says it is running its steps."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert runner.poll() is None, runner.stderr.read().decode()[-2000:]
        logs = [out / "agents" / f"agent-{i}.log" for i in range(n_agents)]
        if all(p.is_file() and " running: " in p.read_text() for p in logs):
            return children_of(runner.pid)
        time.sleep(0.05)
    raise AssertionError("agents did not start running in time")


def _wait_checkpoints(out, n_agents=5, timeout=30.0):
    """Bounded wait until every agent has journalled its trace once (agents/records/journal.py)."""
    deadline = time.monotonic() + timeout
    paths = [out / "agents" / f"agent-{i}.npz.journal" for i in range(n_agents)]
    while time.monotonic() < deadline and not all(p.is_file() for p in paths):
        time.sleep(0.05)
    assert all(p.is_file() for p in paths), "no checkpoint within 30 s"


def _wait_gone(pids, timeout=15.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.05)
    return [p for p in pids if alive(p)]


def _cleanup(runner, pids):
    for p in [runner.pid, *pids]:
        if alive(p):
            try:
                import os
                os.kill(p, signal.SIGKILL)
            except ProcessLookupError:
                pass
    runner.wait(timeout=10)
    runner.stdout.close()
    runner.stderr.close()


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM, signal.SIGINT])
def test_killing_the_runner_leaves_no_agent(tmp_path, sig):
    out = tmp_path / "run"
    runner = _start_runner(out)
    pids: list[int] = []
    try:
        pids = _wait_running(runner, out)
        assert len(pids) == 5
        _wait_checkpoints(out)      # the agents' periodic checkpoints: some steps were made
        runner.send_signal(sig)
        rc = runner.wait(timeout=20)
        assert _wait_gone(pids) == [], "agents survived the runner"
        if sig != signal.SIGKILL:
            assert rc == 130, runner.stderr.read().decode()[-2000:]
            # the agents were stopped cleanly and wrote their (partial) traces
            for i in range(5):
                text = (out / "agents" / f"agent-{i}.log").read_text()
                assert "Traceback" not in text, text[-2000:]
        done = []
        for i in range(5):  # also after kill -9 of the runner: SIGTERM by PR_SET_PDEATHSIG
            tr = load_trace(out / "agents" / f"agent-{i}.npz")
            assert not tr["meta"]["completed"] and tr["meta"]["steps"] == 100000
            done.append(tr["meta"]["steps_done"])
            states = tr["v"] if i == 0 else tr["eta"]
            assert np.all(np.isfinite(states[:done[-1] + 1]))     # steps_done is where it got
            assert np.all(np.isnan(states[done[-1] + 1:]))
        if sig == signal.SIGKILL:   # no report: `etswarm report` rebuilds it from the traces
            assert not (out / "report.json").exists()
            rebuilt = subprocess.run([sys.executable, "-c", CLI, "report", str(out), "--json"],
                                     capture_output=True, text=True, cwd=ROOT, timeout=120)
            assert rebuilt.returncode == 0, rebuilt.stderr[-2000:]
            assert "rebuilt from the agents' traces" in rebuilt.stderr
            report = json.loads(rebuilt.stdout)
        else:                       # the runner wrote the report of what was done
            report = json.loads((out / "report.json").read_text())
        assert report["partial"] and report["compared_steps"] == min(done)
        assert json.loads((out / "report.json").read_text())["partial"] == report["partial"]
    finally:
        _cleanup(runner, pids)
