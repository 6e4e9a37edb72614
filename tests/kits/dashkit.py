"""Dashboards without a run: a synthetic :class:`Snapshot`, and a :class:`DashboardModel` fed
with the telemetry and broadcasts a running swarm of N followers would send (for the render
tests at every size and ``benchmarks/bench_dashboard.py``'s frame times)."""

from __future__ import annotations

import dataclasses

import numpy as np

from etswarm.agents.runner.monitor import EventRecord, SwarmMonitor
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import StartMessage, TelemetryMessage
from etswarm.scenarios.dashboard.outliers import deviation
from etswarm.scenarios.dashboard.state import Alert, DashboardModel, FollowerRow, Snapshot

__all__ = ["synthetic_snapshot", "with_deviations", "fed_model", "library_problem"]


def synthetic_snapshot(N: int = 300) -> Snapshot:
    """N running followers, every one alike but three (those of them that exist): follower 42
    has two bound violations, 100 is dead, 8 has 5 deadline misses."""
    rows = []
    for i in range(1, N + 1):
        rows.append(FollowerRow(i, events=i % 17, rate=0.5, last_step=20, min_step=10,
                                bound=4.6, margin=15.0, violations=0, error=1e-3,
                                threshold=0.2, misses=0, lat_p50_us=80, lat_p99_us=150,
                                state="running", step=900, recent=(100, 400, 880)))
    odd = {42: {"violations": 2, "margin": -0.5}, 100: {"state": "dead"}, 8: {"misses": 5}}
    for i, change in odd.items():
        if i <= N:
            rows[i - 1] = dataclasses.replace(rows[i - 1], **change)
    rows = with_deviations(rows)
    return Snapshot(scenario="random-300", run_id="r-1", source="live", phase="running",
                    step=900, steps=1000, h=0.01, time_scale=1.0, elapsed_s=9.0, eta_s=1.0,
                    agents=N + 1, ready=N + 1, alive=N, broadcasts=sum(r.events for r in rows),
                    periodic=N * 900, message_bytes=39, rows=tuple(rows),
                    violations=sum(r.violations for r in rows),
                    misses=sum(r.misses for r in rows),
                    dead=sum(r.state == "dead" for r in rows), error_trend=(1.0, 0.1, 0.01),
                    broadcast_trend=(1, 5, 9),
                    bound_note="Theorem 3: s*(h) = 4.6",
                    alerts=(Alert(0.0, "critical", "follower 42: violation"),), wall=3.0)


def with_deviations(rows: list[FollowerRow]) -> list[FollowerRow]:
    """The rows with their deviation from the swarm's normal, as the model computes it."""
    rate = np.array([r.rate if r.rate is not None else np.nan for r in rows])
    p99 = np.array([r.lat_p99_us if r.lat_p99_us is not None else np.nan for r in rows])
    dev = deviation(np.array([r.misses for r in rows], dtype=float), p99,
                    np.array([r.rejects for r in rows], dtype=float), rate)
    return [dataclasses.replace(r, deviation=float(d)) for r, d in zip(rows, dev, strict=True)]


def library_problem(N: int) -> Problem:
    """A shipped scenario with N followers (4: Example 3; 200, 1000: the generated swarms),
    or Example 3's system on a generated random graph of N followers."""
    from etswarm.scenarios.library import open_problem

    name = {4: "paper-example-3", 200: "random-200", 1000: "random-1000"}.get(N)
    if name is not None:
        return open_problem(name)[1]
    import tempfile
    from pathlib import Path

    from swarmkit import random_scenario_toml

    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"random-{N}.toml"
        path.write_text(random_scenario_toml(N, seed=7, steps=3000))
        return open_problem(str(path))[1]


def fed_model(problem: Problem, *, step: int = 900, bound: InterEventBound | None = None,
              misses: dict[int, int] | None = None, seed: int = 1) -> DashboardModel:
    """A model of ``problem`` at ``step``, as a watcher of a running swarm holds it: every
    agent's telemetry (a random state near v(t_k), latency, ``misses``), each follower's event
    broadcasts every 20 to 60 steps, everyone alive and ready, the start 1 ms per step ago."""
    rng = np.random.default_rng(seed)
    run_id = "bench"
    mon = SwarmMonitor(run_id)
    period = problem.h * 1e9
    mon.start = StartMessage(10**18, problem.steps, period, 1.0, problem.digest)
    for i in range(problem.N + 1):
        mon.presence.on_change(key(run_id, "alive", i), True)
        mon.presence.on_change(key(run_id, "ready", i), True)
    v = np.linalg.matrix_power(problem.E, step) @ problem.v0
    misses = misses or {}
    for i in range(problem.N + 1):
        state = tuple(float(x) for x in v + 0.01 * rng.standard_normal(v.shape))
        mon.telemetry[i] = TelemetryMessage(i, step, 0, misses.get(i, 0), state=state,
                                            lat_p50_us=float(rng.uniform(50, 500)),
                                            lat_p99_us=float(rng.uniform(500, 5000)))
    model = DashboardModel(problem, mon, bound=bound)
    events = []
    for i in range(1, problem.N + 1):
        k, index = 0, 0
        while k <= step:
            events.append(EventRecord(i, k, index, 0, 0, 39))
            k += int(rng.integers(20, 61))
            index += 1
    mon.events = []
    mon.poll = lambda: _take(events)          # type: ignore[method-assign]
    return model


def _take(events: list[EventRecord]) -> list[EventRecord]:
    out = list(events)
    events.clear()
    return out
