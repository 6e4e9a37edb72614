r"""Reference simulator: the network as N per-agent state machines, stepped in a Python loop.

Each follower is a :class:`~etswarm.protocol.observer.FollowerObserver` (the one implementation
of the update rule, paper eqs. (25), (3), (4)) and the leader a
:class:`~etswarm.protocol.observer.LeaderGenerator`. At every sampling instant :math:`t_k`:

0. an agent killed at :math:`k` stops; one restarted at :math:`k` resumes
   (:meth:`~etswarm.protocol.observer.FollowerObserver.resume`: its own state run open loop
   over the gap, each live in-neighbour's predictor taken from that neighbour; a forced
   broadcast follows) — only with injected faults (:attr:`Problem.faults`);
1. every live follower calls ``decide()`` (at :math:`t_0` everybody broadcasts);
2. the messages due at :math:`k` are delivered, via ``receive()``, to the live out-neighbours of
   their sender, oldest step first, then by sender (as an agent applies them): the leader's
   sample :math:`v(t_k)` and this step's broadcasts, and those held back by a link delay; a link
   fault may drop a message or hold it ``d`` steps (:meth:`FaultPlan.fate`, the same rule the
   agents apply);
3. every live follower calls ``update()`` and the leader advances (not after the last step).

This is slow and obviously faithful: the swarm's agents run exactly these calls, so a run
matches it to rounding (``docs/swarm.md``); :func:`etswarm.protocol.sim.simulator.simulate` is
checked against it.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Mapping

import numpy as np

from etswarm.protocol.faults import DROPPED
from etswarm.protocol.observer import Broadcast, ObserverBank
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import NonFiniteStateError, SimulationResult

__all__ = ["simulate_agents", "Deliveries"]

#: what each follower applied, as observed: receiver -> {(sender, step): the step whose update
#: applied it; < 0 if none did (it came after the last update, or a fault dropped it)}
Deliveries = Mapping[int, Mapping[tuple[int, int], int]]


def _norm(x: np.ndarray) -> float:
    """Euclidean norm; rescaled only if the squares overflow (finite for every finite ``x``)."""
    r = float(np.linalg.norm(x))
    if r == np.inf and np.all(np.isfinite(x)):
        s = float(np.abs(x).max())
        r = s * float(np.linalg.norm(x / s))
    return r


def simulate_agents(problem: Problem, *, deliveries: Deliveries | None = None
                    ) -> SimulationResult:
    r"""Step N :class:`FollowerObserver` s and a :class:`LeaderGenerator` for ``problem.steps``.

    Same conventions and result as :func:`etswarm.protocol.sim.simulator.simulate` (errors are
    always recorded), plus the keepalive (:attr:`Problem.keepalive`) and the injected faults
    (:attr:`Problem.faults`; a dead follower's ``error`` is NaN and ``alive`` says when):
    follower ``i`` is ``problem.follower(i)`` (gain :math:`\mu d_i`, its in-neighbours). Raises
    :class:`NonFiniteStateError` at the first step where :math:`v(t_k)` or some live
    :math:`\eta_i(t_k) - v(t_k)` is not finite.

    ``deliveries`` replaces the schedule of step 2 (and the link faults' fate) by the one a
    swarm observed (:data:`Deliveries`: a late message is applied at the step that applied it,
    one never applied is dropped, one not listed for its receiver never arrived): with it, the
    reference replays a run whose messages were late, and a correct run still matches it to
    rounding. Not with kills (a restart's catch-up is not a delivery).
    """
    if deliveries is not None and problem.faults.kills:
        raise ValueError("a replay of observed deliveries does not cover killed agents")
    run = _ReferenceRun(problem, deliveries)
    with np.errstate(all="ignore"):        # overflow is detected and reported below
        for k in range(problem.steps + 1):
            run.step(k)
    return run.result()


class _ReferenceRun:
    """The state of :func:`simulate_agents` and its steps 0-3 (module docstring)."""

    def __init__(self, p: Problem, deliveries: Deliveries | None):
        self.p, self.deliveries = p, deliveries
        N = p.N
        self.agents = [p.follower(i) for i in range(1, N + 1)]
        ObserverBank.gather(self.agents)       # advanced together (the same numbers)
        self.listeners = [p.out_neighbours(j) for j in range(N + 1)]
        self.leader = p.leader()
        self.kills = {k.agent: k for k in p.faults.kills}
        self.lossy = p.faults.has_link_faults
        self.held: defaultdict[int, list[tuple[int, Broadcast]]] = defaultdict(list)
        self.error = np.empty((p.steps + 1, N))
        self.alive = np.ones((p.steps + 1, N + 1), dtype=bool)
        self.events: list[list[int]] = [[] for _ in range(N)]
        self.forced: list[list[int]] = [[] for _ in range(N)]

    def step(self, k: int) -> None:
        self._kill_and_restart(k)
        self._record_errors(k)
        sent = self._decide(k)
        self._deliver(k, sent)
        if k < self.p.steps:
            live = self.alive[k]
            for i, a in enumerate(self.agents):
                if live[i + 1]:
                    a.update()
            self.leader.advance()

    def _kill_and_restart(self, k: int) -> None:
        """Step 0: who is alive at ``k``; a restarted follower resumes from its neighbours."""
        agents, alive = self.agents, self.alive
        for who, kill in self.kills.items():
            alive[k, who] = not kill.dead_at(k)
        for who, kill in self.kills.items():
            if kill.restart == k and who > 0:
                agents[who - 1].resume(k, {
                    j: ((self.leader.v.copy(), k) if j == 0 else
                        (agents[j - 1].pred[0].copy(), int(agents[j - 1].pred_step[0])))
                    for j in agents[who - 1].neighbours if alive[k, j]})

    def _record_errors(self, k: int) -> None:
        r""":math:`\|\eta_i(t_k) - v(t_k)\|` of the live followers; :class:`NonFiniteStateError`
        where it (or :math:`v`) is not finite."""
        live, v = self.alive[k], self.leader.v
        for i, a in enumerate(self.agents):
            self.error[k, i] = _norm(a.eta - v) if live[i + 1] else np.nan
        if not (np.all(np.isfinite(v)) and np.all(np.isfinite(self.error[k][live[1:]]))):
            raise NonFiniteStateError(
                k, self.p.h, NonFiniteStateError.ESTIMATE if np.all(np.isfinite(v))
                else NonFiniteStateError.LEADER)

    def _decide(self, k: int) -> list[Broadcast]:
        """Step 1: the live followers' broadcasts at ``k``."""
        live = self.alive[k]
        sent = [b for i, a in enumerate(self.agents) if live[i + 1] and (b := a.decide())]
        for b in sent:
            self.events[b.sender - 1].append(k)
            if b.forced:
                self.forced[b.sender - 1].append(k)
        return sent

    def _deliver(self, k: int, sent: list[Broadcast]) -> None:
        """Step 2: the messages due at ``k`` to the live out-neighbours, oldest step first, then
        by sender; those a link fault (or the observed schedule) holds back, later."""
        live, faults = self.alive[k], self.p.faults
        now = self.held.pop(k, [])
        for b in ([self.leader.sample()] if live[0] else []) + sent:
            for i in self.listeners[b.sender]:
                if self.deliveries is not None:
                    at = self.deliveries.get(i, {}).get((b.sender, k), -1)
                    d = DROPPED if at < k else at - k
                else:
                    d = faults.fate(b.sender, i, k) if self.lossy else 0
                if d != DROPPED:
                    (now if d == 0 else self.held[k + d]).append((i, b))
        now.sort(key=lambda m: (m[1].step, m[1].sender))
        for i, b in now:
            if live[i]:
                self.agents[i - 1].receive(b)

    def result(self) -> SimulationResult:
        p, agents = self.p, self.agents
        return SimulationResult(
            steps=p.steps, h=p.h, followers=p.N,
            event_steps=tuple(np.array(e, dtype=np.int64) for e in self.events),
            eta=np.array([a.eta for a in agents]), v=self.leader.v.copy(), error=self.error,
            eta_hat=np.array([a.own_prediction for a in agents]),
            forced_steps=tuple(np.array(f, dtype=np.int64) for f in self.forced)
            if p.keepalive or p.faults.kills else None,
            alive=self.alive[:, 1:].copy() if self.kills else None)
