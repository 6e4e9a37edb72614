"""A whole swarm in one process: the real runner and agent lifecycles over the in-memory network.

:func:`run_in_process` runs exactly the code of a real run —
:class:`~etswarm.agents.runner.runner.Runner` and one
:class:`~etswarm.agents.runtime.process.AgentProcess` per agent, with readiness, start, steps, abort
and trace collection — but the agents are tasks on one event loop and the transport is a
:class:`~etswarm.agents.transport.memory.MemoryNetwork`. Under
:class:`~etswarm.agents.runtime.clock.VirtualTimeLoop` (the default) time is virtual: a run of
thousands of steps takes milliseconds and is exactly reproducible, and ``delay(key, payload)`` makes
any publication late on purpose. Tests use it; so can a notebook.
"""

from __future__ import annotations

import asyncio
import logging
import os
from collections.abc import Awaitable, Callable
from pathlib import Path

from etswarm.agents.records.rundir import RunDirectory, make_run_id
from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.agents.runner.runner import AGENT_GRACE_S, RunConfig, Runner, RunProgress, SwarmRun
from etswarm.agents.runtime.clock import LoopClock, VirtualTimeLoop
from etswarm.agents.runtime.host import auto_agents_per_process
from etswarm.agents.runtime.options import AgentOptions
from etswarm.agents.runtime.packed import run_agents_over
from etswarm.agents.runtime.process import run_agent_over
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.control import new_control_key

__all__ = ["TaskLauncher", "run_in_process"]

log = logging.getLogger("etswarm.agent")


class TaskLauncher:
    """Agents as tasks on the running loop, each with its own session of ``network``."""

    def __init__(self, problem: Problem, network: MemoryNetwork, *, run_id: str,
                 run_dir: RunDirectory, ready_timeout: float, control_key: bytes | None = None,
                 agents_per_process: int = 1):
        self.problem, self.network, self.run_id = problem, network, run_id
        self.run_dir, self.ready_timeout = run_dir, ready_timeout
        self.control_key = control_key if control_key is not None else new_control_key()
        self.per_process = agents_per_process
        self.tasks: dict[int, asyncio.Task[int]] = {}
        self.groups: dict[int, tuple[int, ...]] = {}

    def launch(self, ids: list[int]) -> None:
        """Each agent a task with its own session; with ``agents_per_process`` K > 1, K agents
        to a task, session and :class:`~etswarm.agents.runtime.host.HostContext` (a packed host)."""
        loop = asyncio.get_running_loop()
        for j in range(0, len(ids), self.per_process):
            group = tuple(ids[j:j + self.per_process])
            task = loop.create_task(self._agent(group[0]) if self.per_process == 1
                                    else self._host(group))
            for i in group:
                self.tasks[i], self.groups[i] = task, group

    def process_of(self, agent_id: int) -> tuple[int, tuple[int, ...]] | None:
        """A packed host's "process" (this one's PID) and its agents; ``None`` alone."""
        group = self.groups.get(agent_id, (agent_id,))
        return (os.getpid(), group) if len(group) > 1 else None

    async def _host(self, ids: tuple[int, ...]) -> int:
        opts = AgentOptions(agent_id=ids[0], ids=ids, run_id=self.run_id,
                            ready_timeout=self.ready_timeout + AGENT_GRACE_S,
                            trace_dir=self.run_dir.agents, checkpoint_period=0.0,
                            control_key=self.control_key)
        transport = self.network.session(f"host-{ids[0]}-{ids[-1]}")
        try:
            return await run_agents_over(self.problem, opts, transport, LoopClock())
        finally:
            transport.close()

    def relaunch(self, i: int) -> None:
        """A replacement of agent ``i`` that rejoins (``--rejoin``)."""
        self.tasks[i] = asyncio.get_running_loop().create_task(self._agent(i, rejoin=True))
        self.groups[i] = (i,)

    async def _agent(self, i: int, rejoin: bool = False) -> int:
        opts = AgentOptions(agent_id=i, run_id=self.run_id,
                            ready_timeout=self.ready_timeout + AGENT_GRACE_S,
                            trace_out=self.run_dir.trace(i), rejoin=rejoin,
                            checkpoint_period=0.0,  # no worker threads under virtual time
                            control_key=self.control_key)
        transport = self.network.session(f"agent-{i}")
        try:
            return await run_agent_over(self.problem, opts, transport, LoopClock())
        finally:
            transport.close()

    def kill(self, i: int) -> None:
        """End agent ``i`` abruptly (its session closes: its liveliness vanishes); in a packed
        host, with every agent of its host (as SIGKILL of the process)."""
        self.tasks[i].cancel()

    def exited(self) -> dict[int, int]:
        out = {}
        for i, t in self.tasks.items():
            if t.done():
                # cancelled: killed (like SIGKILL, -9); an exception: a crash (1)
                out[i] = -9 if t.cancelled() else 1 if t.exception() is not None \
                    else t.result()
        return out

    def exit_codes(self) -> dict[int, int | None]:
        done = self.exited()
        return {i: done.get(i) for i in self.tasks}

    def last_log_line(self, agent_id: int) -> str:
        t = self.tasks.get(agent_id)
        if t is not None and t.done() and not t.cancelled() and t.exception() is not None:
            return repr(t.exception())
        return ""

    async def wait_all(self, timeout: float) -> bool:
        if not self.tasks:
            return True
        _, pending = await asyncio.wait(set(self.tasks.values()), timeout=timeout)
        return not pending

    def close(self) -> None:
        for t in self.tasks.values():
            t.cancel()


