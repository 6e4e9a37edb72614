r"""Reference simulator: the network as N per-agent state machines, stepped in a Python loop.

Each follower is a :class:`~etswarm.protocol.observer.FollowerObserver` (the one implementation
of the update rule, paper eqs. (25), (3), (4)) and the leader a
:class:`~etswarm.protocol.observer.LeaderGenerator`. At every sampling instant :math:`t_k`:

1. every follower calls ``decide()`` (at :math:`t_0` everybody broadcasts);
2. the leader's sample :math:`v(t_k)` and every broadcast of this step are delivered, via
   ``receive()``, to the sender's out-neighbours;
3. every follower calls ``update()`` and the leader advances (not after the last step).

This is slow and obviously faithful; :func:`etswarm.protocol.sim.simulator.simulate` is checked
against it.
"""

from __future__ import annotations

import numpy as np

from ..problem import Problem
from .result import NonFiniteStateError, SimulationResult

__all__ = ["simulate_agents"]


def _norm(x: np.ndarray) -> float:
    """Euclidean norm; rescaled only if the squares overflow (finite for every finite ``x``)."""
    r = float(np.linalg.norm(x))
    if r == np.inf and np.all(np.isfinite(x)):
        s = float(np.abs(x).max())
        r = s * float(np.linalg.norm(x / s))
    return r


def simulate_agents(problem: Problem) -> SimulationResult:
    r"""Step N :class:`FollowerObserver` s and a :class:`LeaderGenerator` for ``problem.steps``.

    Same conventions and result as :func:`etswarm.protocol.sim.simulator.simulate` (errors are
    always recorded): follower ``i`` is ``problem.follower(i)`` (gain :math:`\mu d_i`, its
    in-neighbours). Raises :class:`NonFiniteStateError` at the first step where :math:`v(t_k)`
    or some :math:`\eta_i(t_k) - v(t_k)` is not finite.
    """
    p = problem
    N = p.N
    agents = [p.follower(i) for i in range(1, N + 1)]
    listeners = [p.out_neighbours(j) for j in range(N + 1)]
    leader = p.leader()
    error = np.empty((p.steps + 1, N))
    events: list[list[int]] = [[] for _ in range(N)]
    with np.errstate(all="ignore"):        # overflow is detected and reported below
        for k in range(p.steps + 1):
            for i, a in enumerate(agents):
                error[k, i] = _norm(a.eta - leader.v)
            if not (np.all(np.isfinite(leader.v)) and np.all(np.isfinite(error[k]))):
                raise NonFiniteStateError(
                    k, p.h, NonFiniteStateError.ESTIMATE if np.all(np.isfinite(leader.v))
                    else NonFiniteStateError.LEADER)
            sent = [b for a in agents if (b := a.decide()) is not None]
            sample = leader.sample()
            for i in listeners[0]:
                agents[i - 1].receive(sample)
            for b in sent:
                events[b.sender - 1].append(k)
                for i in listeners[b.sender]:
                    agents[i - 1].receive(b)
            if k < p.steps:
                for a in agents:
                    a.update()
                leader.advance()
    return SimulationResult(
        steps=p.steps, h=p.h, followers=N,
        event_steps=tuple(np.array(e, dtype=np.int64) for e in events),
        eta=np.array([a.eta for a in agents]), v=leader.v.copy(), error=error,
        eta_hat=np.array([a.own_prediction for a in agents]))
