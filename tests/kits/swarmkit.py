"""Helpers for the agent and swarm tests: problems, a virtual-time in-memory swarm of step
loops, random scenarios, process checks."""

from __future__ import annotations

import asyncio
import os
import signal
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from etswarm.agents.records.trace import TraceRecorder
from etswarm.agents.runtime.agent import FollowerAgent, LeaderAgent
from etswarm.agents.runtime.clock import LoopClock, StepSchedule, VirtualTimeLoop
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import SimulationResult
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import encode_send_time

ROOT = Path(__file__).resolve().parents[2]
LIBRARY = ROOT / "scenarios" / "library"


def example3(steps: int = 1200, **overrides) -> object:
    sc = load_scenario(LIBRARY / "paper-example-3.toml")
    return sc.with_overrides(steps=steps, **overrides)


def example3_problem(steps: int = 1200) -> Problem:
    return Problem.from_scenario(example3(steps))


def virtual_swarm(plan: Problem, steps: int, *, period_s: float = 1e-3, window: float = 1.0,
                  delay: Callable[[str, bytes], float] | None = None
                  ) -> tuple[LeaderAgent, list[FollowerAgent]]:
    """Run the step loops of the whole swarm on one virtual-time loop over the in-memory
    network (no lifecycle: see ``etswarm.agents.runner.inprocess`` for the whole runtime)."""
    async def main():
        loop = asyncio.get_running_loop()
        clock = LoopClock()
        net = MemoryNetwork(loop, delay=delay)
        bus = net.session("all")

        def publisher(k: str):
            pub = bus.publisher(k)
            return lambda payload, send_ns: pub.put(payload, encode_send_time(send_ns))

        leader = LeaderAgent(plan.leader(), publish=publisher(key("t", "v")), clock=clock,
                             trace=TraceRecorder(0, steps=steps, n=plan.n))
        fs = [FollowerAgent(plan.follower(i), max_sender=plan.N,
                            publish=publisher(key("t", "eta", i)), clock=clock,
                            trace=TraceRecorder(i, steps=steps, n=plan.n))
              for i in range(1, plan.N + 1)]
        for f in fs:
            for j in plan.in_neighbours(f.id):
                bus.subscribe(key("t", "v") if j == 0 else key("t", "eta", j),
                              f.inbox.sink_for(j))
        sched = StepSchedule(clock.now_ns() + 10**6, period_s * 1e9, window)
        async with asyncio.TaskGroup() as tg:
            tg.create_task(leader.run(sched, steps))
            for f in fs:
                tg.create_task(f.run(sched, steps))
        await clock.wait_until(sched.deadline(steps))
        for f in fs:
            f.finish(steps)
        leader.finish(steps)
        return leader, fs

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        return r.run(main())


def reference(plan: Problem, steps: int) -> SimulationResult:
    """The exact simulation of ``plan`` over ``steps``."""
    return simulate(plan.with_steps(steps))


def random_scenario_toml(N: int, seed: int, *, steps: int, sigma: float = 0.2,
                         alpha: float = 0.25, name: str = "random-digraph") -> str:
    """A scenario of N followers on a random digraph with a spanning tree rooted at the leader."""
    rng = np.random.default_rng(seed)
    edges: set[tuple[int, int]] = set()
    order = rng.permutation(np.arange(1, N + 1))
    for pos, i in enumerate(order):
        parent = 0 if pos == 0 else int(rng.choice([0, *order[:pos]]) if pos < 3
                                        else rng.choice(order[:pos]))
        edges.add((parent, int(i)))
    for _ in range(N):
        j, i = (int(x) for x in rng.integers(1, N + 1, size=2))
        if i != j:
            edges.add((j, i))
    e = ", ".join(f"[{j},{i}]" for j, i in sorted(edges))
    return f'''name = "{name}"
description = "{N} followers on a random digraph (seed {seed})"

[system]
S = [[0.0, 1.0], [-1.0, 0.0]]

[graph]
followers = {N}
edges = [{e}]

[observer]
h = 0.001
mu = 1.5

[trigger]
kind = "exponential"
sigma = {sigma}
alpha = {alpha}

[initial]
v = [1.0, 0.0]
eta = "random"

[run]
steps = {steps}
seed = {seed}
'''


def generated_scenario_toml(N: int, *, graph: str, seed: int, steps: int, mu: float,
                            name: str | None = None) -> str:
    """A scenario whose ``[graph]`` the file generates (``graph``: its ``generate = ...`` lines,
    e.g. ``'generate = "random"\\np = 0.05\\nleader_links = [1, 2, 3]'``): Example 3's leader,
    h = 10 ms, a slow exponential trigger (sigma = 1, alpha = 0.05), random initial estimates."""
    return f"""name = "{name or f'generated-{N}'}"

[system]
S = [[0.0, 1.0], [-1.0, 0.0]]

[graph]
followers = {N}
{graph}
seed = {seed}

[observer]
h = 0.01
mu = {mu}

[trigger]
kind = "exponential"
sigma = 1.0
alpha = 0.05

[initial]
v = [1.0, 0.0]
eta = "random"

[run]
steps = {steps}
seed = {seed}
"""


def stop_all(procs: list) -> None:
    """End the processes this test started (``subprocess.Popen``), by PID: SIGTERM, then
    SIGKILL after 10 s; each wait bounded."""
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def children_of(pid: int) -> list[int]:
    """PIDs whose parent is ``pid`` (from /proc)."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    fields = f.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d))
    return out


def alive(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def assert_exact_or_explained(report: dict, code: int | None = None) -> None:
    """A real-process run's report (``--json``) equals the exact simulator, or, when this loaded
    machine delivered messages late, the replay of what the agents received (verdict
    ``exact given its late deliveries``): the runtime is right either way; ``code`` the exit
    code of ``etswarm run`` (0 in both cases)."""
    assert report["verdict"] in ("exact", "exact given its late deliveries"), \
        f"{report['verdict']}: {report['verdict_reason']}"
    if report["deadline_misses"] == 0:
        assert report["matches_reference"] is True, report["first_difference"]
    if code is not None:
        assert code == 0, report["verdict_reason"]


def ended(proc: subprocess.Popen, timeout: float) -> tuple[int, Any, Any]:
    """``proc``'s exit code, stdout and stderr once it ends; killed (by its PID) and an
    ``AssertionError`` with the tail of its stderr when it does not end within ``timeout`` s."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
        tail = err.decode(errors="replace") if isinstance(err, bytes) else err
        raise AssertionError(f"no end within {timeout:g} s: {tail[-2000:]}") from None
    return proc.returncode, out, err
