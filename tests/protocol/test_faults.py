"""Keepalive and injected faults in the model: the fate rule, the scenario section, the observer's
rejoin, the fast simulator's keepalive against the per-agent reference, and the 20 % loss
experiment (``docs/faults.md``)."""

from __future__ import annotations

import dataclasses
from functools import cache

import numpy as np
import pytest

from etswarm.protocol.errors import SpecError
from etswarm.protocol.faults import DROPPED, AgentKill, FaultPlan, LinkFault
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.reference import simulate_agents
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.spec.scenario import load_scenario, parse_scenario
from etswarm.protocol.theory.bound_check import check_inter_event_steps
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.protocol.triggers import Trigger
from etswarm.scenarios.library import open_problem


@cache
def ex3(steps: int = 6000) -> Problem:
    return open_problem("paper-example-3", steps=steps)[1]


def with_(p: Problem, **kw: object) -> Problem:
    return dataclasses.replace(p, **kw)  # type: ignore[arg-type]


# -- the fate of a message ----------------------------------------------------------------------
def test_fate_is_a_pure_function_with_the_stated_frequencies() -> None:
    plan = FaultPlan(links=(LinkFault(drop=0.2, delay=(1, 4)),), seed=5)
    fates = np.array([plan.fate(1, 2, k) for k in range(50_000)])
    again = np.array([plan.fate(1, 2, k) for k in range(50_000)])
    assert np.array_equal(fates, again)                        # no hidden state, no timing
    dropped = np.mean(fates == DROPPED)
    assert abs(dropped - 0.2) < 4 * np.sqrt(0.2 * 0.8 / fates.size)   # 4 sigma, binomial
    kept = fates[fates != DROPPED]
    assert set(np.unique(kept)) == {1, 2, 3, 4}                 # the whole range, nothing else
    assert np.all(np.abs(np.bincount(kept)[1:] / kept.size - 0.25) < 0.02)
    other_seed = FaultPlan(links=(LinkFault(drop=0.2, delay=(1, 4)),), seed=6)
    assert not np.array_equal(fates, [other_seed.fate(1, 2, k) for k in range(50_000)])


def test_only_matching_links_are_touched_and_rules_add_up() -> None:
    plan = FaultPlan(links=(LinkFault(src=0, drop=0.5), LinkFault(dst=3, delay=(2, 2)),
                            LinkFault(src=1, dst=3, delay=(1, 1))))
    assert all(plan.fate(2, 4, k) == 0 for k in range(200))     # no rule matches 2 -> 4
    assert {plan.fate(2, 3, k) for k in range(200)} == {2}
    assert {plan.fate(1, 3, k) for k in range(200)} == {3}      # 2 + 1 steps
    assert {plan.fate(0, 4, k) for k in range(200)} == {0, DROPPED}


# -- the scenario section and the plan file -------------------------------------------------------
FAULTS_TOML = """
[faults]
seed = 4

[[faults.links]]
from = 0
to = 2
drop = 0.25
delay = [1, 3]

[[faults.kills]]
agent = 2
step = 100
restart = 300
"""


def test_faults_section_round_trips_through_toml_and_the_plan() -> None:
    base = load_scenario("scenarios/library/paper-example-3.toml")
    sc = parse_scenario(base.to_toml() + FAULTS_TOML)
    plan = sc.fault_plan()
    assert plan == FaultPlan((LinkFault(0, 2, 0.25, (1, 3)),), (AgentKill(2, 100, 300),), 4)
    assert parse_scenario(sc.to_toml()) == sc
    p = Problem.from_scenario(sc.with_overrides(keepalive=50))
    q = Problem.load(p.to_npz_bytes())
    assert (q.faults, q.keepalive, q.digest) == (plan, 50, p.digest)
    plain = Problem.from_scenario(base)
    assert plain.digest != p.digest                              # agents must agree on faults
    assert Problem.load(plain.to_npz_bytes()).digest == plain.digest


