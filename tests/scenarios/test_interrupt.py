"""Ctrl-C: every computing command (analyze, a sweep, simulate, plot) ends at once when sent
SIGINT in the middle of its work — exit code 130, the one line ``etswarm: interrupted``, and no
process left behind (the work runs in a forked child that the command kills). The latency is
measured by ``benchmarks/bench_interrupt.py``; here every wait is bounded."""

from __future__ import annotations

from pathlib import Path

import pytest
from interruptkit import HEAVY, alive, interrupt
from swarmkit import random_scenario_toml

#: every test here starts processes or real Zenoh sessions
pytestmark = pytest.mark.swarm


@pytest.fixture(scope="module")
def workdir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("interrupt")
    (d / "r80.toml").write_text(random_scenario_toml(80, seed=1, steps=1000))
    return d


@pytest.mark.parametrize("name", sorted(HEAVY))
def test_sigint_ends_a_computing_command_with_one_line(name: str, workdir: Path) -> None:
    argv = [a.replace("{random}", str(workdir / "r80.toml")).replace("{tmp}", str(workdir))
            for a in HEAVY[name]]
    code, err, _, workers = interrupt(argv, cwd=workdir)
    assert code == 130, err
    assert err == "etswarm: interrupted\n"
    assert workers and not any(alive(w) for w in workers)
