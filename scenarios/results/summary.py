r"""The typed summary of a run — from the simulator or a swarm — checked against Theorem 3: the
``etswarm simulate --json`` object, and the first part of the swarm report
(:class:`~etswarm.scenarios.report.model.SwarmReport` extends :class:`RunSummary`).

Its parts: :class:`EventCounts` (events and broadcasts, counted as
:mod:`etswarm.protocol.sim.counts` defines: ``events`` after :math:`t_0`, ``events_with_t0``
with it), :class:`Theorem3Check` (the bound's constants and the check of every inter-event
step, eq. (32)) with its :class:`BoundDetails`, and one :class:`FollowerRow` per follower. Their
keys sit at the top level of the JSON object, as before the summary had parts (the keys are a
contract: extend, never rename or drop).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from pydantic import Field

from etswarm.protocol.sim.counts import (
    broadcast_saving,
    events_after_t0,
    events_with_t0,
    periodic_after_t0,
)
from etswarm.protocol.sim.result import SimulationResult
from etswarm.protocol.theory.bound_check import BoundCheck
from etswarm.protocol.theory.bounds import InterEventBound, beta_certified
from etswarm.protocol.theory.structured import beta_is_upper_bound
from etswarm.scenarios.results.jsonout import JsonPart
from etswarm.scenarios.results.numbers import s_star_text

__all__ = ["EventCounts", "FollowerCheck", "FollowerRow", "BoundAtEvents", "FirstViolation",
           "BoundDetails", "Theorem3Check", "FaultLine", "RunSummary", "PERIODIC_REASON",
           "follower_rows", "theorem3_check", "event_counts", "bound_is_vacuous"]

#: ``bound_reason`` when there is no bound because the trigger is periodic
PERIODIC_REASON = "periodic trigger: f_i is not positive, Theorem 3 does not apply"


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


class EventCounts(JsonPart):
    """Events and broadcasts (:mod:`etswarm.protocol.sim.counts`): ``events`` per follower id
    and ``total_events`` after :math:`t_0`; ``events_with_t0`` and ``total_events_with_t0``
    with it; ``periodic_broadcasts`` :math:`NK` (after :math:`t_0`); ``broadcast_saving``
    (after :math:`t_0`; 0 over no step); ``forced_broadcasts`` (keepalive, rejoin);
    ``min_inter_event_steps`` over all followers."""

    events: dict[str, int]
    total_events: int
    periodic_broadcasts: int
    broadcast_saving: float | None
    min_inter_event_steps: int | None
    forced_broadcasts: int = 0
    events_with_t0: dict[str, int] = Field(default_factory=dict)
    total_events_with_t0: int | None = None


class FollowerCheck(JsonPart):
    """One follower's intervals against Theorem 3 (keys present when the bound was checked)."""

    intervals: int
    violations: int
    min_margin: float | None
    late_min_step: int | None
    s_star: float | None
    late_minus_s_star: float | None


class BoundAtEvents(JsonPart):
    """:math:`s(k,h)` at a follower's first and last event after :math:`t_0`, and its
    maximum over them."""

    first: float | None
    last: float | None
    max: float | None


class FollowerRow(JsonPart):
    """One follower: ``events`` (after :math:`t_0`, as ``events_after_t0``;
    ``events_with_t0`` with it), its inter-event steps, and (``check``) Theorem 3's check;
    ``bound_at_events`` in a swarm report."""

    FLAT: ClassVar[tuple[str, ...]] = ("check",)
    OMIT_NONE: ClassVar[tuple[str, ...]] = ("bound_at_events", "left_out")

    follower: int
    events: int
    min_step: int | None
    mean_step: float | None
    max_step: int | None
    check: FollowerCheck | None = None
    events_after_t0: int | None = None
    events_with_t0: int | None = None
    bound_at_events: BoundAtEvents | None = None
    left_out: str | None = None         # a swarm report's follower without a usable record


