r"""An agent's records across its death: checkpoints, and the rejoin of a restarted agent.

* :func:`checkpoint` — the trace as ``.npz`` bytes with the agent's whole state at this step
  (``ckpt_*``: :meth:`~etswarm.protocol.observer.FollowerObserver.snapshot`, or the leader's
  :math:`v`), written atomically to ``--trace-out`` at an injected kill, just before the process
  dies (it loses nothing). While it runs, an agent appends its trace's growth to a journal every
  few seconds (:mod:`.journal`): one killed from outside loses at most that much.
* :func:`rejoin_plan` — a restarted agent (``etswarm agent --rejoin``, spawned by the runner
  when the scenario's kill has a ``restart``) resumes from that checkpoint: it takes the run's
  start from the runner's ``start`` queryable, asks every in-neighbour for its predictor
  (``status`` replies carry :math:`(k_j, l_j, \hat\eta_j(t_{k_j}))`), and rejoins at the planned
  step, or at the first step it can still make if it came up late (the report says which).
  Its own estimate and the predictors of neighbours that do not answer run open loop over the
  gap (:meth:`~etswarm.protocol.observer.FollowerObserver.resume`), as in the per-agent
  reference simulator.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from etswarm.agents.records.trace import TraceRecorder, load_trace
from etswarm.agents.records.validate import trace_byte_limit
from etswarm.agents.runtime.clock import Clock, StepSchedule
from etswarm.agents.transport.base import Transport
from etswarm.agents.transport.queries import fetch_start
from etswarm.protocol.observer import FollowerObserver, LeaderGenerator
from etswarm.protocol.problem import Problem
from etswarm.protocol.wire.control import verify_reply
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import MAX_MAGNITUDE, MessageError, StartMessage
from etswarm.protocol.wire.status import StatusRecord

__all__ = ["checkpoint", "RejoinPlan", "rejoin_plan", "restore_leader",
           "REJOIN_MARGIN"]

#: a late restarted agent rejoins this many steps after the step it came up at
REJOIN_MARGIN = 3


def checkpoint(trace: TraceRecorder, state: FollowerObserver | LeaderGenerator | None
               ) -> bytes:
    """The trace with ``state`` (taken before this step's decision) as ``ckpt_*`` arrays."""
    if isinstance(state, FollowerObserver):
        trace.extra.update({f"ckpt_{k}": v for k, v in state.snapshot().items()})
    elif isinstance(state, LeaderGenerator):
        trace.extra.update({"ckpt_k": np.array(state.k), "ckpt_v": state.v.copy()})
    return trace.to_npz_bytes()


@dataclass
class RejoinPlan:
    """Where a restarted agent picks up: the step, the restored trace, its state."""

    step: int
    planned: int
    trace: TraceRecorder
    snapshot: dict[str, np.ndarray]
    predictions: dict[int, tuple[np.ndarray, int]]


async def _predictions(transport: Transport, run_id: str, problem: Problem, i: int,
                       timeout: float, secret: bytes | None = None
                       ) -> dict[int, tuple[int, int, np.ndarray]]:
    """``{j: (k_j, l_j, x_j)}`` from the ``status`` replies of ``i``'s in-neighbours (with the
    run's control key ``secret``: only replies whose tag verifies, from agents of this run's
    runner)."""
    out: dict[int, tuple[int, int, np.ndarray]] = {}

    async def ask(j: int) -> None:
        for r in await transport.query(key(run_id, "status", j), timeout):
            with contextlib.suppress(MessageError, ValueError):
                if secret is not None:
                    verify_reply(secret, r.key, r.payload, r.attachment)
                st = StatusRecord.decode(r.payload)
                if st.id == j and st.prediction is not None and st.digest == problem.digest \
                        and max(map(abs, st.prediction[2])) <= MAX_MAGNITUDE:
                    at, last, values = st.prediction
                    out[j] = (at, last, np.array(values, dtype=float))

    await asyncio.gather(*(ask(j) for j in problem.in_neighbours(i)))
    return out


async def rejoin_plan(problem: Problem, transport: Transport, *, run_id: str, agent_id: int,
                      trace_path: Path | None, clock: Clock, timeout: float = 10.0,
                      inbound: InboundFilter | None = None
                      ) -> tuple[StartMessage, StepSchedule, RejoinPlan]:
    """The start, the schedule and the :class:`RejoinPlan` of restarted agent ``agent_id``.
    Raises ``RuntimeError`` saying what is missing (no start, no checkpoint, the run is over)."""
    kill = problem.faults.kill_of(agent_id)
    if kill is None or kill.restart is None:
        raise RuntimeError(f"agent {agent_id}: --rejoin, but the plan has no restart for it")
    start = None
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while start is None and loop.time() < deadline:
        start = await fetch_start(transport, run_id, inbound=inbound)   # signed by the runner
        if start is None:
            await asyncio.sleep(0.1)
    if start is None:
        raise RuntimeError(f"agent {agent_id}: no start from the runner within {timeout:g} s")
    if trace_path is None or not trace_path.is_file():
        raise RuntimeError(f"agent {agent_id}: no checkpoint to rejoin from ({trace_path})")
    old = load_trace(trace_path, max_bytes=trace_byte_limit(problem, agent_id))
    snap = {k[5:]: v for k, v in old.items() if k.startswith("ckpt_")}
    if "k" not in snap:
        raise RuntimeError(f"agent {agent_id}: {trace_path} holds no state to resume from")
    schedule = StepSchedule(clock.from_unix(start.epoch_ns), start.period_ns, start.window)
    secret = inbound.control_key if inbound is not None else None
    preds = await _predictions(transport, run_id, problem, agent_id, 2.0, secret) \
        if agent_id else {}
    now = schedule.step_at(clock.now_ns())
    step = max(kill.restart, now + REJOIN_MARGIN, *(at for at, _, _ in preds.values()))
    if step > int(start.steps):
        raise RuntimeError(f"agent {agent_id}: came up at step {now}, too late to rejoin a run "
                           f"of {start.steps} steps")
    E = problem.E
    predictions = {j: (np.linalg.matrix_power(E, step - at) @ x, last)
                   for j, (at, last, x) in preds.items()}
    rec = TraceRecorder.from_trace(old)
    lives = list(rec.meta.get("incarnations", [{"from": 0, "to": int(snap["k"])}]))
    lives.append({"from": step, "to": None})
    rec.meta.update({"incarnations": lives, "rejoined_at_step": step,
                     "rejoin_planned_step": kill.restart, "pid": os.getpid()})
    rec.completed = False
    return start, schedule, RejoinPlan(step, kill.restart, rec, snap, predictions)


def restore_leader(gen: LeaderGenerator, snap: dict[str, np.ndarray], step: int) -> None:
    """The leader resumes at ``step``: :math:`v(t_k) = E^{k - k_d} v(t_{k_d})`."""
    gen.v = np.linalg.matrix_power(gen.E, step - int(snap["k"])) @ np.asarray(snap["v"])
    gen.k = step
