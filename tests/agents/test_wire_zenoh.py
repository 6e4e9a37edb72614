"""The attacks of issue 8 over real Zenoh: a raw session on loopback joins a running swarm of
processes and sends the 4-byte STOP, a broadcast of step 2^64 - 1, a broadcast whose sender (3)
is not its key's agent (obs/2) and garbage on every key. The run completes, matches the
reference (unless the machine delivered an event late), and every agent and the runner refused
and counted exactly what reached them."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest
import zenoh
from swarmkit import ROOT
from wirekit import stop, vector

from etswarm.agents.runner.swarm import free_tcp_port
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import encode_send_time

#: every test here starts processes or real Zenoh sessions
pytestmark = pytest.mark.swarm

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"
AGENTS = 5          # Example 3: the leader and followers 1..4


def _attack(run_id: str, endpoint: str) -> None:
    """Join the run as a stranger, wait until it runs, send every attack once."""
    conf = make_config(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    steps = {}
    with zenoh.open(conf) as s:
        sub = s.declare_subscriber(key(run_id, "telemetry", "*"),
                                   lambda smp: steps.__setitem__(str(smp.key_expr), 1))
        deadline = time.monotonic() + 60
        # connected to the runner and all five agents, and the run is under way
        while len(list(s.info.peers_zid())) < AGENTS + 1 or len(steps) < AGENTS:
            assert time.monotonic() < deadline, "the run never started"
            time.sleep(0.05)
        pubs = {k: s.declare_publisher(k, congestion_control=zenoh.CongestionControl.BLOCK,
                                       reliability=zenoh.Reliability.RELIABLE)
                for k in (key(run_id, "ctl"), key(run_id, "eta", 1), key(run_id, "eta", 2),
                          key(run_id, "v"))}
        while not all(p.matching_status.matching for p in pubs.values()):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        time.sleep(0.5)                                   # every peer's interest is known
        at = encode_send_time(time.time_ns())
        ctl, eta1, eta2, v = pubs.values()
        ctl.put(stop(1))                                  # the 4-byte STOP of issue 8
        ctl.put(bytes([0xE7, 2, 4, 1]))                   # ... as protocol version 2 wrote it
        eta1.put(vector(1, 1, 2**64 - 1, 1, [0.5, 0.5]), attachment=at)   # step 2^64 - 1
        eta2.put(vector(1, 3, 100, 1, [0.5, 0.5]), attachment=at)         # sender 3 on obs/2
        garbage = b"\x00" + os.urandom(38)
        for p in (ctl, eta2, v):
            p.put(garbage, attachment=at)
        time.sleep(0.5)
        del sub


def test_attacks_over_zenoh_are_refused_and_counted(tmp_path):
    port = free_tcp_port()
    run_id = f"wire-{port}"
    endpoint = f"tcp/127.0.0.1:{port}"
    runner = subprocess.Popen(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", "1500", "--time-scale",
         "4", "--json", "--run-id", run_id, "--listen", endpoint, "--lead", "1",
         "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        deadline = time.monotonic() + 30
        while not (tmp_path / "run" / "plan.npz").exists():          # the runner is up
            assert runner.poll() is None and time.monotonic() < deadline, runner.stderr.read()
            time.sleep(0.05)
        _attack(run_id, endpoint)
        out, err = runner.communicate(timeout=120)
    finally:
        if runner.poll() is None:
            runner.kill()
            runner.wait(timeout=10)
    assert runner.returncode == 0, err[-3000:]
    report = json.loads(out)
    # an event broadcast that a busy machine delivered late legitimately changes the run
    late = report["broadcasts"]["deadline_misses_events"]
    assert report["matches_reference"] is True or late > 0, report["first_difference"]
    rj = report["rejects"]
    sig = {"control_signature": 3}                    # two STOPs and the garbage on ctl
    per = {i: e["by_reason"] for i, e in rj["per_agent"].items()}
    assert per == {"0": sig,
                   "1": {**sig, "magic": 1},                               # garbage on v
                   "2": {**sig, "step_beyond_run": 1, "magic": 1},         # hears 0, 1, 3
                   "3": {**sig, "sender_key": 1, "magic": 1},              # hears 2, 4
                   "4": {**sig, "sender_key": 1, "magic": 1}}, per         # hears 2, 3
    assert rj["runner"]["by_reason"] == {"step_beyond_run": 1, "sender_key": 1, "magic": 1}
    assert rj["total"] == 5 * 3 + 1 + 2 + 2 + 2 + 3
    print("rejects over zenoh:", json.dumps(rj))
    assert stat_mode(tmp_path / "run" / "control.key") == 0o600
    for i in range(AGENTS):                           # every trace complete, none lost
        log = (tmp_path / "run" / "agents" / f"agent-{i}.log").read_text()
        assert "Traceback" not in log and "OverflowError" not in log


def stat_mode(path) -> int:
    return os.stat(path).st_mode & 0o777
