"""Faults in a real swarm (processes over Zenoh on loopback): a follower killed from outside
(SIGKILL) and one frozen (SIGSTOP) are noticed, the others run to the end and the report covers
all of them; a follower killed by the scenario is restarted, rejoins and the run still matches
the per-agent reference with the same faults."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from swarmkit import ROOT, alive, ended

from etswarm.agents.records.journal import read_journal
from etswarm.agents.records.trace import load_trace

#: every test here starts processes or real Zenoh sessions
pytestmark = [pytest.mark.swarm, pytest.mark.slow]

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _run(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", CLI, "run", "paper-example-3", "--json",
                             "--out", str(out), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _agent_pid(out: Path, i: int, runner: subprocess.Popen[str], timeout: float = 60.0) -> int:
    """Agent ``i``'s PID, from its first checkpoint (bounded wait: some steps were made)."""
    path = out / "agents" / f"agent-{i}.npz.journal"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert runner.poll() is None, runner.communicate()[1][-2000:]
        if path.is_file():
            try:
                return int(read_journal(path)["meta"]["pid"])
            except (OSError, ValueError, KeyError):
                pass        # being replaced right now: try again
        time.sleep(0.05)
    raise AssertionError(f"no checkpoint of agent {i} within {timeout} s")


def _finish(runner: subprocess.Popen[str], timeout: float = 120.0) -> tuple[int, str, str]:
    return ended(runner, timeout)


def test_killed_and_frozen_followers_are_noticed_and_the_rest_carries_on(tmp_path):
    out = tmp_path / "run"
    runner = _run(out, "--steps", "8000", "--time-scale", "1")
    frozen = None
    try:
        killed = _agent_pid(out, 3, runner)
        frozen = _agent_pid(out, 4, runner)
        t_kill = time.time_ns()
        os.kill(killed, signal.SIGKILL)
        os.kill(frozen, signal.SIGSTOP)          # a hung process: only its lease tells
        rc, stdout, stderr = _finish(runner)
    finally:
        if frozen is not None and alive(frozen):
            os.kill(frozen, signal.SIGKILL)
        if runner.poll() is None:
            runner.kill()
            runner.communicate()
    report = json.loads(stdout)
    assert rc == 1, stderr[-2000:]               # agents died that the scenario did not kill
    seen = {x["agent"]: x for x in report["incidents"]}
    assert sorted(seen) == [3, 4] and not any(x["planned"] for x in seen.values())
    assert "killed by SIGKILL" in seen[3]["cause"] or "liveliness" in seen[3]["cause"]
    # noticed within seconds, not after Zenoh's 10 s default lease (the run's lease is 0.8 s)
    assert (seen[4]["detected_unix_ns"] - t_kill) / 1e9 < 5.0
    assert report["dead_agents"] == [3, 4]
    done = report["steps_done"]
    assert done["0"] == done["1"] == done["2"] == 8000
    assert 0 < done["3"] < 8000 and 0 < done["4"] < 8000
    for i in range(5):                            # everybody's record is there
        tr = load_trace(out / "agents" / f"agent-{i}.npz")
        assert tr["meta"]["steps"] == 8000
    assert report["trace_sources"]["1"] == "reply" and report["trace_sources"]["3"] == "file"
    # a late leader sample changes nothing (v's prediction is exact); a late event would, and a
    # run with a kill has no replay to explain it
    if report["broadcasts"]["deadline_misses_events"] == 0:
        assert report["matches_reference"] is True, report["first_difference"]


def test_a_restarted_follower_rejoins_and_the_run_matches_the_reference(tmp_path):
    out = tmp_path / "run"
    # 10 ms per step: the replacement process has 6 s (600 steps) to come up, and its start-up
    # (about a second of CPU on 2 cores) delays few messages by a whole step (at 3 ms per step,
    # 4-7 event broadcasts were late in each of three quiet runs of make test, so the reference
    # check below was skipped every time)
    runner = _run(out, "--steps", "1200", "--time-scale", "10", "--kill", "2@300:900",
                  "--drop", "0.2", "--keepalive", "300")
    rc, stdout, stderr = _finish(runner)
    report = json.loads(stdout)
    assert rc in (0, 1), stderr[-2000:]
    [inc] = report["incidents"]
    assert inc["agent"] == 2 and inc["planned"] and inc["restarted"]
    assert inc["detection_ms"] is not None and inc["detection_ms"] < 1000
    t2 = load_trace(out / "agents" / "agent-2.npz")
    assert t2["meta"]["completed"] and t2["meta"]["killed_at_step"] == 300
    r = t2["meta"]["rejoined_at_step"]
    assert r >= 900 and t2["meta"]["incarnations"][-1]["from"] == r
    assert np.all(np.isnan(t2["eta"][301:r])) and np.all(np.isfinite(t2["eta"][r:]))
    kill = next(f for f in report["faults"] if f["kind"] == "kill")["effect"]
    assert (kill["died_at_step"], kill["rejoined_at_step"]) == (300, r)
    link = next(f for f in report["faults"] if f["kind"] == "link")["effect"]
    assert 0.1 < link["dropped"] / link["messages"] < 0.3
    late_events = report["broadcasts"]["deadline_misses_events"]
    if late_events == 0:      # late leader samples change nothing (v's prediction is exact)
        assert report["matches_reference"] is True, report["first_difference"]
        assert rc == 0
    else:                     # a run with a kill has no replay to explain a late event
        pytest.skip(f"{late_events} late event broadcasts on this loaded machine; the "
                    "trajectories legitimately differ")
