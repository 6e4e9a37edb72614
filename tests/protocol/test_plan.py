"""The Problem and its serialisation (plan.npz), traces (.npz per agent), and the import
boundaries of the packages."""

import subprocess
import sys

import numpy as np
import pytest
from swarmkit import ROOT, example3

from etswarm.agents.records.rundir import atomic_write
from etswarm.agents.records.trace import TraceRecorder, load_trace
from etswarm.protocol.discretize import zoh
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem


def plan_from_scenario(sc):
    return Problem.from_scenario(sc)


def test_plan_round_trip_and_digest(tmp_path):
    plan = plan_from_scenario(example3(500))
    plan.save(tmp_path / "plan.npz")
    back = Problem.load(tmp_path / "plan.npz")
    assert back.digest == plan.digest
    assert back.triggers == plan.triggers and back.steps == 500
    assert (back.name, back.h, back.mu, back.bound_alpha) == (plan.name, plan.h, plan.mu, None)
    for name in ("S", "E", "Phi", "d", "v0", "eta0", "H", "F", "G"):
        np.testing.assert_array_equal(getattr(back, name), getattr(plan, name))
    for name in ("indptr", "indices", "weights", "a0"):
        np.testing.assert_array_equal(getattr(back.topology, name), getattr(plan.topology, name))
    assert Problem.load(plan.to_npz_bytes()).digest == plan.digest
    E, Phi = zoh(plan.S, plan.h)
    np.testing.assert_array_equal(plan.E, E)
    assert back.in_neighbours(2) == {0: 1.0, 1: 1.0, 3: 1.0}
    assert back.out_neighbours(0) == [1, 2]


def test_digest_ignores_steps_but_not_the_model():
    a = plan_from_scenario(example3(500)).digest
    assert plan_from_scenario(example3(900)).digest == a
    assert plan_from_scenario(example3(500, mu=1.4)).digest != a
    assert plan_from_scenario(example3(500, h=0.002)).digest != a


def test_plan_of_another_format_is_refused(tmp_path):
    np.savez(tmp_path / "old.npz", format=np.array("etswarm-plan-1"))
    with pytest.raises(SpecError, match="not an etswarm plan of format etswarm-plan-2"):
        Problem.load(tmp_path / "old.npz")


def test_follower_observer_from_plan():
    plan = plan_from_scenario(example3(10))
    f = plan.follower(3)
    assert f.id == 3 and f.neighbours == (2, 4) and f.gain == pytest.approx(1.5)
    with pytest.raises(ValueError, match="follower ids are 1..4"):
        plan.follower(5)


def test_trace_round_trip(tmp_path):
    tr = TraceRecorder(2, steps=4, n=2, meta={"run_id": "r"})
    tr.states[0] = [1.0, 2.0]
    tr.record_tx(0, 0, 111)
    tr.record_rx(1, 0, 0, 100, 150, 0)
    tr.record_rx(0, 2, 2, 300, 900, 3)
    tr.tick_late_ns[:2] = [5, 7]
    tr.extra["eta_hat"] = np.array([1.0, 2.0])
    tr.completed = True
    atomic_write(tmp_path / "a.npz", tr.to_npz_bytes())
    t = load_trace(tmp_path / "a.npz")
    assert t["agent"] == 2 and t["role"] == "follower" and t["meta"]["completed"]
    assert t["meta"]["run_id"] == "r"
    assert t["rx_late"].tolist() == [False, True]
    assert t["rx_applied_step"].tolist() == [0, 3]
    assert t["tx_step"].tolist() == [0] and t["eta"].shape == (5, 2)
    assert t["tick_late_ns"].tolist() == [5, 7, -1, -1, -1]
    # the format is plain numpy: one line, no pickle
    with np.load(tmp_path / "a.npz", allow_pickle=False) as z:
        assert "eta" in z.files
    with pytest.raises(ValueError, match="not an etswarm trace"):
        np.savez(tmp_path / "x.npz", a=np.zeros(1))
        load_trace(tmp_path / "x.npz")


def _modules_after(code: str) -> set[str]:
    code += "\nimport sys\nprint(' '.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code],
                         capture_output=True, text=True, cwd=ROOT, check=True, timeout=60)
    return set(out.stdout.split())


@pytest.mark.swarm
def test_protocol_stays_pure():
    # the wire modules on their own (protocol/__init__ imports its re-exports lazily)
    mods = _modules_after("import etswarm.protocol.wire.keys, etswarm.protocol.wire.messages, "
                          "etswarm.protocol.observer, etswarm.protocol.problem")
    for bad in ("zenoh", "asyncio", "socket", "selectors"):
        assert bad not in mods, bad
    assert not any(m.startswith(("etswarm.scenarios", "etswarm.agents")) for m in mods)


@pytest.mark.swarm
def test_agents_import_protocol_only():
    mods = _modules_after("import etswarm.agents.runtime.process, etswarm.agents.runtime.agent, "
                          "etswarm.agents.runner.runner, etswarm.agents.runner.inprocess, "
                          "etswarm.agents.cli")
    assert not any(m.startswith("etswarm.scenarios") for m in mods)


@pytest.mark.swarm
def test_agent_entry_point_starts_light(tmp_path):
    # what `python -m etswarm.agents plan.npz` imports up to its plan: no scipy, no pydantic
    plan_from_scenario(example3(20)).save(tmp_path / "plan.npz")
    mods = _modules_after("import etswarm.agents.runtime.process, etswarm.agents.cli\n"
                          "from etswarm.agents.cli import load_any_plan\n"
                          f"p = load_any_plan({str(tmp_path / 'plan.npz')!r})\n"
                          "p.follower(1); p.leader(); p.digest")
    assert "etswarm.protocol.observer" in mods and "etswarm.protocol.problem" in mods
    for heavy in ("scipy", "pydantic", "etswarm.protocol.spec.scenario",
                  "etswarm.protocol.theory.bounds"):
        assert heavy not in mods, heavy
