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

    ``per_follower[i]`` has ``follower``, ``events``, ``intervals``, ``min_step``,
    ``mean_step``, ``max_step``, ``violations``, ``min_margin``, and, for the intervals ending at
    or after ``late_fraction * horizon`` (``horizon`` defaults to the last event step of all
    followers), ``late_min_step`` (or ``None``), ``s_star`` and ``late_minus_s_star``
    (``late_min_step - s_star``, ``None`` if either is ``None``).
    """
    if len(event_steps) != bound.N:
        raise DimensionError(f"has {len(event_steps)} followers but the bound has N = {bound.N}",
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
    margin = steps - sb
    viol = valid & ~(steps > sb)
    hz = int(max(a[-1] for a in arrs)) if horizon is None else int(horizon)
    late = valid & (ends >= late_fraction * hz)
    s_star = bound.s_star

    per: list[dict[str, Any]] = []
    off = np.concatenate([[0], np.cumsum([a.size - 1 for a in arrs])])
    for i, a in enumerate(arrs):     # follower i's intervals are the slice off[i]:off[i + 1]
        sl = slice(int(off[i]), int(off[i + 1]))
        mv, ml = valid[sl], late[sl]
        st = steps[sl]
        late_min = int(st[ml].min()) if ml.any() else None
        per.append({
            "follower": i + 1,
            "events": int(a.size),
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
        })

    first = None
    if viol.any():
        iv = np.flatnonzero(viol)
        j = iv[np.lexsort((who[iv], ends[iv]))[0]]
        first = {"follower": int(who[j]), "l": int(ell[j]), "k": int(ends[j]),
                 "s": int(steps[j]), "bound": float(sb[j])}
    return BoundCheck(
        violations=int(viol.sum()),
        checked=int(valid.sum()),
        min_margin=float(margin[valid].min()) if valid.any() else math.inf,
        per_follower=per,
        first_violation=first,
        skipped=int((~valid).sum()) - n_forced,
        applicable=bound.applicable,
        forced=n_forced,
    )
