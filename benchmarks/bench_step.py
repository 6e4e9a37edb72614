"""CPU per follower-step, in process: the agents' own step code without the network.

K :class:`~etswarm.agents.runtime.agent.FollowerAgent` s (each with its observer, trace recorder and
inbound filter) are stepped in lockstep on a minimal virtual clock through the step functions a
packed host's :class:`~etswarm.agents.runtime.steps.StepLoop` calls (``at_tick``, ``at_deadline``;
an older tree's ``run()`` coroutines are resumed once per tick), so what is timed is exactly a
follower's step —
inbox drain, :class:`~etswarm.protocol.wire.inbound.InboundFilter`, observer decide / receive /
update, trigger check, broadcast encode, trace recording — and none of an event loop's or a
timer's wake-up (in a packed host one timer wakes K agents; that cost is measured apart, per
wake, on a real ``timerfd``). Publications go straight into the listeners' inboxes (what the
Zenoh callback does: an append), the leader's samples are encoded before the clock starts.
So the figure is the lower bound of a packed host's CPU per follower-step (target there:
<= 30 µs). CPU time is ``time.process_time`` over the whole run, the best of 5 rounds (other
processes on the machine only ever add to it).

Rows: Example 3 (4 followers, n = 2, 2 of them hear the leader every step), a random digraph
of 50 followers (n = 2), 100 busy followers (a generated random digraph, events at about a third
of the steps) stepped as one packed host with a copy of each publication per follower and with
the process's one data intake (issue 16: one decode per publication), the observer alone
(decide + update), the cost of one clock wake-up (timerfd, asyncio), the telemetry encode,
and an agent process's start-up CPU (import to ready-to-step: ``python -c`` of the agent's
imports, measured in a child).

``python -m benchmarks.bench_step --tree DIR`` runs the same measures on another checkout of
the project (e.g. an older commit in a temporary worktree), for before/after figures on the
same machine in the same minute.
"""

from __future__ import annotations

import asyncio
import contextlib
import resource
import subprocess
import sys
import time
from collections.abc import Generator
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
ROUNDS = 5


class _Tick:
    """An awaitable that suspends a step coroutine once (the driver resumes it)."""

    def __await__(self) -> Generator[None, None, None]:
        yield None


class LockstepClock:
    """A virtual clock whose waits suspend until the driver moves time on (no event loop)."""

    def __init__(self) -> None:
        self.t = 0

    def now_ns(self) -> int:
        return self.t

    def from_unix(self, unix_ns: int) -> int:
        return int(unix_ns)

    def unix_now_ns(self) -> int:
        return self.t

    async def wait_until(self, t_ns: int) -> int:
        while self.t < t_ns:
            await _Tick()
        return self.t

    def close(self) -> None:
        pass


def lockstep_cpu(problem: Any, steps: int, shared: bool = False
                 ) -> tuple[float, int, int] | None:
    """Step every follower of ``problem`` for ``steps`` steps; (CPU s, follower-steps, events).
    ``shared``: all followers in one process with one data intake (issue 16: each publication
    handed to the process once, decoded once; ``None`` on a tree without it), else each
    follower receives and decodes its own copy (as K separate subscriptions did)."""
    from etswarm.agents.records.trace import TraceRecorder
    from etswarm.agents.runtime.agent import FollowerAgent
    from etswarm.protocol.wire.messages import VectorMessage, encode_send_time

    period = 1_000_000
    clock = LockstepClock()
    agents: dict[int, FollowerAgent] = {}
    listeners = {j: problem.out_neighbours(j) for j in range(problem.N + 1)}
    intake: Any = None
    if shared:
        try:
            from etswarm.agents.runtime.intake import Intake, Mailbox
        except ImportError:
            return None
        intake = Intake(n=problem.n, max_sender=problem.N)

    def publisher(j: int) -> Any:
        if intake is not None:
            sink = intake.inbox.sink_for(j)
            return lambda payload, send_ns: sink(payload, encode_send_time(send_ns), clock.t)

        def publish(payload: bytes, send_ns: int) -> None:
            att = encode_send_time(send_ns)
            for i in listeners[j]:
                agents[i].inbox.sink_for(j)(payload, att, clock.t)
        return publish

    for i in range(1, problem.N + 1):
        kw: dict[str, Any] = {}
        trace = TraceRecorder(i, steps=steps, n=problem.n)
        if intake is not None:
            kw["mailbox"] = box = Mailbox(i, trace.rejects, intake)
            for j in problem.in_neighbours(i):
                intake.listen(j, box)
        agents[i] = FollowerAgent(problem.follower(i), max_sender=problem.N,
                                  publish=publisher(i), clock=clock, trace=trace, **kw)
    sinks = [intake.inbox.sink_for(0)] if intake is not None else \
        [agents[i].inbox.sink_for(0) for i in listeners[0]]
    gen = problem.leader()
    samples = []
    for _ in range(steps + 1):
        samples.append((VectorMessage.from_broadcast(gen.sample()).encode(),
                        encode_send_time(1)))
        gen.advance()
    from etswarm.agents.runtime.clock import StepSchedule

    sched = StepSchedule(period, period, 1.0)
    followers = list(agents.values())

    def tick(k: int) -> None:                 # t_k: the leader's sample reaches its listeners
        clock.t = sched.tick(k)
        payload, att = samples[k]
        for s in sinks:
            s(payload, att, clock.t)

    if hasattr(FollowerAgent, "at_tick"):     # step functions, as a packed host's StepLoop
        settled = hasattr(FollowerAgent, "settled")
        if settled and shared:                 # one observer bank, as a packed host's
            from etswarm.protocol.observer import ObserverBank
            ObserverBank.gather([a.obs for a in followers])
        for a in followers:
            a.begin(sched, steps)
        t0 = time.process_time()
        for k in range(steps + 1):
            tick(k)
            for a in followers:
                a.at_tick(k, clock.t)
            if k < steps:
                for a in followers:
                    a.at_deadline(k)
                if settled:
                    for a in followers:
                        a.settled(k)
        cpu = time.process_time() - t0
        for a in followers:
            a.complete()
    else:                                      # an older tree: each agent its own coroutine
        coros = [a.run(sched, steps) for a in followers]
        t0 = time.process_time()
        for k in range(steps + 1):
            tick(k)
            for c in coros:
                with contextlib.suppress(StopIteration):
                    c.send(None)
        cpu = time.process_time() - t0
        for c in coros:
            c.close()
    events = sum(len(a.trace.tx) for a in agents.values())
    return cpu, problem.N * steps, events


