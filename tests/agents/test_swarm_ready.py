"""The runner's readiness timeout names the agents that never came."""

import subprocess
import sys

import pytest
from swarmkit import ROOT

#: every test here starts processes or real Zenoh sessions
pytestmark = pytest.mark.swarm

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def test_missing_agents_are_named(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", "100",
         "--remote", "3,4", "--ready-timeout", "3", "--json", "--out", str(tmp_path / "r")],
        capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 1
    assert "missing 2, 3, 4" in proc.stderr
    assert "never joined: 3, 4" in proc.stderr
    # follower 2 publishes to 3 and 4: it joined but cannot be ready without them
    assert "joined but not ready: 2 (waits for 3, 4)" in proc.stderr


def test_bad_scenario_is_a_spec_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n")
    proc = subprocess.run([sys.executable, "-c", CLI, "run", str(bad), "--json"],
                          capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
