"""The follower observer as it was before the CPU work of issue 9 (commit 476cf32), frozen.

A test oracle only: :class:`~etswarm.protocol.observer.FollowerObserver` (optimised: fewer
numpy calls per step, cached thresholds, batched quiet steps) must reproduce this class's
every decision and every number bit for bit (``tests/protocol/test_observer_fast.py``). Not used by
the package; do not "fix" it.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from etswarm.protocol.observer import Broadcast
from etswarm.protocol.triggers import Trigger

__all__ = ["OracleObserver"]


class OracleObserver:
    r"""Follower ``agent_id``'s mixed time- and event-triggered observer (one state machine).

    ``initial`` optionally gives the values of the in-neighbours' t0 broadcasts
    (:math:`\eta_j(0)`, and :math:`v(0)` for the leader, ``j = 0``) in advance: they are
    then in the predictors before any message arrives, and the t0 broadcasts, which carry the
    same values, change nothing — however late they are.
    """

    def __init__(self, agent_id: int, in_neighbours: Mapping[int, float], *, E: np.ndarray,
                 Phi: np.ndarray, gain: float, trigger: Trigger, h: float, eta0: np.ndarray,
                 initial: Mapping[int, np.ndarray] | None = None, keepalive: int = 0):
        if agent_id < 1:
            raise ValueError(f"follower ids start at 1, got {agent_id}")
        self.id = agent_id
        self.E = np.asarray(E, dtype=float)
        self.Phi = np.asarray(Phi, dtype=float)
        self.gain = float(gain)  # mu * d_i
        self.trigger = trigger
        self.h = float(h)
        self.keepalive = int(keepalive)
        self.neighbours = tuple(sorted(in_neighbours))
        self.weights = np.array([in_neighbours[j] for j in self.neighbours], dtype=float)
        self._row = {j: r + 1 for r, j in enumerate(self.neighbours)}  # row 0 is own predictor
        n = self.E.shape[0]
        self.eta = np.array(eta0, dtype=float).reshape(n)
        # predictors hat-eta_p(t_k): row 0 own, then one per in-neighbour (0 = leader)
        self.pred = np.zeros((1 + len(self.neighbours), n))
        self.pred_step = np.full(1 + len(self.neighbours), -1, dtype=np.int64)
        # the t0 broadcasts are known in advance when the initial states are (a shared plan):
        # then a late t0 broadcast changes nothing (it carries exactly these values)
        for j, x in (initial or {}).items():
            row = self._row[j]
            self.pred[row] = np.asarray(x, dtype=float).reshape(n)
            self.pred_step[row] = 0
        self.k = 0
        self.events = 0  # index of the next event l
        self.late = 0    # broadcasts applied after their step (rolled forward)
        self.forced = 0  # broadcasts made by the keepalive (or a rejoin), not the trigger
        self.force_next = False  # the next decision broadcasts whatever the trigger says
        self._decided = False

    # -- the three calls of one step ---------------------------------------------------------
    def decide(self) -> Broadcast | None:
        """Evaluate the trigger at :math:`t_k`; on an event reset the own predictor, return it.

        Also broadcasts (``forced``) when the keepalive is due (``M`` steps since the last own
        broadcast) or after :meth:`resume`."""
        if self._decided:
            raise RuntimeError(f"follower {self.id}: decide() called twice at step {self.k}")
        self._decided = True
        forced = False
        if self.k > 0 and not self.force_next:
            gap = self._gap()
            if not gap > float(self.trigger.threshold(self.k * self.h)):
                if not (self.keepalive and self.k - self.pred_step[0] >= self.keepalive):
                    return None
                forced = True
        elif self.force_next:
            forced, self.force_next = True, False
        self.pred[0] = self.eta
        self.pred_step[0] = self.k
        b = Broadcast(self.id, self.k, self.events, self.eta.copy(), forced)
        self.events += 1
        self.forced += forced
        return b

    def _gap(self) -> float:
        """The trigger's gap, the norm of eta minus the own predictor (a method only so that a
        test oracle may round it otherwise: ``observer_ieee.py``)."""
        return float(np.linalg.norm(self.eta - self.pred[0]))

    def receive(self, b: Broadcast) -> bool:
        """Apply a neighbour's broadcast (or the leader's sample); return ``True`` if it was late.

        Broadcasts from non-neighbours and ones older than what the predictor already holds are
        ignored (returns ``False``). A broadcast from a future step is an error.
        """
        row = self._row.get(b.sender)
        if row is None or b.step <= self.pred_step[row]:
            return False
        if b.step > self.k:
            raise ValueError(f"follower {self.id} at step {self.k} got a broadcast of "
                             f"follower {b.sender} from the future step {b.step}")
        x = np.asarray(b.eta, dtype=float)
        late = b.step < self.k
        if late:
            x = np.linalg.matrix_power(self.E, self.k - b.step) @ x
            self.late += 1
        self.pred[row] = x
        self.pred_step[row] = b.step
        return late

    def update(self) -> None:
        """Advance :math:`\\eta_i` and every predictor from :math:`t_k` to :math:`t_{k+1}`."""
        if not self._decided:
            raise RuntimeError(f"follower {self.id}: update() before decide() at step {self.k}")
        rel = self.weights @ self.pred[1:] - self.weights.sum() * self.pred[0]
        self.eta = self.E @ self.eta + self.Phi @ (self.gain * rel)
        self.pred = self.pred @ self.E.T
        self.k += 1
        self._decided = False

    def resume(self, k: int, predictions: Mapping[int, tuple[np.ndarray, int]]) -> None:
        r"""Rejoin at step ``k >= self.k`` after being dead since ``self.k``.

        The own estimate and every predictor run open loop over the gap,
        :math:`\eta_i(t_k) = E^{k-k_d}\eta_i(t_{k_d})`; ``predictions[j] = (x, l)`` then sets
        in-neighbour ``j``'s predictor to :math:`\hat\eta_j(t_k) = x`, the value ``j`` itself
        holds, whose last broadcast was at step ``l`` (later broadcasts of ``j`` still apply).
        The next decision broadcasts (forced), and the event index jumps to ``k`` (indices stay
        increasing, ``l <= k``, across the gap).
        """
        if k < self.k:
            raise ValueError(f"follower {self.id}: cannot resume at step {k} < {self.k}")
        if k > self.k:
            Em = np.linalg.matrix_power(self.E, k - self.k)
            self.eta = Em @ self.eta
            self.pred = self.pred @ Em.T
        for j, (x, last) in predictions.items():
            row = self._row.get(j)
            if row is None:
                raise ValueError(f"follower {self.id}: {j} is not an in-neighbour")
            self.pred[row] = np.asarray(x, dtype=float)
            self.pred_step[row] = last
        self.k = k
        self.events = max(self.events, k)
        self.force_next = True
        self._decided = False

    @property
    def own_prediction(self) -> np.ndarray:
        return self.pred[0].copy()
