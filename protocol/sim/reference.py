r"""Reference simulator: the network as N per-agent state machines, stepped in a Python loop.

Each follower is a :class:`~protocol.observer.FollowerObserver` (the one implementation of the
update rule, paper eqs. (compensatorcancel), (exosystem1), (setrigger)) and the leader a
:class:`~protocol.observer.LeaderGenerator`. At every sampling instant :math:`t_k`:

1. every follower calls ``decide()`` (at :math:`t_0` everybody broadcasts);
2. the leader's sample :math:`v(t_k)` and every broadcast of this step are delivered, via
   ``receive()``, to the sender's out-neighbours;
3. every follower calls ``update()`` and the leader advances (not after the last step).

This is slow and obviously faithful; :func:`protocol.simulator.simulate` is checked against it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..observer import FollowerObserver, LeaderGenerator
from ..triggers import Trigger
from .simulator import _E_OVERFLOW, _V_OVERFLOW, NonFiniteStateError, SimulationResult, _prepare

__all__ = ["simulate_agents"]


def _neighbours(topology: object, A: Any, a0: np.ndarray) -> list[dict[int, float]]:
    """In-neighbour maps ``{j: a_ij}`` (0 = leader), from ``topology.in_neighbours`` if dense."""
    N = a0.shape[0]
    if isinstance(getattr(topology, "A", None), np.ndarray) and hasattr(topology, "in_neighbours"):
        return [topology.in_neighbours(i) for i in range(1, N + 1)]
    out = []
    for r in range(N):
        lo, hi = A.indptr[r], A.indptr[r + 1]
        row = {int(j) + 1: float(w) for j, w in zip(A.indices[lo:hi], A.data[lo:hi], strict=True)
               if w != 0}
        out.append({0: float(a0[r]), **row} if a0[r] != 0 else row)
    return out


def _norm(x: np.ndarray) -> float:
    """Euclidean norm; rescaled only if the squares overflow (finite for every finite ``x``)."""
    r = float(np.linalg.norm(x))
    if r == np.inf and np.all(np.isfinite(x)):
        s = float(np.abs(x).max())
        r = s * float(np.linalg.norm(x / s))
    return r


def simulate_agents(S: object, topology: object, *, h: float, mu: float, d: object = None,
                    triggers: Trigger | Sequence[Trigger], v0: object, eta0: object,
                    steps: int) -> SimulationResult:
    r"""Step N :class:`FollowerObserver` s and a :class:`LeaderGenerator` for ``steps`` steps.

    Same arguments, conventions and result as :func:`protocol.simulator.simulate` (errors are
    always recorded): follower ``i`` gets gain :math:`\mu d_i` and in-neighbours
    ``topology.in_neighbours(i)``. Raises :class:`~protocol.simulator.NonFiniteStateError` at the
    first step where :math:`v(t_k)` or some :math:`\eta_i(t_k) - v(t_k)` is not finite.
    """
    p = _prepare(S, topology, h=h, mu=mu, d=d, triggers=triggers, v0=v0, eta0=eta0, steps=steps)
    N = p.N
    nbrs = _neighbours(topology, p.A, p.a0)
    agents = [FollowerObserver(i, nbrs[i - 1], E=p.E, Phi=p.Phi, gain=float(p.gains[i - 1]),
                               trigger=p.triggers[i - 1], h=p.h, eta0=p.eta0[i - 1])
              for i in range(1, N + 1)]
    listeners: list[list[int]] = [[] for _ in range(N + 1)]
    for i, nb in enumerate(nbrs, start=1):
        for j in nb:
            listeners[j].append(i)
    leader = LeaderGenerator(p.E, p.v0)
    error = np.empty((p.steps + 1, N))
    events: list[list[int]] = [[] for _ in range(N)]
    with np.errstate(all="ignore"):        # overflow is detected and reported below
        for k in range(p.steps + 1):
            for i, a in enumerate(agents):
                error[k, i] = _norm(a.eta - leader.v)
            if not (np.all(np.isfinite(leader.v)) and np.all(np.isfinite(error[k]))):
                raise NonFiniteStateError(
                    k, p.h, _E_OVERFLOW if np.all(np.isfinite(leader.v)) else _V_OVERFLOW)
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
