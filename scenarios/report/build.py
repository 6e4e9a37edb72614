r"""The report of a swarm run: theory (Theorem 3) against what the processes measured.

:func:`build_report` turns a :class:`~etswarm.agents.runner.runner.SwarmRun` into the one typed
report (:class:`~etswarm.scenarios.report.model.SwarmReport`, whose parts and keys
:mod:`.model` documents), :func:`write_run_files` writes it and the run directory's tables,
and :func:`~etswarm.scenarios.report.render.render_report` prints it with rich. Keys
(``--json``):

* as ``etswarm simulate --json``: ``steps``, ``events`` (per follower id, after the
  :math:`t_0` event; ``events_with_t0`` with it: :mod:`etswarm.protocol.sim.counts`),
  ``total_events``, ``periodic_broadcasts`` (:math:`N\cdot` steps), ``gamma``, ``beta``,
  ``s_star``, ``bound_violations``, ``bound_vacuous``, ``min_inter_event_steps``,
  ``final_error`` (:math:`\max_i\|\eta_i(t_K) - v(t_K)\|`);
* ``deadline_misses`` (broadcasts and samples applied after their step), ``latency_us``
  (``p50``, ``p99``, ``max``, ``count``: publish to the receiver's Zenoh callback),
  ``tick_jitter_us`` (wake-up lateness of the step timer), ``agents`` (processes),
  ``matches_reference`` (bool: same events, same steps, estimates within the relative
  tolerance :math:`|a-b|\le` ``RTOL`` :math:`\max(|a|,|b|)+` ``ATOL``, see :func:`close`)
  and ``first_difference`` (``null`` or where the swarm and
  :func:`etswarm.protocol.sim.simulator.simulate` first differ); when messages were late,
  ``matches_replay`` and ``replay_first_difference``: the same comparison against the
  per-agent reference fed the deliveries the agents observed (:func:`replay_check`; ``null``
  when nothing was late or no replay can be made); ``verdict`` and ``verdict_reason``: all of
  it in one word and one sentence (:mod:`.verdict`);
* ``per_follower`` (events, inter-event steps min/mean/max, smallest margin over the bound
  :math:`s(k,h)`, violations, late-time minimum step vs :math:`s^*(h)`), ``bound``,
  ``broadcasts`` (sent vs periodic, count and bytes, saving), ``error`` (over time), ``run``;
* ``partial`` (``null``, or why the run is incomplete: then the comparison covers the
  ``compared_steps`` every live agent reached), ``steps_done`` (per agent), ``incidents`` (the
  deaths the runner saw), ``dead_agents``, ``faults`` (each injected fault next to its effect,
  :mod:`.faults`), ``trace_sources`` (reply, file or wire per agent);
* ``rejects``: the messages the agents and the runner refused
  (:mod:`etswarm.protocol.wire.inbound`): ``total``, ``by_reason`` (every
  :class:`~etswarm.protocol.wire.rejects.Reason`, zeros included), ``per_agent`` (by agent id:
  ``total`` and the non-zero ``by_reason``) and ``runner`` (the same for the runner). A trace
  written before reasons were recorded counts its ``invalid`` as ``unclassified``;
* ``forced``, ``forced_reasons`` (a run of ``etswarm run``: it ran a refused problem with
  ``--force``), ``run.secure``;
* ``left_out`` (by follower id: why it has no usable record — every one was refused by
  :mod:`etswarm.agents.records.validate`, or none was found): such a follower is not compared,
  its ``per_follower`` row says ``left_out``, ``partial`` names it, and ``matches_reference``
  is ``null`` (not checked) unless the followers that were checked already differ (``false``);
  ``matches_replay`` is ``null`` (its deliveries are unknown); ``records_refused`` (by agent
  id: each record refused, also when another one of that agent's was used).

The reference is the per-agent simulator (:func:`~etswarm.protocol.sim.reference.
simulate_agents`: the same calls as the agents, so a correct run matches it to rounding) with
the faults as they happened; the vectorised simulator for swarms too large for it
(:data:`PER_AGENT_BUDGET`), which rounds differently: over long runs the event-triggered
dynamics amplify rounding between events (docs/swarm.md).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
from collections.abc import Callable
from typing import Any

import numpy as np

from etswarm.agents.records.atomic import write_failure
from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.runner import SwarmRun
from etswarm.protocol.faults import FaultPlan
from etswarm.protocol.sim.counts import (
    broadcast_saving,
    events_after_t0,
    events_with_t0,
    periodic_after_t0,
    periodic_with_t0,
)
from etswarm.protocol.sim.reference import simulate_agents
from etswarm.protocol.sim.result import NonFiniteStateError, SimulationResult
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.wire.messages import vector_size
from etswarm.protocol.wire.rejects import Reason
from etswarm.scenarios.report.faults import compared_steps, fault_effects, reference_problem
from etswarm.scenarios.report.model import SwarmReport
from etswarm.scenarios.report.parts import (
    Broadcasts,
    Comparison,
    ErrorSeries,
    Forcing,
    Jitter,
    Latency,
    Records,
    ReferenceInfo,
    RunInfo,
    Security,
    Timing,
)
from etswarm.scenarios.results.jsonout import dumps
from etswarm.scenarios.results.simulation import check_against_bound, run_summary
from etswarm.scenarios.results.summary import BoundAtEvents, FollowerRow

__all__ = ["build_report", "write_run_files", "reference_check",
           "swarm_events", "swarm_errors", "swarm_result", "TOLERANCE", "RTOL", "ATOL", "close",
           "reference_for", "PER_AGENT_BUDGET", "rejects_report"]

#: estimates agree with the reference simulator when |a - b| <= RTOL max(|a|, |b|) + ATOL:
#: relative, so a correct run whose errors diverge to 1e20 (a forced pathological h) matches
RTOL = 1e-9
ATOL = 1e-12
TOLERANCE = RTOL   # the name of earlier versions
#: the per-agent reference is used up to this many follower-steps (N * K), ~10 s of Python
PER_AGENT_BUDGET = 2_000_000


def close(a: np.ndarray, b: np.ndarray, scale: np.ndarray | float = 0.0) -> np.ndarray:
    r"""Elementwise ``|a - b| <= RTOL max(|a|, |b|, scale) + ATOL`` (``False`` where not finite).

    ``scale`` is the magnitude of the quantities ``a`` and ``b`` are computed from: an error
    norm :math:`\|\eta_i - v\|` carries the rounding of :math:`\eta_i` and :math:`v`, so it
    is compared relative to :math:`\max(\|\eta_i\|, \|v\|)` — the relative tolerance of the
    estimates themselves.
    """
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        mag = np.maximum(np.maximum(np.abs(a), np.abs(b)), scale)
        return np.abs(a - b) <= RTOL * mag + ATOL


def reference_for(run: SwarmRun, steps: int | None = None) -> tuple[SimulationResult, str]:
    """The reference simulation of ``run`` (over its first ``steps``: a partial run's) and which
    simulator made it (module docstring); for a divergent run (forced), up to the last step
    whose state is finite."""
    p = reference_problem(run)
    if steps is not None and steps < p.steps:
        p = p.with_steps(steps)
    sim = simulate_agents if p.faults or p.N * p.steps <= PER_AGENT_BUDGET else simulate
    kind = "per-agent" if sim is simulate_agents else "vectorised"
    try:
        return sim(p), kind
    except NonFiniteStateError as exc:
        return sim(p.with_steps(max(0, exc.step - 1))), f"{kind}, until step {exc.step - 1}"


def observed_deliveries(run: SwarmRun) -> dict[int, dict[tuple[int, int], int]]:
    """What each follower applied and when, from its trace (``rx_sender``, ``rx_step``,
    ``rx_applied_step``): the schedule :func:`simulate_agents` replays."""
    out: dict[int, dict[tuple[int, int], int]] = {}
    for i in range(1, run.problem.N + 1):
        t = run.traces[i]
        out[i] = {(int(j), int(m)): int(a) for j, m, a in
                  zip(t["rx_sender"], t["rx_step"], t["rx_applied_step"], strict=True)}
    return out


def replay_check(run: SwarmRun, upto: int) -> tuple[bool | None, dict[str, Any] | None]:
    """``matches_replay`` and ``replay_first_difference``: the swarm against the per-agent
    reference fed the deliveries the agents observed (late ones at the step that applied them).
    ``None`` when there is nothing to replay (no message was late), or no replay to make (a
    killed agent, a divergent or too large run)."""
    p = reference_problem(run)
    if p.faults.kills or p.N * p.steps > PER_AGENT_BUDGET:
        return None, None
    try:
        ref = simulate_agents(p.with_steps(upto) if upto < p.steps else p,
                              deliveries=observed_deliveries(run))
    except NonFiniteStateError:
        return None, None
    ok, first, _ = reference_check(run, ref, upto)
    return ok, first


def swarm_events(run: SwarmRun) -> list[np.ndarray]:
    """Each follower's event steps (including step 0), from its trace."""
    return [np.asarray(run.traces[i]["tx_step"], dtype=np.int64)
            for i in range(1, run.problem.N + 1)]


def swarm_errors(run: SwarmRun) -> np.ndarray:
    r""":math:`\|\eta_i(t_k) - v(t_k)\|`, shape (K+1, N), from the traces."""
    v = run.traces[0]["v"]
    with np.errstate(over="ignore", invalid="ignore"):     # a divergent (forced) run
        return np.stack([np.linalg.norm(run.traces[i]["eta"] - v, axis=1)
                         for i in range(1, run.problem.N + 1)], axis=1)


def _pct(x: np.ndarray, q: float) -> float | None:
    return float(np.percentile(x, q)) if x.size else None


def swarm_result(run: SwarmRun) -> SimulationResult:
    """The swarm's outcome as a :class:`~etswarm.protocol.sim.result.SimulationResult` (from
    its traces; a follower's forced broadcasts from ``tx_forced``, its dead steps where its
    estimate is NaN)."""
    N = run.problem.N
    f = [run.traces[i] for i in range(1, N + 1)]
    eta = np.stack([t["eta"][-1] for t in f])
    eta_hat = np.stack([t["eta_hat"] if "eta_hat" in t else t["eta"][-1] for t in f])
    forced = tuple(np.asarray(t["tx_step"])[np.asarray(t.get("tx_forced", np.zeros(0)),
                                                        dtype=bool)]
                   if len(t.get("tx_forced", ())) == len(t["tx_step"]) else
                   np.zeros(0, dtype=np.int64) for t in f)
    err = swarm_errors(run)
    alive = np.isfinite(err)
    # t0 is every follower's 0-th event (the plan holds its value); one that never got there
    # (a run stopped before t0) has just that
    events = tuple(ev if ev.size and ev[0] == 0 else np.concatenate([[0], ev]).astype(np.int64)
                   for ev in swarm_events(run))
    return SimulationResult(steps=run.steps, h=run.problem.h, followers=N,
                            event_steps=events, eta=eta,
                            v=np.array(run.traces[0]["v"][-1]), error=err,
                            eta_hat=eta_hat,
                            forced_steps=forced if any(len(x) for x in forced) else None,
                            alive=None if alive.all() else alive)


def reference_check(run: SwarmRun, ref: SimulationResult, upto: int | None = None
                    ) -> tuple[bool, dict[str, Any] | None, float]:
    """Compare the swarm with the reference: ``(matches, first_difference, max_eta_diff)``,
    over steps ``<= upto`` (default: all) and where both have an estimate (a dead agent has
    none)."""
    first: dict[str, Any] | None = None
    K = run.steps if upto is None else upto
    out = np.array([i in run.left_out for i in range(1, run.problem.N + 1)])  # not checked
    for i, (mine, theirs) in enumerate(zip(swarm_events(run), ref.event_steps, strict=True),
                                       start=1):
        if out[i - 1]:
            continue
        mine, theirs = np.asarray(mine), np.asarray(theirs)
        mine, theirs = mine[mine <= K], theirs[theirs <= K]
        if mine.shape == theirs.shape and np.array_equal(mine, theirs):
            continue
        m = min(mine.size, theirs.size)
        diff = np.flatnonzero(mine[:m] != theirs[:m])
        l = int(diff[0]) if diff.size else m
        step = min(int(mine[l]) if l < mine.size else math.inf,
                   int(theirs[l]) if l < theirs.size else math.inf)
        cand = {"what": "events", "follower": i, "event_index": l, "step": step,
                "swarm_step": int(mine[l]) if l < mine.size else None,
                "reference_step": int(theirs[l]) if l < theirs.size else None}
        if first is None or step < first["step"]:
            first = cand
    eta = np.stack([run.traces[i]["eta"][-1] for i in range(1, run.problem.N + 1)])
    both = np.isfinite(eta).all(axis=1) & np.isfinite(ref.eta).all(axis=1) & ~out
    d_eta = float(np.abs(eta[both] - ref.eta[both]).max()) if both.any() else 0.0
    if run.steps > K:
        d_eta = 0.0                       # a partial run has no final estimates to compare
    if first is None and ref.error is not None:
        err = swarm_errors(run)[:K + 1]
        rerr = ref.error[:K + 1]
        with np.errstate(over="ignore", invalid="ignore"):
            v = np.linalg.norm(run.traces[0]["v"][:K + 1], axis=1)
            size = np.stack([np.linalg.norm(run.traces[i]["eta"][:K + 1], axis=1)
                             for i in range(1, run.problem.N + 1)], axis=1)
        have = np.isfinite(err) & np.isfinite(rerr) & ~out[None, :]   # a dead agent: none
        dev = have & ~close(err, rerr, np.maximum(size, v[:, None]))
        if dev.any():
            k, i = (int(a[0]) for a in np.nonzero(dev))
            first = {"what": "estimate", "follower": i + 1, "step": k,
                     "swarm_error": float(err[k, i]), "reference_error": float(rerr[k, i])}
    if first is None and run.steps <= K and not close(eta[both], ref.eta[both]).all():
        with np.errstate(invalid="ignore"):
            gap = np.where(both, np.abs(eta - ref.eta).max(axis=1), -1.0)
        i = int(np.argmax(gap))
        first = {"what": "final estimate", "follower": i + 1, "step": run.steps,
                 "difference": d_eta}
    return first is None, first, d_eta


def rejects_report(run: SwarmRun) -> dict[str, Any]:
    """The ``rejects`` key: what every agent (its trace's meta) and the runner refused."""
    def entry(by: dict[str, int]) -> dict[str, Any]:
        return {"total": int(sum(by.values())), "by_reason": dict(by)}

    per: dict[str, dict[str, Any]] = {}
    for i, tr in sorted(run.traces.items()):
        meta = tr["meta"]
        by = {str(k): int(v) for k, v in (meta.get("rejects") or {}).items() if v}
        if not by and meta.get("invalid"):
            by = {"unclassified": int(meta["invalid"])}
        per[str(i)] = entry(by)
    runner = entry({k: int(v) for k, v in run.rejects.items() if v})
    total: dict[str, int] = {r.value: 0 for r in Reason}
    for e in [*per.values(), runner]:
        for k, v in e["by_reason"].items():
            total[k] = total.get(k, 0) + v
    return {"total": sum(total.values()), "by_reason": total, "per_agent": per,
            "runner": runner}


def _timing(run: SwarmRun) -> Timing:
    """Deadline misses, delivery latency (publish to the receiver's callback) and tick jitter,
    from every trace."""
    rx = [run.traces[i] for i in range(1, run.problem.N + 1)]
    lat = np.concatenate([(t["rx_recv_ns"] - t["rx_send_ns"]) / 1e3 for t in rx])
    lat = lat[np.isfinite(lat) & (lat >= 0)]
    ticks = np.concatenate([t["tick_late_ns"][t["tick_late_ns"] >= 0] / 1e3
                            for t in run.traces.values()])
    return Timing(
        deadline_misses=int(sum(int(np.sum(t["rx_late"])) for t in rx)),
        latency_us=Latency(p50=_pct(lat, 50), p99=_pct(lat, 99),
                           max=float(lat.max()) if lat.size else None, count=int(lat.size)),
        tick_jitter_us=Jitter(p50=_pct(ticks, 50), p99=_pct(ticks, 99),
                              max=float(ticks.max()) if ticks.size else None))


def _broadcasts(run: SwarmRun, res: SimulationResult, timing: Timing) -> Broadcasts:
    """Sent against periodic (:mod:`etswarm.protocol.sim.counts`), in messages and bytes."""
    p, K = run.problem, run.steps
    rx = [run.traces[i] for i in range(1, p.N + 1)]
    late_eta = int(sum(int(np.sum(t["rx_late"] & (t["rx_sender"] > 0))) for t in rx))
    sent = int(events_after_t0(res.event_steps).sum())
    msg = vector_size(p.n)
    periodic = periodic_after_t0(p.N, K)
    return Broadcasts(
        sent=sent, initial=p.N, periodic=periodic, bytes_sent=sent * msg,
        bytes_periodic=periodic * msg, message_bytes=msg,
        saving=broadcast_saving(sent, p.N, K),
        deadline_misses_events=late_eta,
        deadline_misses_samples=timing.deadline_misses - late_eta,
        received=timing.latency_us.count,
        sent_with_t0=int(events_with_t0(res.event_steps).sum()),
        periodic_with_t0=periodic_with_t0(p.N, K))


def _error_series(run: SwarmRun, err: np.ndarray) -> ErrorSeries:
    r""":math:`\max_i\|\eta_i - v\|` at about ten steps."""
    K = run.steps
    idx = np.unique(np.linspace(0, K, min(K + 1, 11)).round().astype(int))
    return ErrorSeries(step=idx.tolist(), t=(idx * run.problem.h).tolist(),
                       max=[float(np.nanmax(r)) if np.isfinite(r).any() else None
                            for r in err[idx]])


def _comparison(run: SwarmRun, reference: SimulationResult | None, late: int) -> Comparison:
    """The swarm against the exact simulator, and against the replay of its deliveries when
    messages were late (the verdict is the report's own, :mod:`.verdict`)."""
    kind = "given"
    upto = compared_steps(run)
    if reference is None:
        reference, kind = reference_for(run, upto)
    upto = min(upto, reference.steps)
    matches, first, d_eta = reference_check(run, reference, upto)
    # a follower left out has no record of what it applied: no replay can be made
    replay = replay_check(run, upto) if late and not run.left_out else (None, None)
    diverged = [int(t["meta"]["diverged_at_step"]) for t in run.traces.values()
                if "diverged_at_step" in t["meta"]]
    return Comparison(
        # None when a follower could not be checked and the others showed no difference
        matches_reference=None if run.left_out and matches else bool(matches),
        first_difference=first,
        matches_replay=replay[0], replay_first_difference=replay[1],
        reference=ReferenceInfo(
            max_final_eta_difference=d_eta, tolerance=TOLERANCE,
            events={str(i + 1): int(c) for i, c in
                    enumerate(events_after_t0(reference.event_steps))},
            simulator=kind, compared_steps=upto),
        partial=run.partial, diverged_at_step=min(diverged, default=None),
        compared_steps=upto)


def _records(run: SwarmRun) -> Records:
    """Steps done, deaths and trace sources of every agent."""
    return Records(
        steps_done={str(i): int(t["meta"].get("steps_done", 0))
                    for i, t in sorted(run.traces.items())},
        incidents=run.incidents,
        dead_agents=sorted({int(x["agent"]) for x in run.incidents} -
                           {int(i) for i, t in run.traces.items()
                            if t["meta"].get("completed")}),
        trace_sources={str(i): s for i, s in sorted(run.trace_sources.items())},
        left_out={str(i): why for i, why in sorted(run.left_out.items())},
        records_refused={str(i): why for i, why in sorted(run.rejected.items())})


def _run_info(run: SwarmRun, secure: str | None) -> RunInfo:
    return RunInfo(
        run_id=run.run_id, run_dir=str(run.run_dir), time_scale=run.time_scale,
        window=run.start.window, period_ms=run.pacing.period_ms,
        timings_s={k: round(v, 4) for k, v in run.timings.items()},
        invalid_messages=int(sum(t["meta"].get("invalid", 0) for t in run.traces.values())),
        secure=secure, mode=run.mode, virtual_time=run.virtual_time)


def _bound_at_events(rows: list[FollowerRow], res: SimulationResult,
                     bound: InterEventBound | None, left_out: dict[int, str]) -> None:
    """Each row's :math:`s(k,h)` at its first and last event after :math:`t_0`, and why a
    follower left out was."""
    for row, ev in zip(rows, res.event_steps, strict=True):
        if row.follower in left_out:
            row.left_out = left_out[row.follower]
        if bound is not None and ev.size > 1:
            sb = np.asarray(bound.s(ev[1:]), dtype=float)
            row.bound_at_events = BoundAtEvents(first=float(sb[0]), last=float(sb[-1]),
                                                max=float(sb.max()))


def build_report(run: SwarmRun, *, reference: SimulationResult | None = None,
                 bound: InterEventBound | None | str = "compute",
                 bound_note: str | None = None, secure: str | None = None,
                 forced: list[str] | None = None) -> tuple[SwarmReport, InterEventBound | None]:
    """The report of one run (:class:`~etswarm.scenarios.report.model.SwarmReport`, the module
    docstring lists its keys), and Theorem 3's bound (reused by :func:`write_run_files`: beta
    takes a while for large N).

    ``reference`` is the exact simulation of ``run.problem`` (default: :func:`reference_for`);
    ``bound`` Theorem 3's bound of ``run.problem`` if already computed (``None``: none, and
    ``bound_note`` says why when it was not computed); ``secure`` the run's security mode and
    ``forced`` the reasons it ran with ``--force`` (``etswarm run`` knows them; a report rebuilt
    from the traces has neither).
    """
    res = swarm_result(run)
    checked = check_against_bound(run.problem, res,
                                  wall_time_s=float(run.timings.get("run_s", 0.0)), bound=bound)
    if bound_note is not None:
        checked = dataclasses.replace(checked, bound_note=bound_note)
    summary = run_summary(checked)
    _bound_at_events(summary.per_follower, res, checked.bound, run.left_out)
    timing = _timing(run)
    p = run.problem
    report = SwarmReport(
        **{k: v for k, v in summary if k != "faults"}, agents=p.N + 1, timing=timing,
        comparison=_comparison(run, reference, timing.deadline_misses),
        broadcasts=_broadcasts(run, res, timing), error=_error_series(run, res.error),
        records=_records(run),
        faults=fault_effects(run, simulate(dataclasses.replace(p, faults=FaultPlan()))
                             if p.faults else None),
        run=_run_info(run, secure), security=Security(rejects=rejects_report(run)),
        forcing=Forcing(forced=bool(forced), forced_reasons=list(forced))
        if forced is not None else None)
    return report, checked.bound


def _csv(rows: list[list[Any]]) -> str:
    buf = io.StringIO()
    csv.writer(buf).writerows(rows)
    return buf.getvalue()


def write_run_files(run: SwarmRun, report: SwarmReport, bound: InterEventBound | None, *,
                    figure: bool = True) -> list[str]:
    """``report.json`` (first: it is the record), ``events.csv``, ``error.csv``, ``wire.csv``
    and (``figure``) ``report.png`` (errors over time, inter-event steps vs Theorem 3's s(k,h))
    in the run directory, each atomically. A file that cannot be written (a full disk, the file
    size limit, a read-only directory) does not stop the others: the list of failures, one line
    each naming the file and the cause (empty: all written)."""
    d = RunDirectory(run.run_dir)
    failures: list[str] = []

    def write(name: str, text: Callable[[], str]) -> None:
        try:
            d.write(name, text())
        except OSError as exc:
            failures.append(write_failure(d.path / name, exc))

    write("report.json", lambda: dumps(report.to_json(), indent=2) + "\n")
    write("events.csv", lambda: _events_csv(run, bound))
    err = swarm_errors(run)
    write("error.csv", lambda: _error_csv(run, err))
    write("wire.csv", lambda: _csv([["kind", "sender", "step", "index", "bytes", "send_ns",
                                     "recv_ns"], *map(list, run.wire)]))
    if not figure:
        return failures
    from etswarm.scenarios.plots.summary import simulation_figure

    K, h = err.shape[0] - 1, run.problem.h
    curve = bound.s(np.arange(K + 1)) if bound is not None and bound.applicable else None
    try:
        simulation_figure(np.arange(K + 1) * h, err, swarm_events(run), curve, h,
                          d.path / "report.png",
                          title=f"{run.problem.name}: swarm of {run.problem.N + 1} "
                          + ("agents in one process" if run.mode == "in-process" else "processes"))
    except OSError as exc:
        failures.append(write_failure(d.path / "report.png", exc))
    return failures


def _events_csv(run: SwarmRun, bound: InterEventBound | None) -> str:
    h = run.problem.h
    rows: list[list[Any]] = [["follower", "l", "step", "t", "inter_event_steps", "bound_s",
                              "margin"]]
    for i, ev in enumerate(swarm_events(run), start=1):
        sb = np.asarray(bound.s(ev[1:]), dtype=float) if bound is not None and ev.size > 1 \
            else np.full(max(0, ev.size - 1), np.nan)
        for l, k in enumerate(ev):
            s = int(k - ev[l - 1]) if l else ""
            b = f"{sb[l - 1]:.6g}" if l and np.isfinite(sb[l - 1]) else ""
            m = f"{s - sb[l - 1]:.6g}" if l and np.isfinite(sb[l - 1]) else ""
            rows.append([i, l, int(k), f"{k * h:.9g}", s, b, m])
    return _csv(rows)


def _error_csv(run: SwarmRun, err: np.ndarray) -> str:
    h, N = run.problem.h, run.problem.N
    rows: list[list[Any]] = [["step", "t", *[f"e{i}" for i in range(1, N + 1)]]]
    rows += [[k, f"{k * h:.9g}", *[f"{x:.12g}" for x in row]] for k, row in enumerate(err)]
    return _csv(rows)