@pytest.mark.parametrize(("extra", "message"), [
    ("[[faults.kills]]\nagent = 9\nstep = 10\n", r"faults\.kills\[0\]: 'agent' must be 0\.\.4"),
    ("[[faults.kills]]\nagent = 2\nstep = 10\nrestart = 5\n", r"'restart' must be a step after"),
    ("[[faults.kills]]\nagent = 2\nstep = 10\n[[faults.kills]]\nagent = 2\nstep = 20\n",
     r"killed twice"),
    ("[[faults.links]]\nto = 0\n", r"faults\.links\[0\]\.to: must be >= 1"),
    ("[[faults.links]]\nfrom = 7\n", r"faults\.links\[0\]: 'from' must be 0"),
    ("[[faults.links]]\ndrop = 1.0\n", r"faults\.links\[0\]\.drop"),
    ("[[faults.links]]\ndelay = [4, 2]\n", r"faults\.links\[0\]\.delay"),
    ("[[faults.links]]\nfrm = 1\n", r"did you mean 'from'"),
])
def test_bad_faults_name_the_field(extra: str, message: str) -> None:
    base = load_scenario("scenarios/library/paper-example-3.toml").to_toml()
    with pytest.raises(SpecError, match=message):
        parse_scenario(base + "\n[faults]\n" + extra)


def test_keepalive_must_be_a_positive_step_count() -> None:
    base = load_scenario("scenarios/library/paper-example-3.toml").to_toml()
    with pytest.raises(SpecError, match=r"trigger\.keepalive"):
        parse_scenario(base.replace('kind = "exponential"', 'kind = "exponential"\n'
                                                            'keepalive = 0'))


# -- keepalive: fast simulator against the per-agent reference ------------------------------------
@pytest.mark.parametrize("M", [1, 7, 50, 300, 1000])
def test_keepalive_fast_simulator_equals_the_per_agent_reference(M: int) -> None:
    p = with_(ex3(), keepalive=M)
    fast, ref = simulate(p), simulate_agents(p)
    for a, b, fa, fb in zip(fast.event_steps, ref.event_steps, fast.forced_steps,
                            ref.forced_steps, strict=True):
        assert np.array_equal(a, b) and np.array_equal(fa, fb)
        assert np.diff(a).max() <= M                               # never quiet for M steps
        assert set(fa) <= set(a)
    assert fast.error is not None and ref.error is not None
    np.testing.assert_allclose(fast.error, ref.error, rtol=0, atol=1e-10)


def test_keepalive_longer_than_the_run_changes_nothing() -> None:
    p = ex3()
    a, b = simulate(p, method="quiet"), simulate(with_(p, keepalive=p.steps + 1))
    assert all(np.array_equal(x, y) for x, y in zip(a.event_steps, b.event_steps, strict=True))
    assert a.error is not None and b.error is not None
    assert np.array_equal(a.error, b.error)
    assert b.forced_steps is not None and sum(len(f) for f in b.forced_steps) == 0


def test_keepalive_of_one_step_is_the_periodic_observer() -> None:
    p = ex3(2000)
    periodic = with_(p, triggers=(Trigger("periodic"),) * p.N)
    a, b = simulate(with_(p, keepalive=1)), simulate(periodic)
    assert all(np.array_equal(x, y) for x, y in zip(a.event_steps, b.event_steps, strict=True))
    assert a.error is not None and b.error is not None
    np.testing.assert_allclose(a.error, b.error, rtol=0, atol=1e-12)


def test_bound_check_skips_the_intervals_that_end_in_a_forced_broadcast() -> None:
    p = with_(ex3(), keepalive=40)
    res = simulate(p)
    bound = theorem3_bound(p)
    assert bound is not None and res.forced_steps is not None
    check = check_inter_event_steps(res.event_steps, bound, forced=res.forced_steps)
    n_forced = sum(len(f) for f in res.forced_steps)
    assert n_forced > 0 and check.forced == n_forced
    assert check.checked == res.total_events - n_forced - check.skipped
    assert check.violations == 0


# -- the rejoin of a killed follower -------------------------------------------------------------
def test_snapshot_restore_and_resume_run_the_state_open_loop() -> None:
    p = ex3()
    a = p.follower(2)
    for _ in range(30):
        a.decide()
        a.update()
    snap = a.snapshot()
    b = p.follower(2)
    b.restore(snap)
    for key, value in b.snapshot().items():
        assert np.array_equal(value, snap[key])
    x = np.array([0.3, -0.2])
    b.resume(130, {0: (x, 130)})
    E100 = np.linalg.matrix_power(p.E, 100)
    np.testing.assert_allclose(b.eta, E100 @ snap["eta"], rtol=1e-13)
    row = {j: r + 1 for r, j in enumerate(b.neighbours)}
    np.testing.assert_allclose(b.pred[row[1]], E100 @ snap["pred"][row[1]], rtol=1e-13)
    assert np.array_equal(b.pred[row[0]], x) and b.pred_step[row[0]] == 130
    out = b.decide()
    assert out is not None and out.forced and out.step == 130 and out.index == 130


