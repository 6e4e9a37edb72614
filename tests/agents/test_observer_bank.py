"""A packed host advances its followers together (issue 16: ``ObserverBank``), and that changes
no number: in-process runs of the same swarm one agent per process and four per process record
the same states, byte for byte, and the packed one advanced its followers a host at a time."""

from __future__ import annotations

import asyncio
import collections

import numpy as np
import pytest
from swarmkit import random_scenario_toml

from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.observer import ObserverBank
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.reference import simulate_agents
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.scenarios.report.build import build_report


def _run(tmp_path, problem: Problem, k: int, sizes: collections.Counter[int],
         monkeypatch: pytest.MonkeyPatch):
    settle = ObserverBank.settle

    def counted(bank: ObserverBank) -> None:
        if bank.pending:
            sizes[len(bank.pending)] += 1
        settle(bank)

    monkeypatch.setattr(ObserverBank, "settle", counted)

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), delay=lambda key, payload: 0.3e-3)
        return await run_in_process_async(problem, RunConfig(ready_timeout=5.0,
                                                             agents_per_process=k),
                                          out=tmp_path / f"run-{k}", network=net)

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    monkeypatch.setattr(ObserverBank, "settle", settle)
    return run


def test_packed_followers_are_advanced_together_and_record_the_same_bytes(tmp_path,
                                                                         monkeypatch):
    path = tmp_path / "random-12.toml"
    path.write_text(random_scenario_toml(12, 3, steps=200))
    problem = Problem.from_scenario(load_scenario(path))
    alone, packed = collections.Counter(), collections.Counter()
    one = _run(tmp_path, problem, 1, alone, monkeypatch)
    four = _run(tmp_path, problem, 4, packed, monkeypatch)
    for run in (one, four):
        assert build_report(run)[0].to_json()["matches_reference"] is True
    # hosts 0-3 (3 followers), 4-7, 8-11 (4 each), 12: each advanced its followers at once
    assert set(alone) == {1}
    assert packed[4] >= 2 * problem.steps and packed[3] >= problem.steps, packed
    assert sum(n * c for n, c in packed.items()) == sum(alone.values())
    ref = simulate_agents(problem)
    for i in range(1, problem.N + 1):
        a, b = (np.asarray(r.traces[i]["eta"]) for r in (one, four))
        assert a.shape == b.shape == (problem.steps + 1, problem.n)
        assert a.tobytes() == b.tobytes(), i
        np.testing.assert_array_equal(a[-1], ref.eta[i - 1])   # the reference's one bank