def observer_cpu(problem: Any, steps: int) -> float:
    """µs of CPU per decide + update of one observer with no messages (the quiet step)."""
    obs = [problem.follower(i) for i in range(1, problem.N + 1)]
    t0 = time.process_time()
    for _ in range(steps):
        for o in obs:
            o.decide()
            o.update()
    return (time.process_time() - t0) / (steps * len(obs)) * 1e6


def batch_cpu(problem: Any, steps: int) -> tuple[float, float] | None:
    """µs of CPU per quiet step of the followers that do not hear the leader: stepped every
    tick (decide + update) and in batches (``lookahead`` until the next broadcast, ``commit``,
    then that step per tick); ``None`` on an older tree without batches."""
    ids = [i for i in range(1, problem.N + 1) if 0 not in problem.in_neighbours(i)]
    tick = [problem.follower(i) for i in ids]
    if not hasattr(tick[0], "lookahead"):
        return None
    t0 = time.process_time()
    for o in tick:
        for _ in range(steps):
            o.decide()
            o.update()
    per_tick = time.process_time() - t0
    batch = [problem.follower(i) for i in ids]
    t0 = time.process_time()
    for o in batch:
        while o.k < steps:
            run = o.lookahead(steps - o.k)
            o.commit(run, run.quiet)
            if o.k < steps:
                o.decide()
                o.update()
    batched = time.process_time() - t0
    for a, b in zip(tick, batch, strict=True):
        assert a.eta.tobytes() == b.eta.tobytes() and a.events == b.events
    return per_tick / (steps * len(ids)) * 1e6, batched / (steps * len(ids)) * 1e6


def wake_cpu(ticks: int = 2000, period_ns: int = 200_000) -> float:
    """µs of CPU per wake-up of an asyncio loop on the agents' clock (``real_clock``)."""
    from etswarm.agents.runtime.clock import real_clock

    async def main() -> float:
        clock = real_clock()
        try:
            t = clock.now_ns() + period_ns
            c0 = time.process_time()
            for k in range(ticks):
                await clock.wait_until(t + k * period_ns)
            return (time.process_time() - c0) / ticks * 1e6
        finally:
            clock.close()

    return asyncio.run(main())


def telemetry_cpu(problem: Any, count: int = 2000) -> float:
    from etswarm.agents.records.trace import TraceRecorder
    from etswarm.agents.runtime.agent import FollowerAgent

    a = FollowerAgent(problem.follower(1), max_sender=problem.N, publish=lambda p, t: None,
                      clock=LockstepClock(), trace=TraceRecorder(1, steps=10, n=problem.n))
    a.latencies.extend(range(1000, 1512))
    t0 = time.process_time()
    for _ in range(count):
        a.telemetry().encode()
    return (time.process_time() - t0) / count * 1e6


#: what an agent process does before it is ready to step (``python -m etswarm.agents
#: RUN/plan.npz``): import its modules, load the plan, build its observer, open and close a
#: Zenoh session (loopback, no peers)
_STARTUP = """
import resource, sys
from etswarm.agents.cli import load_any_plan
import etswarm.agents.runtime.process, etswarm.agents.transport.zenoh_session
from etswarm.agents.transport.zenoh_config import make_config
import zenoh
p = load_any_plan({plan!r})
p.follower(1)
zenoh.open(make_config()).close()
u, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
print(u.ru_utime + u.ru_stime + c.ru_utime + c.ru_stime, len(sys.modules))
"""


