r"""Vectorised, exact whole-network simulation of the mixed time- and event-triggered observers.

The network of paper eqs. (25), (3), (4) is simulated at the sampling instants
:math:`t_k = kh`, exactly for the zero-order hold (eq. (10)), with :math:`E = e^{Sh}` and
:math:`\Phi = \int_0^h e^{S\tau}d\tau` from :func:`etswarm.protocol.discretize.zoh`.

State. Write :math:`\tilde\eta_i = \eta_i - v` (estimation error) and
:math:`\bar\eta_i = \eta_i - \hat\eta_i` (absolute auxiliary error). Every copy of follower
:math:`i`'s predictor agrees (all are reset by the same broadcast and propagated by :math:`E`),
so one :math:`\hat\eta_i` per follower suffices, and because :math:`H\mathbf 1 = a_0` (eq. (8))
the input :math:`u_i = \mu d_i[\sum_j a_{ij}(\hat\eta_j - \hat\eta_i) + a_{i0}(v - \hat\eta_i)]`
is :math:`u = -\mu (DH\otimes I_n)(\tilde\eta - \bar\eta)`. With
:math:`K = \mu DH\otimes\Phi`, one step from the post-event state at :math:`t_k` is

.. math::
    \tilde\eta(t_{k+1}) &= F\tilde\eta(t_k) + K\bar\eta(t_k), \qquad
        F = I_N\otimes E - \mu DH\otimes\Phi \quad\text{(eq. (26))},\\
    \bar\eta(t_{k+1}^-) &= -K\tilde\eta(t_k) + (I_N\otimes E + K)\bar\eta(t_k),

and follower :math:`i` fires at :math:`t_{k+1}` iff :math:`\|\bar\eta_i(t_{k+1}^-)\| >
f_i(t_{k+1})` (eq. (4), strict), which resets :math:`\bar\eta_i(t_{k+1}) = 0`. The leader
:math:`v` drops out; it is only needed for the final :math:`\eta = \tilde\eta + v`.

Algorithm (``docs/simulator.md``). While the firing pattern is known the dynamics are linear
with known matrices, so a whole block of ``B`` candidate steps is evaluated at once and the
simulation jumps to the first step whose firing set differs from the predicted one; the
decisions up to and at that step are exact, so each block advances at least one step.

* Quiet block (nobody fires in :math:`l+1..l+m`): with :math:`c_i = -\mu d_i
  (H(\tilde\eta - \bar\eta))_i` at :math:`t_l`, per follower
  :math:`x_i(t_{l+m}) = E^m x_i(t_l) + Q_m c_i` for :math:`x = \tilde\eta, \bar\eta`, where
  :math:`Q_m = \sum_{j<m} E^{m-1-j}\Phi E^j` (:math:`= mE^{m-1}\Phi` as :math:`E\Phi=\Phi E`;
  the sum is kept since the rounded :math:`E, \Phi` commute only to rounding).
* Pattern block (engine ``"pattern"``, small networks): for a predicted cyclic pattern
  :math:`T_1, T_2, \dots` of firing sets, cached stacks :math:`Y_1 = M`,
  :math:`Y_{j+1} = M\Pi_{T_j}Y_j` (:math:`M` the one-step matrix above, :math:`\Pi_T` the
  resets) give the next ``B`` pre-event states by one product; ``T`` = all followers is the
  time-triggered :math:`F^j` of (11).

Engine ``"pattern"`` predicts that a cycle seen twice in the last firing sets (period 2..16)
goes on, else that the followers that fired at both of the last two steps keep firing; engine
``"quiet"`` (any size) uses quiet blocks only, with ``B`` adapting down to 1, a lean
vectorised step with a sparse ``H``.

Conventions (as :mod:`etswarm.protocol.observer`): :math:`t_0` is every follower's 0-th event
(:math:`\hat\eta_i(0) = \eta_i(0)`); decisions are made at every :math:`t_k`, ``k = 0..steps``.

A keepalive (:attr:`Problem.keepalive`) runs on engine ``"quiet"``. Injected faults
(:attr:`Problem.faults`: lost or delayed messages, dead agents) give each receiver its own view
of a sender's predictor, which breaks the one-predictor-per-follower state above: such problems
are simulated by the per-agent reference
(:func:`etswarm.protocol.sim.reference.simulate_agents`), which applies the same faults.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.engines import Recorder, Thresholds, run_pattern, run_quiet
from etswarm.protocol.sim.result import NonFiniteStateError, SimulationResult

__all__ = ["SimulationResult", "NonFiniteStateError", "simulate", "Method"]

Method = Literal["auto", "pattern", "quiet"]
_PATTERN_MAX_DIM = 32      # "auto" uses the pattern engine while 2 N n <= this
_PATTERN_HARD_MAX = 512    # beyond this the dense 2Nn x 2Nn stacks make no sense


def _leader(E: np.ndarray, v0: np.ndarray, steps: int) -> tuple[np.ndarray, int | None]:
    r""":math:`v(t_{\text{steps}}) = E^{\text{steps}} v_0`, the first step it is not finite."""
    def at(k: int) -> np.ndarray:
        with np.errstate(all="ignore"):
            return np.linalg.matrix_power(E, k) @ v0

    v = at(steps)
    if np.all(np.isfinite(v)):
        return v, None
    lo, hi = 0, steps                                         # v(lo) finite, v(hi) not
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if np.all(np.isfinite(at(mid))) else (lo, mid)
    return v, hi


def simulate(problem: Problem, *, record_errors: bool = True, method: Method = "auto"
             ) -> SimulationResult:
    r"""Simulate the whole network at :math:`t_0..t_{\text{steps}}`, exactly for the ZOH.

    Implements eqs. (25) with :math:`D = \mathrm{diag}(d)` (:math:`d_i = 1`: the plain observer
    (2)), (3) and the event rule (4); identical, up to rounding, to stepping the per-agent
    :class:`~etswarm.protocol.observer.FollowerObserver` state machines
    (:func:`etswarm.protocol.sim.reference.simulate_agents`), including the event sequence.

    Parameters
    ----------
    problem
        The run's numbers (:class:`~etswarm.protocol.problem.Problem`): ``E``, ``Phi``, ``H``,
        the gains, triggers, initial states and ``steps``.
    record_errors
        Keep :math:`\|\eta_i(t_k) - v(t_k)\|` for every step (``result.error``).
    method
        The block engine (module docstring); both are exact, ``"auto"`` takes ``"pattern"``
        when :math:`2Nn \le 32`.

    Returns
    -------
    SimulationResult
        Event steps, final states and (optionally) the error norms.

    Raises
    ------
    NonFiniteStateError
        Naming the step, if the state overflows.
    """
    p = problem
    if method not in ("auto", "pattern", "quiet"):
        raise SpecError(f"unknown method {method!r}; expected 'auto', 'pattern' or 'quiet'",
                        field="method")
    if p.faults:
        from etswarm.protocol.sim.reference import simulate_agents

        return simulate_agents(p)
    if p.keepalive and method == "pattern":
        raise SpecError("the pattern engine has no keepalive; use method='quiet' or 'auto'",
                        field="method")
    if method == "auto":
        method = "pattern" if 2 * p.N * p.n <= _PATTERN_MAX_DIM and not p.keepalive \
            else "quiet"
    elif method == "pattern" and 2 * p.N * p.n > _PATTERN_HARD_MAX:
        raise SpecError(f"the pattern engine works with dense 2Nn x 2Nn matrices and 2Nn = "
                        f"{2 * p.N * p.n} > {_PATTERN_HARD_MAX}; use method='quiet' or 'auto'",
                        field="method")
    v, v_bad = _leader(p.E, p.v0, p.steps)
    rec = Recorder(p.N, p.steps, record_errors)
    if rec.error is not None:
        rec.error[0] = np.linalg.norm(p.eta0 - p.v0, axis=1)
    thr = Thresholds(p.triggers, p.h, p.steps)
    run = run_pattern if method == "pattern" else run_quiet
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            X = run(p, thr, rec)
    except NonFiniteStateError as exc:
        if v_bad is None or exc.step <= v_bad:
            raise
    if v_bad is not None:
        raise NonFiniteStateError(v_bad, p.h, NonFiniteStateError.LEADER)
    eta = X[:, 0].T + v
    return SimulationResult(steps=p.steps, h=p.h, followers=p.N, event_steps=rec.event_steps(),
                            eta=eta, v=v, error=rec.error, eta_hat=eta - X[:, 1].T,
                            forced_steps=rec.forced() if p.keepalive else None)
