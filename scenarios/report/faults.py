"""What faults and deaths did to a swarm run: the reference it is checked against, and the
report's ``faults``, ``incidents`` and ``partial`` parts (``docs/faults.md``).

* :func:`reference_problem` — the problem the run is compared with: the scenario's faults, each
  restart at the step the agent really rejoined, and every unplanned death as a kill at the step
  after the last one the agent was known to reach (its trace, its broadcasts, its telemetry).
* :func:`fault_effects` — each fault next to its effect: messages dropped and delayed on the
  links a rule covers; for a kill, when the agent died, how fast the runner noticed, when it
  rejoined and its error then; and the final error against the same run without faults.
* :func:`compared_steps` — for a partial run, the steps every agent reached (the comparison
  covers those; a follower left out for want of a usable record does not count).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from etswarm.agents.runner.collect import steps_reached
from etswarm.agents.runner.runner import SwarmRun
from etswarm.agents.runtime.agent import RX_DROPPED
from etswarm.protocol.faults import DROPPED, AgentKill, FaultPlan
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import SimulationResult

__all__ = ["reference_problem", "fault_effects", "compared_steps", "assumed_deaths"]


def assumed_deaths(run: SwarmRun) -> dict[int, int]:
    """``{agent: step}`` of the unplanned deaths, as kills for the reference.

    An agent known to have completed ``b`` steps (its trace, its telemetry) and last heard
    broadcasting at step ``l`` died at the latest of ``b`` and ``l + 1``: to everybody else a
    follower that does not broadcast is indistinguishable from a dead one (their predictors of
    it run open loop either way), so any step in between gives the same reference.
    """
    out: dict[int, int] = {}
    planned = {k.agent for k in run.problem.faults.kills}
    for inc in run.incidents:
        i = int(inc["agent"])
        if i in planned or i in out:
            continue
        tr = run.traces[i]
        base = max(steps_reached(tr), int(inc.get("step", 0)))
        last = int(tr["tx_step"].max()) if len(tr["tx_step"]) else -1
        out[i] = min(max(base, last + 1, 1), run.steps)
    return out


def reference_problem(run: SwarmRun) -> Problem:
    """``run.problem`` with its faults as they happened (module docstring)."""
    p = run.problem
    plan = p.faults
    for k in plan.kills:
        step = run.traces[k.agent]["meta"].get("rejoined_at_step")
        if k.restart is not None:
            plan = plan.with_restart(k.agent, int(step)) if step is not None else \
                FaultPlan(plan.links, tuple(AgentKill(x.agent, x.step) if x.agent == k.agent
                                            else x for x in plan.kills), plan.seed)
    extra = tuple(AgentKill(i, s) for i, s in sorted(assumed_deaths(run).items()))
    if extra:
        plan = FaultPlan(plan.links, plan.kills + extra, plan.seed)
    return p if plan == p.faults else dataclasses.replace(p, faults=plan)


def compared_steps(run: SwarmRun) -> int:
    """The last step every agent that ended alive reached (``run.steps`` for a whole run),
    and before any agent's estimate went beyond what the wire carries (a divergent run: its
    broadcasts stop there, ``meta["diverged_at_step"]``)."""
    upto = run.steps
    if run.partial is not None:
        dead = {int(inc["agent"]) for inc in run.incidents} | set(run.left_out)
        upto = min((steps_reached(t) for i, t in run.traces.items() if i not in dead),
                   default=0)
    diverged = [int(t["meta"]["diverged_at_step"]) for t in run.traces.values()
                if t["meta"].get("diverged_at_step") is not None]
    return min([upto, *(d - 1 for d in diverged)])


def _link_effects(run: SwarmRun, rule: int) -> dict[str, Any]:
    """Messages received on the links of ``rule``: how many it dropped (as the receivers
    recorded) and delayed (by the same pure rule), and by how much on average."""
    plan = run.problem.faults
    f = plan.links[rule]
    matched = dropped = 0
    delays: list[int] = []
    for i in range(1, run.problem.N + 1):
        if f.dst is not None and f.dst != i:
            continue
        t = run.traces[i]
        for snd, stp, app in zip(t["rx_sender"].tolist(), t["rx_step"].tolist(),
                                 t["rx_applied_step"].tolist(), strict=True):
            if not f.matches(snd, i):
                continue
            matched += 1
            fate = plan.rule_fate(rule, snd, i, stp)
            if app == RX_DROPPED and fate == DROPPED:
                dropped += 1
            elif fate > 0:
                delays.append(fate)
    return {"messages": matched, "dropped": dropped, "delayed": len(delays),
            "mean_delay_steps": float(np.mean(delays)) if delays else 0.0}


def _kill_effects(run: SwarmRun, kill: AgentKill) -> dict[str, Any]:
    t = run.traces[kill.agent]
    meta = t["meta"]
    inc = next((x for x in run.incidents if int(x["agent"]) == kill.agent), None)
    out: dict[str, Any] = {"died_at_step": meta.get("killed_at_step"),
                           "noticed_after_ms": inc.get("detection_ms") if inc else None,
                           "rejoined_at_step": meta.get("rejoined_at_step"),
                           "restart_planned": kill.restart}
    if kill.agent > 0:
        v = run.traces[0]["v"]
        err = np.linalg.norm(t["eta"] - v, axis=1)
        r = meta.get("rejoined_at_step")
        out["error_at_death"] = float(err[kill.step]) if np.isfinite(err[kill.step]) else None
        out["error_at_rejoin"] = float(err[int(r)]) if r is not None else None
        out["final_error"] = float(err[-1]) if np.isfinite(err[-1]) else None
    return out


def fault_effects(run: SwarmRun, clean: SimulationResult | None) -> list[dict[str, Any]]:
    """Each fault of the scenario next to its effect in this run (module docstring)."""
    plan = run.problem.faults
    out: list[dict[str, Any]] = []
    for r, f in enumerate(plan.links):
        out.append({"fault": f.describe(), "kind": "link", "effect": _link_effects(run, r)})
    for k in plan.kills:
        out.append({"fault": k.describe(), "kind": "kill", "effect": _kill_effects(run, k)})
    if out and clean is not None:
        out.append({"fault": "all of the above", "kind": "total",
                    "effect": {"final_error_without_faults": clean.final_error}})
    return out