class FirstViolation(JsonPart):
    """The earliest interval that violates the bound: follower, its ``l``, the step ``k`` that
    ends it, its length ``s`` and the bound there."""

    follower: int
    l: int  # noqa: E741 (the paper's l)
    k: int
    s: int
    bound: float


class BoundDetails(JsonPart):
    """Theorem 3's constants (eq. (31)-(34)) and how beta was found."""

    chi1: float | None
    chi2: float | None
    sigma_m: float | None
    sigma_M: float | None  # noqa: N815 (the paper's sigma_M)
    alpha: float | None
    corollary4: bool
    gamma_e_alpha_h: float | None
    beta_method: str | None
    beta_certified: bool
    beta_is_upper_bound: bool
    theory_path: str
    norm_G: float | None  # noqa: N815 (the paper's ||G||)
    norm_H: float | None  # noqa: N815
    norm_S: float | None  # noqa: N815


class Theorem3Check(JsonPart):
    r"""Theorem 3's bound and its check: :math:`\gamma`, :math:`\beta`, :math:`s^*(h)`,
    :math:`\tau_d^*(h)`, the violations among the checked intervals, the smallest margin
    :math:`\min(s^i_l - s(k,h))`, whether it applies (and why not), the intervals skipped as
    forced; ``bound_vacuous``: :math:`s(k,h) < 1` at every step of the run, so the check
    cannot fail (an inter-event step is at least one step; ``None`` without a bound)."""

    OMIT_NONE: ClassVar[tuple[str, ...]] = ("bound",)

    gamma: float | None
    beta: float | None
    beta_certified: bool | None
    s_star: float | None
    tau_d_star: float | None
    bound_violations: int
    bound_checked: int
    bound_min_margin: float | None
    bound_first_violation: FirstViolation | None
    bound_applicable: bool
    bound_reason: str
    bound_skipped_forced: int = 0
    bound_vacuous: bool | None = None
    bound: BoundDetails | None = None

    @property
    def x(self) -> float | None:
        r""":math:`\gamma e^{\alpha h}` (``None`` without a bound)."""
        return self.bound.gamma_e_alpha_h if self.bound is not None else None

    def s_star_text(self, digits: int = 4) -> str:
        """:math:`s^*(h)` in words where it is no number or says nothing
        (:func:`~etswarm.scenarios.results.numbers.s_star_text`)."""
        return s_star_text(self.s_star, applicable=self.bound_applicable, x=self.x,
                           vacuous=self.bound_vacuous, digits=digits)


class FaultLine(JsonPart):
    """One injected fault, described."""

    fault: str


class RunSummary(JsonPart):
    """A run (simulated or a swarm's) and Theorem 3's check: the ``simulate --json`` keys."""

    FLAT: ClassVar[tuple[str, ...]] = ("counts", "theorem3")
    OMIT_NONE: ClassVar[tuple[str, ...]] = ("faults",)

    scenario: str
    steps: int
    h: float
    mu: float
    followers: int
    counts: EventCounts
    theorem3: Theorem3Check
    final_error: float | None
    per_follower: list[FollowerRow]
    wall_time_s: float
    keepalive: int
    faults: list[FaultLine] | None = None


def event_counts(res: SimulationResult) -> EventCounts:
    """The counts of ``res`` (:mod:`etswarm.protocol.sim.counts`)."""
    after, with_t0 = events_after_t0(res.event_steps), events_with_t0(res.event_steps)
    inter = [np.diff(ev) for ev in res.event_steps]
    all_inter = np.concatenate(inter) if inter else np.zeros(0)
    saving = broadcast_saving(int(after.sum()), res.followers, res.steps)
    return EventCounts(
        events={str(i + 1): int(c) for i, c in enumerate(after)},
        total_events=int(after.sum()),
        periodic_broadcasts=periodic_after_t0(res.followers, res.steps),
        broadcast_saving=saving if saving is not None else 0.0,
        min_inter_event_steps=int(all_inter.min()) if all_inter.size else None,
        forced_broadcasts=(int(sum(len(f) for f in res.forced_steps))
                           if res.forced_steps is not None else 0),
        events_with_t0={str(i + 1): int(c) for i, c in enumerate(with_t0)},
        total_events_with_t0=int(with_t0.sum()))


