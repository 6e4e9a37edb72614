r"""What a simulation returns, and the error it raises when the state overflows."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etswarm.protocol.errors import SpecError
from etswarm.protocol.sim.counts import events_after_t0
from etswarm.protocol.sim.tables import Table, error_table, events_table, inter_event_table

__all__ = ["SimulationResult", "NonFiniteStateError"]


class NonFiniteStateError(SpecError):
    """The simulated state overflowed (unstable ``S`` over a long horizon, or ``F(mu)`` not Schur).

    ``step`` is the first sampling step at which the leader or an estimation error is not finite;
    ``detail`` is :attr:`ESTIMATE` or :attr:`LEADER`.
    """

    ESTIMATE = "an estimation error eta_i - v overflowed"
    LEADER = "the leader state v overflowed (S is unstable)"

    def __init__(self, step: int, h: float, detail: str):
        self.step = step
        super().__init__(
            f"the simulated state is no longer finite at step {step} (t = {step * h:g}): "
            f"{detail}; shorten the horizon, or choose a feasible mu "
            "(Theorem 1: F(mu) Schur)",
            field="steps")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    r"""Outcome of a simulation over :math:`t_0..t_{\text{steps}}` (arrays are read-only).

    ``event_steps[i-1]`` are follower ``i``'s event steps :math:`t^i_l/h` (sorted, starting with
    0); ``error[k, i-1]`` is :math:`\|\eta_i(t_k) - v(t_k)\|` (``None`` if not recorded);
    ``eta``, ``v`` and ``eta_hat`` (own predictors, after the decisions at the last step) are the
    final states at :math:`t_{\text{steps}}`, ``eta`` and ``eta_hat`` of shape (N, n).
    ``forced_steps[i-1]`` (``None``: no keepalive and no rejoin) are the events of follower
    ``i`` not made by its trigger (keepalive, rejoin; ``docs/faults.md``); ``alive`` (``None``:
    always) is (steps+1, N), ``False`` where a follower was dead (its ``error`` row is NaN).
    """

    steps: int
    h: float
    followers: int
    event_steps: tuple[np.ndarray, ...]
    eta: np.ndarray
    v: np.ndarray
    error: np.ndarray | None
    eta_hat: np.ndarray
    forced_steps: tuple[np.ndarray, ...] | None = None
    alive: np.ndarray | None = None

    def __post_init__(self) -> None:
        for a in (*self.event_steps, *(self.forced_steps or ()), self.eta, self.v, self.eta_hat,
                  self.error, self.alive):
            if a is not None:
                a.setflags(write=False)

    def __repr__(self) -> str:
        err = self.final_error_max
        tail = "" if err is None else f", final_error={err:.6g}"
        return (f"SimulationResult(steps={self.steps}, h={self.h:g}, followers={self.followers}, "
                f"total_events={self.total_events}{tail})")

    @property
    def final_error_max(self) -> float | None:
        r""":math:`\max_i\|\eta_i(t_K) - v(t_K)\|` (``None`` without recorded errors or
        when no follower is alive at the end)."""
        if self.error is None or self.error.shape[0] == 0:
            return None
        last = self.error[-1]
        last = last[np.isfinite(last)]
        return float(last.max()) if last.size else None

    @property
    def events_per_follower(self) -> np.ndarray:
        """Number of events of each follower after :math:`t_0`, shape (N,)
        (:func:`~etswarm.protocol.sim.counts.events_after_t0`)."""
        return events_after_t0(self.event_steps)

    @property
    def total_events(self) -> int:
        """All events after :math:`t_0`."""
        return int(self.events_per_follower.sum())

    def events_table(self) -> Table:
        """Every event of every follower, :math:`t_0` included, as a
        :class:`~etswarm.protocol.sim.tables.Table` (``.to_pandas()`` with pandas)."""
        return events_table(self.event_steps, self.h)

    def inter_event_table(self) -> Table:
        """Every inter-event interval of every follower (:mod:`~etswarm.protocol.sim.tables`)."""
        return inter_event_table(self.event_steps, self.h)

    def error_table(self) -> Table:
        """The error of every follower at every step (:mod:`~etswarm.protocol.sim.tables`);
        :class:`ValueError` when the errors were not recorded."""
        if self.error is None:
            raise ValueError("no errors recorded: simulate with record_errors=True")
        return error_table(self.error, self.h)

    def inter_event_steps(self, i: int) -> np.ndarray:
        r"""Follower ``i``'s inter-event steps :math:`s^i_l` (eq. (4a)), ``i`` in 1..N."""
        if not 1 <= i <= self.followers:
            raise ValueError(f"follower ids are 1 .. {self.followers}, got {i}")
        return np.diff(self.event_steps[i - 1])

    @property
    def final_error(self) -> float:
        r""":math:`\max_i \|\eta_i(t_{\text{steps}}) - v(t_{\text{steps}})\|`."""
        if self.error is not None:
            last = self.error[-1]
            return float(np.nanmax(last)) if np.isfinite(last).any() else float(last.max())
        return float(np.linalg.norm(self.eta - self.v, axis=1).max())
