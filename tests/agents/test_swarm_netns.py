"""A real two-host run: two network namespaces joined by a veth pair (TEST-NET-1 addresses).

Host A (192.0.2.1) runs the runner and agents 0, 1, 2; host B (192.0.2.2) runs agents 3 and 4,
started by hand with ``python -m agents SCENARIO --connect tcp/192.0.2.1:<port> --listen
tcp/192.0.2.2:0`` — exactly the LAN recipe of docs/swarm.md. The namespaces have no other
interface than the veth (and their own loopback), so no traffic leaves them. Needs root and
iproute2; skipped with the reason otherwise. Everything is removed in ``finally``.
"""

import json
import os
import subprocess
import sys

import pytest
from netnskit import A_IP, B_IP
from swarmkit import LIBRARY, ROOT, alive, assert_exact_or_explained, stop_all

#: every test here starts processes or real Zenoh sessions
pytestmark = [pytest.mark.swarm, pytest.mark.slow]

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"
STEPS, TIME_SCALE, PORT = 1200, 8, 7447


def test_agents_on_two_hosts(tmp_path, two_hosts):
    ns_a, ns_b = two_hosts
    run_id = f"netns-{os.getpid()}"
    scenario = str(LIBRARY / "paper-example-3.toml")
    env = dict(os.environ)
    runner = subprocess.Popen(
        ["ip", "netns", "exec", ns_a, sys.executable, "-c", CLI, "run", scenario,
         "--steps", str(STEPS), "--time-scale", str(TIME_SCALE), "--json",
         "--listen", f"tcp/{A_IP}:{PORT}", "--agent-listen", f"tcp/{A_IP}:0",
         "--remote", "3,4", "--run-id", run_id, "--out", str(tmp_path / "run")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)
    remote = [subprocess.Popen(
        ["ip", "netns", "exec", ns_b, sys.executable, "-m", "etswarm.agents", scenario,
         "--id", str(i), "--connect", f"tcp/{A_IP}:{PORT}", "--listen", f"tcp/{B_IP}:0",
         "--run-id", run_id,
         "--trace-out", str(tmp_path / f"remote-{i}.npz")],
        stdout=subprocess.DEVNULL, stderr=open(tmp_path / f"remote-{i}.log", "w"),  # noqa: SIM115
        cwd=ROOT, env=env) for i in (3, 4)]
    try:
        out, err = runner.communicate(timeout=90)
        assert runner.returncode == 0, err[-3000:]
        report = json.loads(out)
        for p in remote:
            assert p.wait(timeout=30) == 0, (tmp_path / "remote-3.log").read_text()[-2000:]
        assert report["agents"] == 5
        # exact, or (a late event on a loaded machine) explained by the replay of the receptions
        assert_exact_or_explained(report, runner.returncode)
        if report["broadcasts"]["deadline_misses_events"] == 0:
            assert report["total_events"] == 4
        assert (tmp_path / "remote-3.npz").is_file()  # --trace-out written by the agent
    finally:
        stop_all([runner, *remote])
        assert not any(alive(p.pid) for p in [runner, *remote])