def startup_cpu(tree: Path) -> tuple[float, int]:
    """CPU s (best of 5; its child processes included) of a fresh interpreter doing an
    agent's start-up, and its module count."""
    import tempfile

    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import load_scenario

    with tempfile.TemporaryDirectory() as d:
        plan = Path(d) / "plan.npz"
        Problem.from_scenario(load_scenario(ROOT / "scenarios" / "library" /
                                            "paper-example-3.toml")).save(plan)
        code = _use_tree_code(tree) + _STARTUP.format(plan=str(plan))
        runs = []
        for _ in range(5):
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                 check=True, cwd=d)
            cpu, mods = out.stdout.split()[-2:]
            runs.append((float(cpu), int(mods)))
    return min(runs)


def _use_tree_code(tree: Path) -> str:
    if tree.resolve() == ROOT:
        return ""
    return (f"import sys, types\np = types.ModuleType('etswarm')\n"
            f"p.__path__ = [{str(tree / 'etswarm')!r}, {str(tree)!r}]\n"
            "sys.modules['etswarm'] = p\n")


def use_tree(tree: Path) -> None:
    """Import ``etswarm`` from another checkout (its ``protocol/``, ``agents/`` folders)."""
    exec(_use_tree_code(tree), {})   # noqa: S102 - a fixed snippet, our own paths


def run(tree: Path = ROOT) -> list[dict[str, Any]]:
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import load_scenario, parse_scenario

    sys.path.insert(0, str(ROOT / "tests" / "kits"))
    from swarmkit import generated_scenario_toml, random_scenario_toml

    ex3 = Problem.from_scenario(load_scenario(ROOT / "scenarios" / "library" /
                                              "paper-example-3.toml"), steps=4000)
    rnd = Problem.from_scenario(parse_scenario(random_scenario_toml(50, seed=11, steps=400)))
    rows: list[dict[str, Any]] = []
    for name, prob, steps in (("Example 3 (4 followers)", ex3, 4000),
                              ("random digraph, 50 followers", rnd, 400)):
        per, ev = [], 0
        for _ in range(ROUNDS):
            cpu, fsteps, ev = lockstep_cpu(prob, steps)  # type: ignore[misc]
            per.append(cpu / fsteps * 1e6)
        rows.append({"name": f"follower-step CPU, {name}", "value": min(per),
                     "unit": "us", "target": "<= 30 us", "ok": min(per) <= 30,
                     "events": ev})
    # issue 16: a busy swarm (about a third of the steps are events) stepped as one packed
    # host, with each follower receiving its own copy, then with the process's one intake
    busy = Problem.from_scenario(parse_scenario(generated_scenario_toml(
        100, graph='generate = "random"\np = 0.05\nleader_links = [1, 2, 3]', seed=11,
        steps=100, mu=17.0)))
    for shared, how in ((False, "a copy per follower"), (True, "one intake per process")):
        per = []
        for _ in range(ROUNDS):
            got = lockstep_cpu(busy, 100, shared=shared)
            if got is None:
                break
            cpu, fsteps, ev = got
            per.append(cpu / fsteps * 1e6)
        if per:
            rows.append({"name": f"follower-step CPU, 100 busy followers, {how}",
                         "value": min(per), "unit": "us", "events": ev})
    rows.append({"name": "observer decide+update (quiet step), Example 3",
                 "value": min(observer_cpu(ex3, 2000) for _ in range(ROUNDS)),
                 "unit": "us"})
    b = batch_cpu(ex3, 4000)
    if b is not None:
        rows.append({"name": "quiet step, Example 3 followers 3-4, every tick", "value": b[0],
                     "unit": "us"})
        rows.append({"name": "quiet step, same, in batches (lookahead + commit)",
                     "value": b[1], "unit": "us"})
    rows.append({"name": "clock wake-up (timerfd + asyncio), per tick",
                 "value": wake_cpu(), "unit": "us"})
    rows.append({"name": "telemetry build + encode, per message",
                 "value": telemetry_cpu(ex3), "unit": "us"})
    cpu, mods = startup_cpu(tree)
    rows.append({"name": "agent start-up CPU (imports, plan, session)", "value": cpu,
                 "unit": "s", "modules": mods})
    ru = resource.getrusage(resource.RUSAGE_SELF)
    rows.append({"name": "bench process max RSS", "value": ru.ru_maxrss / 1024, "unit": "MiB"})
    return rows


if __name__ == "__main__":
    args = sys.argv[1:]
    where = ROOT
    if args[:1] == ["--tree"]:
        where = Path(args[1]).resolve()
        use_tree(where)
    import etswarm.agents.runtime.agent as _agent

    print(f"# etswarm from {Path(_agent.__file__).parent.parent}")
    for r in run(where):
        print(f"{r['name']:<52} {r['value']:>10.4g} {r['unit']}")
