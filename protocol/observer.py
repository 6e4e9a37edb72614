r"""The per-agent update rule: one follower's observer, predictors and trigger, written once.

Follower :math:`i` runs, at the sampling instants :math:`t_k = kh` (paper eqs. (2),
(3), (4)), exactly discretised with :math:`E = e^{Sh}`,
:math:`\Phi = \int_0^h e^{S\tau}d\tau`:

.. math::
    \eta_i(t_{k+1}) &= E\,\eta_i(t_k) + \Phi\, \mu d_i \sum_{j\in\mathcal N_i}
        a_{ij}\big(\hat\eta_j(t_k) - \hat\eta_i(t_k)\big),\\
    \hat\eta_p(t_{k+1}^-) &= E\,\hat\eta_p(t_k), \qquad p \in \{i\}\cup\mathcal N_i ,

with :math:`\hat\eta_0 = v` (the leader's sample, itself :math:`v(t_{k+1}) = E v(t_k)`).

Conventions (see ``docs/conventions.md``):

* :math:`t_0` is every follower's 0-th event: :math:`\hat\eta_i(0) = \eta_i(0)` is broadcast;
* at :math:`t_k`, :math:`k \ge 1`, follower :math:`i` fires iff
  :math:`\|\eta_i(t_k) - \hat\eta_i(t_k^-)\| > f_i(t_k)` (strict); then
  :math:`\hat\eta_i(t_k) = \eta_i(t_k)` and it broadcasts :math:`(i, k, l, \eta_i(t_k))`;
* followers adjacent to the leader receive :math:`v(t_k)` at every step;
* with a keepalive of ``M`` steps (``docs/faults.md``; not in the paper), a follower that has
  not broadcast for ``M`` steps broadcasts anyway (a *forced* event: same reset, same message),
  so a lost broadcast misleads its neighbours for at most ``M`` steps. ``M = 0``: off.

A step is three calls, in order: :meth:`FollowerObserver.decide` (trigger, maybe a broadcast),
:meth:`FollowerObserver.receive` for each neighbour broadcast of this step (and the leader's
sample), then :meth:`FollowerObserver.update`. A broadcast of an earlier step ``m < k`` (late) is
still applied exactly: the predictor is open loop, so it is rolled forward with :math:`E^{k-m}`.
A neighbour (or leader sample) that sent nothing keeps its open-loop prediction.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from etswarm.protocol.triggers import Trigger

__all__ = ["Broadcast", "FollowerObserver", "LeaderGenerator", "QuietRun", "THRESHOLD_CHUNK"]

#: thresholds :math:`f_i(t_k)` are evaluated this many steps at a time (one vectorised call)
THRESHOLD_CHUNK = 256


@dataclass(frozen=True)
class Broadcast:
    """An event of follower ``sender`` at step ``step``: its ``index``-th event, value ``eta``.

    ``sender = 0`` is a leader sample :math:`v(t_k)` (``index`` = ``step``). ``forced``: not
    the trigger (4) but a keepalive or a rejoin made it (it never crosses the wire: a receiver
    treats every broadcast alike).
    """

    sender: int
    step: int
    index: int
    eta: np.ndarray
    forced: bool = False


class LeaderGenerator:
    r"""The leader, eq. (1): :math:`v(t_{k+1}) = e^{Sh} v(t_k)`, sampled every step."""

    def __init__(self, E: np.ndarray, v0: np.ndarray):
        self.E = np.asarray(E, dtype=float)
        self.v = np.array(v0, dtype=float)
        self.k = 0

    def sample(self) -> Broadcast:
        return Broadcast(0, self.k, self.k, self.v.copy())

    def advance(self) -> None:
        self.v = self.E @ self.v
        self.k += 1


@dataclass(frozen=True)
class QuietRun:
    r""":meth:`FollowerObserver.lookahead`: from step ``start``, ``quiet = len(etas)`` steps
    without a broadcast; ``etas[j]``, ``preds[j]``: :math:`\eta_i` and the predictors at
    ``start + j + 1``. ``quiet`` below the limit asked for: step ``start + quiet`` broadcasts."""

    start: int
    etas: list[np.ndarray]
    preds: list[np.ndarray]
    thresholds: list[float]
    thresholds_from: int

    @property
    def quiet(self) -> int:
        return len(self.etas)


class FollowerObserver:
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
        # per-step constants and scratch (the same numpy operations as the formulas, in the
        # same order, only without re-deriving the constants: the numbers are unchanged)
        self._wsum = self.weights.sum()
        self._ET = self.E.T                     # a view, as in ``pred @ E.T``
        self._a, self._b = np.empty(n), np.empty(n)
        self._thr: list[float] = []             # f_i(t_k) for k = _thr_k0 ..
        self._thr_k0 = 0

    def threshold(self, k: int) -> float:
        """:math:`f_i(t_k)` (the trigger at :math:`t_k = kh`), from a cache filled
        :data:`THRESHOLD_CHUNK` steps at a time by one vectorised call of the trigger: the same
        elementwise operations on the same :math:`kh` as ``trigger.threshold(k * h)``."""
        i = k - self._thr_k0
        thr = self._thr
        if 0 <= i < len(thr):
            return thr[i]
        t = np.arange(k, k + THRESHOLD_CHUNK, dtype=float) * self.h
        self._thr = np.asarray(self.trigger.threshold(t), dtype=float).tolist()
        self._thr_k0 = k
        return self._thr[0]

    # -- the three calls of one step ---------------------------------------------------------
    def decide(self) -> Broadcast | None:
        """Evaluate the trigger at :math:`t_k`; on an event reset the own predictor, return it.

        Also broadcasts (``forced``) when the keepalive is due (``M`` steps since the last own
        broadcast) or after :meth:`resume`."""
        if self._decided:
            raise RuntimeError(f"follower {self.id}: decide() called twice at step {self.k}")
        self._decided = True
        forced = self._due()
        if forced is None:
            return None
        self.force_next = False
        self.pred[0] = self.eta
        self.pred_step[0] = self.k
        b = Broadcast(self.id, self.k, self.events, self.eta.copy(), forced)
        self.events += 1
        self.forced += forced
        return b

    def _due(self) -> bool | None:
        """Does step k broadcast? ``None``: no; ``False``: the trigger (4) fires (or t0);
        ``True``: forced (the keepalive is due, or the first decision after a rejoin)."""
        if self.k > 0 and not self.force_next:
            d = self.eta - self.pred[0]
            gap = math.sqrt(d.dot(d))   # np.linalg.norm's own operations: sqrt(x.dot(x))
            if gap > self.threshold(self.k):
                return False
            if self.keepalive and self.k - self.pred_step[0] >= self.keepalive:
                return True
            return None
        return self.force_next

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
        self._advance()
        self._decided = False

    def _advance(self) -> None:
        # rel = w @ pred[1:] - sum(w) pred[0]; eta = E eta + Phi (gain rel); pred = pred E^T,
        # each product the same BLAS call as the formula's, into scratch buffers
        P, a, b = self.pred, self._a, self._b
        np.matmul(self.weights, P[1:], out=a)
        np.multiply(self._wsum, P[0], out=b)
        np.subtract(a, b, out=a)
        np.multiply(self.gain, a, out=a)
        eta = self.E @ self.eta
        eta += np.matmul(self.Phi, a, out=b)
        self.eta = eta
        self.pred = P @ self._ET
        self.k += 1

    # -- quiet steps in a batch (a follower that does not hear the leader) -------------------
    def lookahead(self, limit: int) -> QuietRun:
        r"""The next at most ``limit`` steps as they go if no broadcast arrives, without
        changing this observer: each is :meth:`decide`'s check and :meth:`update`'s arithmetic
        (the same methods, on a copy: the same numbers), and the run stops before the first
        step whose decision would broadcast (the trigger (4), the keepalive or a rejoin's
        forced broadcast).

        For a follower whose in-neighbours are all followers, whose broadcasts are the only
        input, the steps of the returned :class:`QuietRun` are exactly what stepping every
        tick gives while nothing arrives: an agent may sleep until step ``k + run.quiet``
        (or the first arrival) and then :meth:`commit` the steps it slept through."""
        if self._decided:
            raise RuntimeError(f"follower {self.id}: lookahead() after decide() at step "
                               f"{self.k}")
        twin = self._twin()
        etas: list[np.ndarray] = []
        preds: list[np.ndarray] = []
        while len(etas) < limit and twin._due() is None:   # decide(): no broadcast
            twin._advance()                                  # update()
            etas.append(twin.eta)
            preds.append(twin.pred)
        return QuietRun(self.k, etas, preds, self._thr, self._thr_k0)

    def commit(self, run: QuietRun, steps: int) -> None:
        """Adopt the first ``steps`` steps of ``run`` (a :meth:`lookahead` from this very
        state): afterwards the observer is exactly as if it had decided (no broadcast) and
        updated ``steps`` times."""
        if run.start != self.k or self._decided:
            raise RuntimeError(f"follower {self.id}: the lookahead from step {run.start} does "
                               f"not start at this state (step {self.k})")
        if not 0 <= steps <= len(run.etas):
            raise ValueError(f"follower {self.id}: can commit 0..{len(run.etas)} quiet steps, "
                             f"not {steps}")
        if steps:
            self.eta = run.etas[steps - 1]
            self.pred = run.preds[steps - 1].copy()   # decide() writes into its own
            self.k += steps
            self._thr, self._thr_k0 = run.thresholds, run.thresholds_from

    def _twin(self) -> FollowerObserver:
        twin = object.__new__(FollowerObserver)
        twin.__dict__.update(self.__dict__)
        twin.pred = self.pred.copy()
        twin.pred_step = self.pred_step.copy()
        twin._a, twin._b = np.empty_like(self._a), np.empty_like(self._b)
        return twin

    # -- a rejoin after a death (docs/faults.md) ---------------------------------------------
    def snapshot(self) -> dict[str, np.ndarray]:
        """The whole state at :math:`t_k` (before the decision), as arrays (a checkpoint)."""
        return {"k": np.array(self.k), "eta": self.eta.copy(), "pred": self.pred.copy(),
                "pred_step": self.pred_step.copy(), "events": np.array(self.events)}

    def restore(self, snap: Mapping[str, np.ndarray]) -> None:
        """Back to a :meth:`snapshot` (taken by this follower, maybe in another process)."""
        if np.shape(snap["pred"]) != self.pred.shape:
            raise ValueError(f"follower {self.id}: the checkpoint has predictors of shape "
                             f"{np.shape(snap['pred'])}, expected {self.pred.shape}")
        self.k = int(snap["k"])
        self.eta = np.array(snap["eta"], dtype=float)
        self.pred = np.array(snap["pred"], dtype=float)
        self.pred_step = np.array(snap["pred_step"], dtype=np.int64)
        self.events = int(snap["events"])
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

    # -- views ---------------------------------------------------------------------------------
    @property
    def own_prediction(self) -> np.ndarray:
        """:math:`\\hat\\eta_i(t_k)` after :meth:`decide`, :math:`\\hat\\eta_i(t_k^-)` before."""
        return self.pred[0].copy()
