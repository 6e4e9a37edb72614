"""Two swarms of the same scenario at once on one machine never mix (issue 8, Security).

Every key of a run lives under ``etswarm/<run-id>/`` (``protocol/wire/keys.py``). Two real swarms
of Example 3 (5 processes each, Zenoh on loopback) run at the same time with different run ids:
each with its own rendezvous, and both meeting at one shared Zenoh endpoint, so that all 12
sessions are one Zenoh network (the shared node hears both runs). Each run directory must hold
exactly its own agents' messages: every follower received exactly what its in-neighbours of its
own run sent (same step, index and send time, once), ``wire.csv`` is exactly the run's own event
broadcasts, and both reports match the exact simulator (or, when a loaded machine delivered an
event late, the replay of what the agents received). The same scenario and seed make the
payloads of the two runs identical: only the send times tell them apart, which is what the
check compares.
"""

from __future__ import annotations

import time
from collections import Counter

import pytest
import zenoh
from securekit import finish, foreign, free_port, start_run, traces
from swarmkit import assert_exact_or_explained, example3_problem

from etswarm.agents.transport.zenoh_config import make_config

STEPS = 600          # events: followers 1, 2 at t0 and step 578; 3, 4 at t0
TIME_SCALE = 12      # 12 ms per step: ten agents at once on two cores keep their windows


def _in_neighbours() -> dict[int, list[int]]:
    plan = example3_problem(STEPS)
    return {i: list(plan.in_neighbours(i)) for i in range(1, plan.N + 1)}


def _check(run_dir, rc, report, err):
    assert rc == 0, err[-3000:]
    assert foreign(run_dir, _in_neighbours()) == []
    assert report is not None
    # exact, or (a late event on a loaded machine) equal to the replay of what it received
    assert_exact_or_explained(report, rc)


def test_foreign_finds_a_message_of_another_run(tmp_path):
    """The check itself can fail: one received row that no agent of the run sent."""
    import numpy as np

    from etswarm.agents.records.trace import TraceRecorder

    run = tmp_path / "run"
    (run / "agents").mkdir(parents=True)
    leader = TraceRecorder(0, steps=2, n=2)
    leader.record_tx(0, 0, 100)
    f1 = TraceRecorder(1, steps=2, n=2)
    f1.record_tx(0, 0, 200)
    f1.record_rx(0, 0, 0, 100, 150, 0)
    f1.record_rx(0, 0, 0, 999, 1000, 0)           # same step and index, another run's time
    for t in (leader, f1):
        (run / "agents" / f"agent-{t.agent}.npz").write_bytes(t.to_npz_bytes())
    (run / "wire.csv").write_text("kind,sender,step,index,bytes,send_ns,recv_ns\n"
                                  "eta,1,0,0,39,200,210\n")
    problems = foreign(run, {1: [0]})
    assert len(problems) == 1 and "never sent" in problems[0], problems
    assert np.asarray(traces(run)[1]["rx_send_ns"]).tolist() == [100, 999]


@pytest.mark.swarm
@pytest.mark.slow
def test_two_swarms_with_their_own_rendezvous(tmp_path):
    runs = {name: tmp_path / name for name in ("alpha", "beta")}
    procs = {name: start_run(out, "--run-id", f"twin-{name}", steps=STEPS,
                             time_scale=TIME_SCALE) for name, out in runs.items()}
    results = {name: finish(p) for name, p in procs.items()}
    for name, (rc, report, err) in results.items():
        _check(runs[name], rc, report, err)
        assert report["run"]["run_id"] == f"twin-{name}"
    # they overlapped in time (each runs ~5 s): the check above was not vacuous
    epochs = {n: traces(runs[n])[0]["meta"]["epoch_ns"] for n in runs}
    assert abs(epochs["alpha"] - epochs["beta"]) < STEPS * TIME_SCALE * 1e6


@pytest.mark.swarm
@pytest.mark.slow
def test_two_swarms_sharing_one_rendezvous(tmp_path):
    """All twelve sessions meet at one Zenoh node: one network, two runs, no mixing."""
    hub_ep = f"tcp/127.0.0.1:{free_port()}"
    heard: Counter[str] = Counter()

    def on_sample(s: zenoh.Sample) -> None:
        parts = str(s.key_expr).split("/")
        if len(parts) >= 3 and parts[2] == "obs":
            heard[parts[1]] += 1

    with zenoh.open(make_config(listen=[hub_ep])) as hub:
        sub = hub.declare_subscriber("etswarm/**", on_sample)
        runs = {name: tmp_path / name for name in ("gamma", "delta")}
        procs = {name: start_run(out, "--run-id", f"shared-{name}", "--rendezvous", hub_ep,
                                 "--topology", "mesh", steps=STEPS, time_scale=TIME_SCALE)
                 for name, out in runs.items()}
        results = {name: finish(p) for name, p in procs.items()}
        time.sleep(0.1)
        sub.undeclare()
    for name, (rc, report, err) in results.items():
        _check(runs[name], rc, report, err)
    # the shared node heard the leader samples of both runs: they were one network
    assert heard["shared-gamma"] >= STEPS and heard["shared-delta"] >= STEPS, dict(heard)


@pytest.mark.parametrize("extra, field", [
    (["--rendezvous", "tcp/127.0.0.1:9", "--topology", "star"], "--rendezvous"),
    (["--rendezvous", "tcp/127.0.0.1:9", "--secure"], "--rendezvous"),
    (["--secure", "usrpwd", "--topology", "mesh"], "--topology"),
])
@pytest.mark.swarm
def test_refused_combinations(tmp_path, extra, field):
    rc, report, err = finish(start_run(tmp_path / "r", *extra, steps=10, time_scale=1),
                             timeout=60)
    assert rc == 2 and report is None
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"etswarm: error: {field}: "), err
    assert not (tmp_path / "r").exists()
