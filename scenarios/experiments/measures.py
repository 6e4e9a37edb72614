r"""The measures of one simulated point, from its arrays (``docs/experiments.md`` defines each).

With :math:`e(t_k) = \max_i\|\eta_i(t_k) - v(t_k)\|` (the quantity of ``final_error``):

* the integral of the error :math:`\int_0^{Kh} e\,dt`, by the trapezoid rule over the sampling
  instants (the simulator is exact there): :math:`h\sum_{k<K}(e_k + e_{k+1})/2`;
* the time to reach a tolerance :math:`\varepsilon`: the first :math:`t_k` from which
  :math:`e(t_j)\le\varepsilon` for every :math:`j\ge k` up to the horizon (``None``: the error
  is above :math:`\varepsilon` at the last step);
* the periodic baseline's period: :math:`M = \max(1, \mathrm{round}(NK/\text{events}))` steps,
  so that every follower broadcasting every :math:`M` steps sends about as many messages as the
  event-triggered run (:math:`M = K + 1`, no broadcast after :math:`t_0`, when there was no
  event).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["error_integral", "settle_time", "baseline_period", "network_error"]


def network_error(error: np.ndarray) -> np.ndarray:
    r""":math:`e(t_k) = \max_i \|\eta_i(t_k) - v(t_k)\|` from the (K+1, N) error history."""
    return np.max(error, axis=1)


def error_integral(e: np.ndarray, h: float) -> float:
    r""":math:`h\sum_{k<K}(e_k + e_{k+1})/2` (``inf`` when it overflows)."""
    if e.size < 2:
        return 0.0
    with np.errstate(over="ignore", invalid="ignore"):
        val = float(h * (e.sum() - 0.5 * (e[0] + e[-1])))
    return val if math.isfinite(val) else math.inf


def settle_time(e: np.ndarray, h: float, tol: float) -> float | None:
    r"""The first :math:`t_k` after which :math:`e \le` ``tol`` up to the horizon, or ``None``."""
    above = np.flatnonzero(~(e <= tol))
    if above.size == 0:
        return 0.0
    last = int(above[-1])
    return None if last == e.size - 1 else (last + 1) * h


def baseline_period(total_events: int, followers: int, steps: int) -> int:
    """The periodic baseline's period in steps (module docstring)."""
    if total_events <= 0:
        return steps + 1
    return max(1, round(followers * steps / total_events))
