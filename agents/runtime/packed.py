"""A packed host's entry: K agents of one run in this process (:func:`run_agents_over`).

``python -m etswarm.agents PLAN --ids 3-40 ...`` (spawned by ``etswarm run --agents-per-process
K``, or by ``etswarm host`` on another machine) runs every agent of ``--ids`` as its own
:class:`~etswarm.agents.runtime.process.AgentProcess` over the process's one session and one
:class:`~etswarm.agents.runtime.host.HostContext` (one loop, one timer, one liveliness watch, one
data intake: each publication received and decoded once, however many of its agents need it). Agent
``i``'s trace is ``--trace-dir``/agent-<i>.npz. An injected kill ends agent ``i`` only: it
checkpoints its trace and undeclares its keys (its liveliness token vanishes), the others run on;
a planned restart comes back as its own single-agent process (``--rejoin``), started by the
runner. Before anything is declared the host checks that none of its agents is already in the
run (another host, or the runner's own agents, would run it twice): exit code 2.
"""

from __future__ import annotations

import asyncio
import logging

from etswarm.agents.runtime.clock import Clock
from etswarm.agents.runtime.host import HostContext
from etswarm.agents.runtime.options import EXIT_FAILED, EXIT_KILLED, EXIT_OK, AgentOptions
from etswarm.agents.runtime.process import run_agent_over
from etswarm.agents.transport.base import Transport
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.idranges import format_ids
from etswarm.protocol.wire.keys import RUNNER

__all__ = ["run_agents_over", "host_exit_code", "EXIT_DUPLICATE", "DUPLICATE_WAIT_S"]

log = logging.getLogger("etswarm.agent")

#: a host whose agents are already in the run exits with this code (bad input)
EXIT_DUPLICATE = 2
#: how long a host listens for its own ids before it declares them (after the runner is seen)
DUPLICATE_WAIT_S = 0.3


def host_exit_code(codes: dict[int, int]) -> int:
    """A host's exit code from its agents': the worst of those not killed as planned
    (:data:`~etswarm.agents.runtime.options.EXIT_KILLED` ends an agent, not the host); all killed:
    ``EXIT_KILLED``."""
    rest = [c for c in codes.values() if c != EXIT_KILLED]
    if not rest:
        return EXIT_KILLED if codes else EXIT_OK
    bad = [c for c in rest if c != EXIT_OK]
    return max(bad) if bad else EXIT_OK


async def _duplicates(host: HostContext, opts: AgentOptions) -> list[int]:
    """The host's ids that already have a liveliness token in the run (seen once the runner's
    is, within ``opts.ready_timeout``)."""
    pres = host.presence
    host.watch_run(opts.run_id)
    try:
        async with asyncio.timeout(opts.ready_timeout):
            await pres.wait_for("alive", {RUNNER})
    except TimeoutError:
        return []            # the agents' own readiness wait says who is missing
    await asyncio.sleep(DUPLICATE_WAIT_S)
    return [i for i in opts.hosted() if pres.has("alive", i)]


async def run_agents_over(problem: Problem, opts: AgentOptions, transport: Transport,
                          clock: Clock) -> int:
    """Every agent of ``opts.hosted()`` over ``transport`` (closed by the caller), on one
    :class:`HostContext`; the host's exit code (:func:`host_exit_code`)."""
    ids = opts.hosted()
    host = HostContext(transport, clock, name=f"host of agents {format_ids(ids)}"
                       if len(ids) > 1 else None, agents=len(ids))
    if opts.ids:
        dup = await _duplicates(host, opts)
        if dup:
            log.error("agents %s are already in run %s (the runner or another host runs them): "
                      "give --ids that the runner leaves to remote hosts (its --remote)",
                      format_ids(dup), opts.run_id)
            return EXIT_DUPLICATE
        log.info("host of agents %s: one session, one step loop", format_ids(ids))
    try:
        codes = await asyncio.gather(*(run_agent_over(problem, opts.for_agent(i), transport,
                                                      clock, host) for i in ids))
    except Exception:  # noqa: BLE001 - a bug in one agent: the host fails, loudly
        log.exception("host of agents %s failed", format_ids(ids))
        return EXIT_FAILED
    return host_exit_code(dict(zip(ids, codes, strict=True)))