def follower_rows(res: SimulationResult, check: BoundCheck | None) -> list[FollowerRow]:
    """One row per follower: its steps, and Theorem 3's check when there is one."""
    if check is not None:
        return [FollowerRow(
            follower=r["follower"], events=r["events"], min_step=r["min_step"],
            mean_step=r["mean_step"], max_step=r["max_step"],
            check=FollowerCheck(intervals=r["intervals"], violations=r["violations"],
                                min_margin=_finite(r["min_margin"]),
                                late_min_step=r["late_min_step"], s_star=r["s_star"],
                                late_minus_s_star=r["late_minus_s_star"]),
            events_after_t0=r["events_after_t0"], events_with_t0=r["events_with_t0"])
            for r in check.per_follower]
    after, with_t0 = events_after_t0(res.event_steps), events_with_t0(res.event_steps)
    rows = []
    for i, ev in enumerate(res.event_steps):
        d = np.diff(ev)
        rows.append(FollowerRow(
            follower=i + 1, events=int(after[i]),
            min_step=int(d.min()) if d.size else None,
            mean_step=float(d.mean()) if d.size else None,
            max_step=int(d.max()) if d.size else None,
            events_after_t0=int(after[i]), events_with_t0=int(with_t0[i])))
    return rows


def bound_is_vacuous(bound: InterEventBound | None, steps: int) -> bool | None:
    r""":math:`s(k,h) < 1` for every :math:`k` in ``0..steps``: :math:`\chi_3(k,h)` is monotone
    in :math:`k` (between its values at 0 and :math:`\infty`), so :math:`s(k,h)` is too, and its
    largest value is at one end. ``None`` when the bound does not apply."""
    if bound is None or not bound.applicable:
        return None
    ends = np.asarray(bound.s(np.array([0, max(int(steps), 0)])), dtype=float)
    return bool(np.nanmax(ends) < 1.0)


def _details(bound: InterEventBound, structured: bool) -> BoundDetails:
    return BoundDetails(
        chi1=_finite(bound.chi1), chi2=_finite(bound.chi2), sigma_m=bound.sigma_m,
        sigma_M=bound.sigma_M, alpha=bound.alpha, corollary4=bound.skew,
        gamma_e_alpha_h=_finite(bound.x),
        beta_method=bound.beta_info.method if bound.beta_info else None,
        beta_certified=beta_certified(bound), beta_is_upper_bound=beta_is_upper_bound(bound),
        theory_path="structured" if structured else "dense",
        norm_G=_finite(bound.norm_G), norm_H=_finite(bound.norm_H),
        norm_S=_finite(bound.norm_S))


def theorem3_check(bound: InterEventBound | None, check: BoundCheck | None, *, steps: int,
                   structured: bool, note: str | None = None) -> Theorem3Check:
    """Theorem 3's part of the summary (``note``: why there is no bound, when it was not
    computed)."""
    first: Any = check.first_violation if check else None
    return Theorem3Check(
        gamma=_finite(bound.gamma) if bound else None,
        beta=_finite(bound.beta) if bound else None,
        beta_certified=beta_certified(bound) if bound else None,
        s_star=_finite(bound.s_star) if bound and bound.s_star is not None else None,
        tau_d_star=_finite(bound.tau_d_star) if bound and bound.tau_d_star is not None
        else None,
        bound_violations=check.violations if check else 0,
        bound_checked=check.checked if check else 0,
        bound_min_margin=_finite(check.min_margin) if check else None,
        bound_first_violation=FirstViolation(**first) if first else None,
        bound_applicable=bool(bound is not None and bound.applicable),
        bound_reason=bound.reason if bound is not None else note or PERIODIC_REASON,
        bound_skipped_forced=check.forced if check else 0,
        bound_vacuous=bound_is_vacuous(bound, steps),
        bound=_details(bound, structured) if bound is not None else None)