def test_killed_follower_is_dead_between_its_kill_and_its_restart() -> None:
    p = with_(ex3(), faults=FaultPlan(kills=(AgentKill(2, 1000, 2500), AgentKill(3, 4000))))
    res = simulate(p)
    assert res.alive is not None and res.error is not None
    dead2 = ~res.alive[:, 1]
    assert np.array_equal(np.flatnonzero(dead2), np.arange(1000, 2500))
    assert np.all(np.isnan(res.error[dead2, 1])) and np.all(np.isfinite(res.error[~dead2, 1]))
    ev2 = res.event_steps[1]
    assert not np.any((ev2 >= 1000) & (ev2 < 2500)) and 2500 in ev2
    assert res.forced_steps is not None and 2500 in res.forced_steps[1]
    assert not np.any(res.event_steps[2] >= 4000) and np.all(np.isnan(res.error[4000:, 2]))


def test_empty_link_rules_change_nothing() -> None:
    p = ex3()
    a = simulate_agents(p)
    b = simulate(with_(p, faults=FaultPlan(links=(LinkFault(drop=0.0, delay=(0, 0)),))))
    assert all(np.array_equal(x, y) for x, y in zip(a.event_steps, b.event_steps, strict=True))
    assert a.error is not None and b.error is not None
    assert np.array_equal(a.error, b.error)


# -- the 20 % loss experiment -------------------------------------------------------------------
def test_twenty_percent_loss_example3_converges_with_keepalive_and_is_worse_without() -> None:
    p = open_problem("paper-example-3")[1]
    loss = FaultPlan(links=(LinkFault(drop=0.2),), seed=1)
    clean = simulate(p)
    lossy = simulate(with_(p, faults=loss))
    kept = simulate(with_(p, faults=loss, keepalive=200))
    assert clean.error is not None and lossy.error is not None and kept.error is not None
    e0 = float(clean.error[0].max())
    late = slice(-2000, None)
    assert np.nanmax(kept.error[late]) < 1e-3 * e0                 # converges with keepalive
    assert np.nanmax(lossy.error[late]) > 10 * np.nanmax(kept.error[late])
    assert np.nanmax(lossy.error[late]) > np.nanmax(clean.error[late])   # loss costs without


# -- replaying observed deliveries ---------------------------------------------------------------
def _fate_schedule(p: Problem, res) -> dict[int, dict[tuple[int, int], int]]:
    """The deliveries the fault plan's fate makes of ``res``'s broadcasts and the leader's
    samples, written out as a swarm's traces would record them (applied step, or < 0)."""
    out: dict[int, dict[tuple[int, int], int]] = {i: {} for i in range(1, p.N + 1)}
    sent = {0: range(p.steps + 1), **{j + 1: e for j, e in enumerate(res.event_steps)}}
    for j, steps in sent.items():
        for i in p.out_neighbours(j):
            for m in steps:
                d = p.faults.fate(j, i, int(m))
                at = -2 if d == DROPPED else int(m) + d
                out[i][(j, int(m))] = at if at <= p.steps else -1
    return out


@pytest.mark.parametrize("seed", [1, 2])
def test_replayed_deliveries_reproduce_the_faulted_reference_exactly(seed: int) -> None:
    """Feeding the reference the schedule that the link faults made (late messages at the step
    that applied them, dropped ones never) gives the faulted run bit for bit — the replay that
    checks a swarm whose messages came late (``matches_replay`` of the report)."""
    p = with_(ex3(1500), faults=FaultPlan(links=(LinkFault(drop=0.1, delay=(0, 3)),),
                                          seed=seed))
    faulted = simulate_agents(p)
    clean = with_(p, faults=FaultPlan())
    replay = simulate_agents(clean, deliveries=_fate_schedule(p, faulted))
    assert all(np.array_equal(x, y) for x, y in
               zip(faulted.event_steps, replay.event_steps, strict=True))
    assert faulted.error is not None and replay.error is not None
    assert np.array_equal(faulted.error, replay.error)
    assert np.array_equal(faulted.eta, replay.eta)
    # and it differs from the run without faults: the schedule is what made the difference
    assert not np.array_equal(simulate_agents(clean).error, replay.error)


def test_replay_refuses_killed_agents() -> None:
    p = with_(ex3(100), faults=FaultPlan(kills=(AgentKill(2, 50),)))
    with pytest.raises(ValueError, match="killed"):
        simulate_agents(p, deliveries={})
