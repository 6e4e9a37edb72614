r"""Events and broadcasts, counted once (``docs/conventions.md``, "Counts").

Every follower broadcasts at :math:`t_0` (its 0-th event: :math:`\hat\eta_i(0) = \eta_i(0)`),
then at each event of its trigger (4). Two counts follow, and every output names which one it
gives:

* **after** :math:`t_0` — the trigger's events, steps :math:`k \ge 1`: the ``events`` and
  ``total_events`` keys, ``broadcasts.sent``, the dashboard's broadcasts;
* **with** :math:`t_0` — every broadcast, the :math:`t_0` one included: ``events_with_t0``,
  ``broadcasts.sent_with_t0``, the cumulative curves of ``etswarm plot broadcasts``.

Periodic broadcasting (eq. (11)) sends :math:`N` messages at every :math:`t_k`: :math:`NK` after
:math:`t_0` over :math:`K` steps, :math:`N(K+1)` with it. The saving compares the counts after
:math:`t_0` (the :math:`t_0` broadcasts are the same for both).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

__all__ = ["events_after_t0", "events_with_t0", "periodic_after_t0", "periodic_with_t0",
           "broadcast_saving"]


def events_after_t0(event_steps: Sequence[np.ndarray], upto: int | None = None) -> np.ndarray:
    """Each follower's events at steps ``1..upto`` (default: all), shape (N,)."""
    return np.array([int(np.count_nonzero((a >= 1) & (a <= (upto if upto is not None
                                                              else np.inf))))
                     for a in map(np.asarray, event_steps)], dtype=np.int64)


def events_with_t0(event_steps: Sequence[np.ndarray], upto: int | None = None) -> np.ndarray:
    """Each follower's broadcasts at steps ``0..upto`` (default: all), the :math:`t_0` one
    included, shape (N,)."""
    return np.array([int(np.count_nonzero((a >= 0) & (a <= (upto if upto is not None
                                                              else np.inf))))
                     for a in map(np.asarray, event_steps)], dtype=np.int64)


def periodic_after_t0(followers: int, steps: int) -> int:
    """:math:`NK`: periodic broadcasting at :math:`t_1..t_K`."""
    return int(followers) * int(steps)


def periodic_with_t0(followers: int, steps: int) -> int:
    """:math:`N(K+1)`: periodic broadcasting at :math:`t_0..t_K`."""
    return int(followers) * (int(steps) + 1)


def broadcast_saving(sent_after_t0: int, followers: int, steps: int) -> float | None:
    """``1 - sent / periodic``, both after :math:`t_0` (``None`` over no step)."""
    periodic = periodic_after_t0(followers, steps)
    return 1.0 - sent_after_t0 / periodic if periodic else None
