r"""Measured inter-event steps against Theorem 3's bound :math:`s(k,h)` (eq. (32)).

Theorem 3 says every inter-event step :math:`s^i_l` of follower :math:`i` (eq. (4a)) satisfies
:math:`s^i_l > s(k,h)`, with :math:`k` the step of the event that *ends* the interval
(``docs/conventions.md``). :func:`check_inter_event_steps` checks every interval of a run, from
the simulator or a swarm, in one vectorised call.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from etswarm.protocol.errors import DimensionError, SpecError
from etswarm.protocol.sim.counts import events_after_t0, events_with_t0
from etswarm.protocol.theory.bounds import InterEventBound

__all__ = ["BoundCheck", "check_inter_event_steps"]


@dataclass
class BoundCheck:
    r"""Result of :func:`check_inter_event_steps`.

    ``violations`` counts intervals with NOT :math:`s^i_l > s(k_{l+1},h)` among ``checked``;
    ``min_margin`` is :math:`\min(s^i_l - s(k_{l+1},h))` (``inf`` if nothing was checked);
    ``skipped`` counts intervals ending after the envelope's ``valid_until``; ``forced`` those
    ending at a forced broadcast (keepalive, rejoin), which Theorem 3 says nothing about;
    ``first_violation`` is the earliest (by ``k``) violating interval as a dict
    ``{follower, l, k, s, bound}`` or ``None``.
    """

    violations: int
    checked: int
    min_margin: float
    per_follower: list[dict[str, Any]]
    first_violation: dict[str, Any] | None
    skipped: int = 0
    applicable: bool = True
    forced: int = 0

    def __repr__(self) -> str:
        if not self.applicable:
            return "BoundCheck(not applicable)"
        more = "".join(f", {k}={v}" for k, v in (("skipped", self.skipped),
                                                 ("forced", self.forced)) if v)
        return (f"BoundCheck(checked={self.checked}, violations={self.violations}, "
                f"min_margin={self.min_margin:.6g}{more})")


def _event_arrays(event_steps: Sequence[np.ndarray], N: int) -> list[np.ndarray]:
    """The followers' event steps as int64 arrays, each checked: integer, strictly increasing,
    starting with step 0 (the :math:`t_0` event)."""
    if len(event_steps) != N:
        raise DimensionError(f"has {len(event_steps)} followers but the bound has N = {N}",
                             field="event_steps")
    arrs: list[np.ndarray] = []
    for i, ev in enumerate(event_steps):
        a = np.asarray(ev)
        if a.ndim != 1 or a.size == 0:
            raise DimensionError(f"must be a non-empty 1-D array, got shape {a.shape}",
                                 field=f"event_steps[{i}]")
        if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
            raise SpecError("must hold integer steps", field=f"event_steps[{i}]")
        a = a.astype(np.int64)
        if a[0] != 0:
            raise SpecError(f"must start with step 0 (the t0 event), starts with {a[0]}",
                            field=f"event_steps[{i}]")
        if np.any(np.diff(a) <= 0):
            raise SpecError("must be strictly increasing", field=f"event_steps[{i}]")
        arrs.append(a)
    return arrs


@dataclass(frozen=True)
class _Intervals:
    r"""Every interval of every follower, concatenated follower by follower: its end step
    :math:`k_{l+1}`, its length :math:`s^i_l`, its follower and :math:`l`, whether it is checked
    (``valid``: inside the envelope's validity, ending at a trigger's event), the bound
    :math:`s(k_{l+1},h)` there (0 where not checked), and whether it is late."""

    ends: np.ndarray
    steps: np.ndarray
    who: np.ndarray
    ell: np.ndarray
    valid: np.ndarray
    bound: np.ndarray
    late: np.ndarray
    forced: int

    @property
    def margin(self) -> np.ndarray:
        return self.steps - self.bound

    @property
    def violation(self) -> np.ndarray:
        return self.valid & ~(self.steps > self.bound)


def _intervals(arrs: list[np.ndarray], bound: InterEventBound, late_fraction: float,
               horizon: int | None, forced: Sequence[np.ndarray] | None) -> _Intervals:
    """All intervals and the bound at their ends, in one vectorised call of ``bound.s``."""
    ends = np.concatenate([a[1:] for a in arrs])
    steps = np.concatenate([np.diff(a) for a in arrs])
    who = np.concatenate([np.full(a.size - 1, i + 1) for i, a in enumerate(arrs)])
    ell = np.concatenate([np.arange(a.size - 1) for a in arrs])
    valid = ends * bound.h <= bound.valid_until
    n_forced = 0
    if forced is not None:
        trig = np.concatenate([~np.isin(a[1:], np.asarray(f)) for a, f in
                               zip(arrs, forced, strict=True)])
        n_forced = int((valid & ~trig).sum())
        valid &= trig
    sb = np.zeros(ends.shape)
    if valid.any():
        sb[valid] = bound.s(ends[valid])
    hz = int(max(a[-1] for a in arrs)) if horizon is None else int(horizon)
    late = valid & (ends >= late_fraction * hz)
    return _Intervals(ends, steps, who, ell, valid, sb, late, n_forced)


def _follower_rows(arrs: list[np.ndarray], iv: _Intervals, s_star: float | None
                   ) -> list[dict[str, Any]]:
    """``per_follower`` of :class:`BoundCheck` (see :func:`check_inter_event_steps`)."""
    per: list[dict[str, Any]] = []
    off = np.concatenate([[0], np.cumsum([a.size - 1 for a in arrs])])
    margin, viol = iv.margin, iv.violation
    after, with_t0 = events_after_t0(arrs), events_with_t0(arrs)
    for i in range(len(arrs)):     # follower i's intervals are the slice off[i]:off[i + 1]
        sl = slice(int(off[i]), int(off[i + 1]))
        mv, ml = iv.valid[sl], iv.late[sl]
        st = iv.steps[sl]
        late_min = int(st[ml].min()) if ml.any() else None
        per.append({
            "follower": i + 1,
            "events": int(after[i]),
            "intervals": int(st.size),
            "min_step": int(st.min()) if st.size else None,
            "mean_step": float(st.mean()) if st.size else None,
            "max_step": int(st.max()) if st.size else None,
            "violations": int(viol[sl].sum()),
            "min_margin": float(margin[sl][mv].min()) if mv.any() else math.inf,
            "late_min_step": late_min,
            "s_star": s_star,
            "late_minus_s_star": (late_min - s_star
                                  if late_min is not None and s_star is not None else None),
            "events_after_t0": int(after[i]),
            "events_with_t0": int(with_t0[i]),
        })
    return per


def _first_violation(iv: _Intervals) -> dict[str, Any] | None:
    """The earliest (by ``k``, then follower) violating interval."""
    viol = iv.violation
    if not viol.any():
        return None
    idx = np.flatnonzero(viol)
    j = idx[np.lexsort((iv.who[idx], iv.ends[idx]))[0]]
    return {"follower": int(iv.who[j]), "l": int(iv.ell[j]), "k": int(iv.ends[j]),
            "s": int(iv.steps[j]), "bound": float(iv.bound[j])}


def check_inter_event_steps(event_steps: Sequence[np.ndarray], bound: InterEventBound, *,
                            late_fraction: float = 0.9,
                            horizon: int | None = None,
                            forced: Sequence[np.ndarray] | None = None) -> BoundCheck:
    r"""Compare measured inter-event steps with Theorem 3's bound :math:`s(k,h)`.

    ``event_steps[i]`` is the strictly increasing integer array of the steps at which follower
    ``i + 1`` fired, **including step 0** (the :math:`t_0` event). Each consecutive pair
    :math:`(k_l, k_{l+1})` gives :math:`s^i_l = k_{l+1} - k_l`, compared with
    :math:`s(k_{l+1}, h)` (``k`` is the step of the event that ends the interval); a violation is
    NOT :math:`s^i_l > s(k_{l+1},h)`. All intervals are evaluated in one vectorised call.
    ``forced[i]`` (optional) are the steps of follower ``i + 1``'s forced broadcasts (keepalive,
    rejoin, ``docs/faults.md``): an interval ending at one is not the trigger's, so it is not
    checked (but still counted in the step statistics). The bound holds for the intervals that
    follow one, since every broadcast resets the predictor error to zero.

    ``per_follower[i]`` has ``follower``, ``events`` (after :math:`t_0`, as
    ``events_after_t0``; ``events_with_t0`` counts the :math:`t_0` event too:
    :mod:`etswarm.protocol.sim.counts`), ``intervals``, ``min_step``, ``mean_step``,
    ``max_step``, ``violations``, ``min_margin``, and, for the intervals ending at or after
    ``late_fraction * horizon`` (``horizon`` defaults to the last event step of all followers),
    ``late_min_step`` (or ``None``), ``s_star`` and ``late_minus_s_star``
    (``late_min_step - s_star``, ``None`` if either is ``None``).
    """
    arrs = _event_arrays(event_steps, bound.N)
    iv = _intervals(arrs, bound, late_fraction, horizon, forced)
    return BoundCheck(
        violations=int(iv.violation.sum()),
        checked=int(iv.valid.sum()),
        min_margin=float(iv.margin[iv.valid].min()) if iv.valid.any() else math.inf,
        per_follower=_follower_rows(arrs, iv, bound.s_star),
        first_violation=_first_violation(iv),
        skipped=int((~iv.valid).sum()) - iv.forced,
        applicable=bound.applicable,
        forced=iv.forced,
    )