async def run_in_process_async(problem: Problem, cfg: RunConfig, *, out: Path,
                               delay: Callable[[str, bytes], float] | None = None,
                               progress: Callable[[RunProgress], None] | None = None,
                               on_launch: Callable[[TaskLauncher], None] | None = None,
                               view: Callable[[SwarmMonitor], Awaitable[None]] | None = None,
                               network: MemoryNetwork | None = None) -> SwarmRun:
    """:func:`run_in_process` on the running loop (``on_launch`` sees the launcher, e.g. to
    kill an agent later; ``view`` is a live view's task; ``network`` an existing network,
    e.g. one a watcher is attached to)."""
    loop = asyncio.get_running_loop()
    network = network or MemoryNetwork(loop, delay=delay)
    run_id = cfg.run_id or make_run_id(problem.name)
    run_dir = RunDirectory(out)
    run_dir.create(problem, None, overwrite=cfg.overwrite)
    k = cfg.agents_per_process
    launcher = TaskLauncher(problem, network, run_id=run_id, run_dir=run_dir,
                            ready_timeout=cfg.ready_timeout,
                            agents_per_process=auto_agents_per_process(
                                problem.N + 1, os.cpu_count() or 1) if k == "auto" else int(k))
    if on_launch is not None:
        on_launch(launcher)
    transport = network.session("runner")
    try:
        runner = Runner(problem, cfg, run_id=run_id, run_dir=run_dir, transport=transport,
                        launcher=launcher, launch=launcher.launch, clock=LoopClock(),
                        progress=progress, endpoint="memory", view=view,
                        relaunch=launcher.relaunch, control_key=launcher.control_key)
        result = await runner.run()
        result.mode, result.virtual_time = "in-process", isinstance(loop, VirtualTimeLoop)
        return result
    finally:
        transport.close()
        await launcher.wait_all(1.0)
        launcher.close()


def run_in_process(problem: Problem, cfg: RunConfig | None = None, *, out: str | Path,
                   delay: Callable[[str, bytes], float] | None = None,
                   virtual_time: bool = True) -> SwarmRun:
    """Run ``problem`` as an in-process swarm (see the module docstring); files go to ``out``."""
    factory = VirtualTimeLoop if virtual_time else None
    with asyncio.Runner(loop_factory=factory) as r:
        return r.run(run_in_process_async(problem, cfg or RunConfig(), out=Path(out),
                                          delay=delay))
