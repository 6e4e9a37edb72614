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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from etswarm.protocol.triggers import Trigger

__all__ = ["Broadcast", "FollowerObserver", "LeaderGenerator", "ObserverBank", "QuietRun",
           "THRESHOLD_CHUNK"]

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
        eta = np.array(eta0, dtype=float).reshape(n)
        # predictors hat-eta_p(t_k): row 0 own, then one per in-neighbour (0 = leader)
        pred = np.zeros((1 + len(self.neighbours), n))
        pred_step = np.full(1 + len(self.neighbours), -1, dtype=np.int64)
        # the t0 broadcasts are known in advance when the initial states are (a shared plan):
        # then a late t0 broadcast changes nothing (it carries exactly these values)
        for j, x in (initial or {}).items():
            row = self._row[j]
            pred[row] = np.asarray(x, dtype=float).reshape(n)
            pred_step[row] = 0
        self.k = 0
        self.events = 0  # index of the next event l
        self.late = 0    # broadcasts applied after their step (rolled forward)
        self.forced = 0  # broadcasts made by the keepalive (or a rejoin), not the trigger
        self.force_next = False  # the next decision broadcasts whatever the trigger says
        self._decided = False
        self._wsum = float(self.weights.sum())
        self._thr: list[float] = []             # f_i(t_k) for k = _thr_k0 ..
        self._thr_k0 = 0
        # the numbers live in a bank (a bank of one until a host gathers its followers into
        # one: ObserverBank.join); these are views of its rows, set by _bind
        self._bank: ObserverBank
        self._slot = 0
        self._eta = self._P = self._S = eta     # (bound below)
        ObserverBank(self.E, self.Phi).join(self, eta, pred, pred_step)

    def _bind(self, bank: ObserverBank, slot: int) -> None:
        """Point this observer's state at row ``slot`` of ``bank`` (its arrays' views)."""
        rows = 1 + len(self.neighbours)
        self._bank, self._slot = bank, slot
        self._eta, self._P, self._S = bank.eta[slot], bank.pred[slot, :rows], \
            bank.pred_step[slot, :rows]
        self._views = tuple(_readonly(a) for a in (self._eta, self._P, self._S))

    # -- the state, read only (write through the methods: the bank keeps derived values) ----
    @property
    def eta(self) -> np.ndarray:
        r""":math:`\eta_i(t_k)` (a read-only view: copy it to keep it)."""
        if self._bank.marked[self._slot]:
            self._bank.settle()
        return self._views[0]

    @property
    def pred(self) -> np.ndarray:
        r"""The predictors at :math:`t_k` (row 0 own, then one per in-neighbour in
        :attr:`neighbours` order; a read-only view)."""
        if self._bank.marked[self._slot]:
            self._bank.settle()
        return self._views[1]

    @property
    def pred_step(self) -> np.ndarray:
        """The step of the broadcast each predictor holds (-1: none; a read-only view)."""
        return self._views[2]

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
        bank = self._bank
        if bank.marked[self._slot]:
            bank.settle()
        self._decided = True
        forced = self._due()
        if forced is None:
            return None
        self.force_next = False
        eta = self._eta
        self._P[0] = eta
        self._S[0] = self.k
        bank.gaps[self._slot] = None
        b = Broadcast(self.id, self.k, self.events, eta.copy(), forced)
        self.events += 1
        self.forced += forced
        return b

    def _due(self) -> bool | None:
        """Does step k broadcast? ``None``: no; ``False``: the trigger (4) fires (or t0);
        ``True``: forced (the keepalive is due, or the first decision after a rejoin). The
        state is settled."""
        if self.k > 0 and not self.force_next:
            gap = self._bank.gaps[self._slot]
            if gap is None:
                gap = self._bank.gap(self._slot)
            if gap > self.threshold(self.k):
                return False
            if self.keepalive and self.k - self._S[0] >= self.keepalive:
                return True
            return None
        return self.force_next

    def receive(self, b: Broadcast) -> bool:
        """Apply a neighbour's broadcast (or the leader's sample); return ``True`` if it was late.

        Broadcasts from non-neighbours and ones older than what the predictor already holds are
        ignored (returns ``False``). A broadcast from a future step is an error.
        """
        return self.receive_values(b.sender, b.step, b.eta)

    def receive_values(self, sender: int, step: int, eta: Sequence[float] | np.ndarray
                       ) -> bool:
        """:meth:`receive` of the broadcast of ``sender`` at ``step`` with value ``eta``
        (e.g. a decoded message's tuple of floats)."""
        row = self._row.get(sender)
        if row is None or step <= self._S[row]:
            return False
        if step > self.k:
            raise ValueError(f"follower {self.id} at step {self.k} got a broadcast of "
                             f"follower {sender} from the future step {step}")
        bank = self._bank
        if bank.marked[self._slot]:
            bank.settle()
        late = step < self.k
        if late:
            self._P[row] = bank.power(self.k - step) @ np.asarray(eta, dtype=float)
            self.late += 1
        else:
            self._P[row] = eta
        self._S[row] = step
        return late

    def update(self) -> None:
        r"""Advance :math:`\eta_i` and every predictor from :math:`t_k` to :math:`t_{k+1}`.

        The arithmetic is the bank's (:meth:`ObserverBank.settle`), done when the state is next
        read: the followers of a host that update in one step are advanced together, each with
        exactly the operations it would have alone."""
        if not self._decided:
            raise RuntimeError(f"follower {self.id}: update() before decide() at step {self.k}")
        self._bank.mark(self._slot)
        self.k += 1
        self._decided = False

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
        twin = self.copy()
        etas: list[np.ndarray] = []
        preds: list[np.ndarray] = []
        while len(etas) < limit and twin.decide() is None:
            twin.update()
            etas.append(twin.eta.copy())
            preds.append(twin.pred.copy())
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
            self._set(run.etas[steps - 1], run.preds[steps - 1])
            self.k += steps
            self._thr, self._thr_k0 = run.thresholds, run.thresholds_from

    def copy(self) -> FollowerObserver:
        """An independent observer in this very state (a bank of its own)."""
        if self._bank.marked[self._slot]:
            self._bank.settle()
        twin = object.__new__(FollowerObserver)
        twin.__dict__.update(self.__dict__)
        ObserverBank(self.E, self.Phi).join(twin, self._eta, self._P, self._S)
        return twin

    def _set(self, eta: np.ndarray, pred: np.ndarray | None = None,
             pred_step: np.ndarray | None = None) -> None:
        """Write the state (settled first: nothing pending is lost or applied twice)."""
        if self._bank.marked[self._slot]:
            self._bank.settle()
        self._eta[:] = eta
        if pred is not None:
            self._P[:] = pred
        if pred_step is not None:
            self._S[:] = pred_step
        self._bank.gaps[self._slot] = None

    # -- a rejoin after a death (docs/faults.md) ---------------------------------------------
    def snapshot(self) -> dict[str, np.ndarray]:
        """The whole state at :math:`t_k` (before the decision), as arrays (a checkpoint)."""
        return {"k": np.array(self.k), "eta": self.eta.copy(), "pred": self.pred.copy(),
                "pred_step": self.pred_step.copy(), "events": np.array(self.events)}

    def restore(self, snap: Mapping[str, np.ndarray]) -> None:
        """Back to a :meth:`snapshot` (taken by this follower, maybe in another process)."""
        if np.shape(snap["pred"]) != self._P.shape:
            raise ValueError(f"follower {self.id}: the checkpoint has predictors of shape "
                             f"{np.shape(snap['pred'])}, expected {self._P.shape}")
        self._set(np.asarray(snap["eta"], dtype=float).reshape(self._eta.shape),
                  np.asarray(snap["pred"], dtype=float),
                  np.asarray(snap["pred_step"], dtype=np.int64))
        self.k = int(snap["k"])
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
        for j in predictions:
            if j not in self._row:
                raise ValueError(f"follower {self.id}: {j} is not an in-neighbour")
        pred = self.pred.copy()
        step = self.pred_step.copy()
        eta = self.eta.copy()
        if k > self.k:
            Em = np.linalg.matrix_power(self.E, k - self.k)
            eta = Em @ eta
            pred = pred @ Em.T
        for j, (x, last) in predictions.items():
            pred[self._row[j]] = np.asarray(x, dtype=float)
            step[self._row[j]] = last
        self._set(eta, pred, step)
        self.k = k
        self.events = max(self.events, k)
        self.force_next = True
        self._decided = False

    # -- views ---------------------------------------------------------------------------------
    @property
    def own_prediction(self) -> np.ndarray:
        """:math:`\\hat\\eta_i(t_k)` after :meth:`decide`, :math:`\\hat\\eta_i(t_k^-)` before."""
        return self.pred[0].copy()


#: at most this many rows to advance: one by one in Python floats. Measured here (n = 2): one row
#: costs about 7 us that way and the array path about 25 us for any few rows, so the float path
#: wins up to 3
_ROWS_ONE_BY_ONE = 3
#: powers :math:`E^m` a bank keeps for late broadcasts (the first this many distinct m asked)
_POWERS_KEPT = 64


def _readonly(a: np.ndarray) -> np.ndarray:
    v = a.view()
    v.flags.writeable = False
    return v


def _times(M: np.ndarray, X: np.ndarray) -> np.ndarray:
    r""":math:`M x` for every row :math:`x` of ``X`` (shape (..., n)), in the order
    :math:`(Mx)_a = (\dots((M_{a0}x_0 + M_{a1}x_1) + M_{a2}x_2) \dots)`: one rounding per product
    and per sum (IEEE 754, no fused multiply-add), so each row's numbers do not depend on the
    other rows, on their count, on the machine or on its BLAS."""
    out = X[..., 0, None] * M[:, 0]
    for j in range(1, M.shape[1]):
        out += X[..., j, None] * M[:, j]
    return out


class ObserverBank:
    r"""The numbers of many :class:`FollowerObserver` s (one run's: the same :math:`E`,
    :math:`\Phi`), stored row by row and advanced together.

    Row ``s`` holds follower's :math:`\eta_i` (``eta[s]``), its predictors (``pred[s, :1+d_i]``,
    row 0 its own; the rows beyond, up to the bank's largest in-degree, are zeros with weight
    zero) and their steps. :meth:`settle` applies :meth:`FollowerObserver.update`'s arithmetic
    to every row that updated since:

    .. math::
        r &= \big(\dots(a_{i1}\hat\eta_{j_1} + a_{i2}\hat\eta_{j_2}) + \dots\big)
             - d_i^a\,\hat\eta_i, \qquad
        \eta_i \leftarrow E\eta_i + \Phi(\mu d_i\, r), \qquad
        \hat\eta_p \leftarrow E\hat\eta_p

    (eqs. (3), (25); :math:`d_i^a = \sum_j a_{ij}`), each product and sum rounded once, in this
    order (:func:`_times`; the neighbours' sum gets a final :math:`+0`, which turns a
    :math:`-0` into :math:`+0` and changes nothing else), and the trigger's gap
    :math:`\|\eta_i - \hat\eta_i\|` as :math:`\sqrt{(\dots(g_0^2 + g_1^2) + \dots)}` for the
    next decision. A term of weight zero adds that same :math:`+0`, so a row's bits are the same
    in a bank of one and in a bank of any size, and on every machine: whether a host steps its
    followers together (one set of array operations for all) or one by one (Python floats, the
    same IEEE 754 operations) changes no number.

    Every :class:`FollowerObserver` is in a bank, its own until :meth:`join` moves it; its state
    is read through it (``eta`` and ``pred`` settle first) and written only by its methods.
    """

    def __init__(self, E: np.ndarray, Phi: np.ndarray):
        self.E = np.asarray(E, dtype=float)
        self.Phi = np.asarray(Phi, dtype=float)
        self.n = self.E.shape[0]
        self._E_rows, self._Phi_rows = self.E.tolist(), self.Phi.tolist()
        self.members: list[FollowerObserver | None] = []     # None: moved to another bank
        #: rows updated and not yet advanced (each at most once), and a flag per row
        self.pending: list[int] = []
        self.marked: list[bool] = []
        #: each row's gap for its next decision (None: to be computed)
        self.gaps: list[float | None] = []
        self._powers: dict[int, np.ndarray] = {}
        self._alloc(0, 0)

    @property
    def size(self) -> int:
        return len(self.members)

    def _alloc(self, cap: int, width: int) -> None:
        n = self.n
        self.width = width                                       # largest in-degree
        self.eta = np.zeros((cap, n))
        self.pred = np.zeros((cap, 1 + width, n))
        self.pred_step = np.full((cap, 1 + width), -1, dtype=np.int64)
        self.weights = np.zeros((cap, width))
        self.wsum = np.zeros(cap)
        self.gain = np.zeros(cap)

    def _grow(self, cap: int, width: int) -> None:
        """Room for ``cap`` rows and in-degrees up to ``width``; members keep their numbers."""
        old = (self.eta, self.pred, self.pred_step, self.weights, self.wsum, self.gain)
        m, w = self.size, self.width
        self._alloc(cap, width)
        self.eta[:m] = old[0][:m]
        self.pred[:m, :1 + w] = old[1][:m]
        self.pred_step[:m, :1 + w] = old[2][:m]
        self.weights[:m, :w] = old[3][:m]
        self.wsum[:m], self.gain[:m] = old[4][:m], old[5][:m]
        for s, o in enumerate(self.members):
            if o is not None:
                o._bind(self, s)

    def join(self, obs: FollowerObserver, eta: np.ndarray | None = None,
             pred: np.ndarray | None = None, pred_step: np.ndarray | None = None) -> None:
        """Move ``obs`` (and its numbers: ``eta``, ``pred``, ``pred_step``, default its own)
        into this bank, as its next row."""
        if not (np.array_equal(obs.E, self.E) and np.array_equal(obs.Phi, self.Phi)):
            raise ValueError(f"follower {obs.id}: another E or Phi than this bank's (a bank "
                             "holds the followers of one run)")
        if eta is None:                   # a move: its old bank keeps the row, vacated
            old = obs._bank
            if old.marked[obs._slot]:
                old.settle()
            eta, pred, pred_step = obs._eta.copy(), obs._P.copy(), obs._S.copy()
            old.members[obs._slot] = None
        assert pred is not None and pred_step is not None
        d = len(obs.neighbours)
        s = self.size
        if s >= self.eta.shape[0] or d > self.width:
            self._grow(max(2 * s, 1) if s >= self.eta.shape[0] else self.eta.shape[0],
                       max(d, self.width))
        self.members.append(obs)
        self.gaps.append(None)
        self.marked.append(False)
        self.eta[s] = eta
        self.pred[s, :1 + d] = pred
        self.pred_step[s, :1 + d] = pred_step
        self.weights[s, :d] = obs.weights
        self.wsum[s], self.gain[s] = obs._wsum, obs.gain
        obs._bind(self, s)

    @classmethod
    def gather(cls, observers: list[FollowerObserver]) -> ObserverBank:
        """One bank for ``observers`` (e.g. every follower of a packed host)."""
        if not observers:
            raise ValueError("a bank of no followers")
        bank = cls(observers[0].E, observers[0].Phi)
        bank._grow(len(observers), max(len(o.neighbours) for o in observers))
        for o in observers:
            bank.join(o)
        return bank

    def mark(self, slot: int) -> None:
        """Row ``slot`` updated (:meth:`FollowerObserver.update`): advance it at the next
        :meth:`settle`, which the first read of a marked row's state makes."""
        self.pending.append(slot)
        self.marked[slot] = True

    def settle(self) -> None:
        """Advance every pending row from :math:`t_k` to :math:`t_{k+1}` (the class's
        equations): a few rows one by one in Python floats (:meth:`_advance_row`: a lone
        follower's bank), more in one set of array operations; the same operations in the same
        order either way, so the same bits."""
        rows = self.pending
        if not rows:
            return
        self.pending = []
        marked = self.marked
        for s in rows:
            marked[s] = False
        m = len(rows)
        if m <= _ROWS_ONE_BY_ONE:
            for s in rows:
                self._advance_row(s)
            return
        # (a row is pending at most once: decide() settles before its update() can recur)
        if m == self.size:
            sel: slice | np.ndarray = slice(0, m)
        else:
            sel = np.array(rows)
        P = self.pred[sel]
        W = self.weights[sel]
        if self.width:
            rel = W[:, 0, None] * P[:, 1]
            for r in range(1, self.width):
                rel += W[:, r, None] * P[:, 1 + r]
            rel += 0.0               # what a zero-weight row adds: the same bits in any bank
        else:
            rel = np.zeros((m, self.n))
        rel -= self.wsum[sel, None] * P[:, 0]
        rel *= self.gain[sel, None]
        eta = _times(self.E, self.eta[sel])
        eta += _times(self.Phi, rel)
        P = _times(self.E, P)
        self.eta[sel] = eta
        self.pred[sel] = P
        g = eta - P[:, 0]
        sq = g[:, 0] * g[:, 0]
        for j in range(1, self.n):
            sq += g[:, j] * g[:, j]
        gaps = np.sqrt(sq).tolist()
        if isinstance(sel, slice):
            self.gaps[:m] = gaps
        else:
            for s, v in zip(rows, gaps, strict=True):
                self.gaps[s] = v

    def _advance_row(self, s: int) -> None:
        """:meth:`settle`'s arithmetic for row ``s`` alone, in Python floats (each operation an
        IEEE 754 double one, as numpy's elementwise ones: the same bits, at a fraction of the
        calls for one row)."""
        E, Phi, n, width = self._E_rows, self._Phi_rows, self.n, self.width
        P = self.pred[s].tolist()
        w = self.weights[s].tolist()
        wsum, gain = float(self.wsum[s]), float(self.gain[s])
        rel = []
        for c in range(n):
            if width:
                r = w[0] * P[1][c]
                for q in range(1, width):
                    r += w[q] * P[1 + q][c]
                r += 0.0
            else:
                r = 0.0
            r -= wsum * P[0][c]
            rel.append(r * gain)
        x = self.eta[s].tolist()
        eta = []
        for a in range(n):
            Ea, Pa = E[a], Phi[a]
            u = x[0] * Ea[0]
            v = rel[0] * Pa[0]
            for j in range(1, n):
                u += x[j] * Ea[j]
                v += rel[j] * Pa[j]
            eta.append(u + v)
        pred = []
        for p in P:
            row = []
            for a in range(n):
                Ea = E[a]
                u = p[0] * Ea[0]
                for j in range(1, n):
                    u += p[j] * Ea[j]
                row.append(u)
            pred.append(row)
        self.eta[s] = eta
        self.pred[s] = pred
        own = pred[0]
        sq = (eta[0] - own[0]) * (eta[0] - own[0])
        for j in range(1, n):
            g = eta[j] - own[j]
            sq += g * g
        self.gaps[s] = math.sqrt(sq)

    def power(self, m: int) -> np.ndarray:
        """:math:`E^m` (``np.linalg.matrix_power``), kept for the small ``m`` a late broadcast
        is rolled forward by (the same matrix every time: the same numbers)."""
        Em = self._powers.get(m)
        if Em is None:
            Em = np.linalg.matrix_power(self.E, m)
            if len(self._powers) < _POWERS_KEPT:
                Em.flags.writeable = False
                self._powers[m] = Em
        return Em

    def gap(self, slot: int) -> float:
        r"""Row ``slot``'s :math:`\|\eta_i - \hat\eta_i\|` now (as :meth:`settle` computes
        it), kept for its decision."""
        g = (self.eta[slot] - self.pred[slot, 0]).tolist()
        sq = g[0] * g[0]
        for j in range(1, self.n):
            sq += g[j] * g[j]
        v = math.sqrt(sq)
        self.gaps[slot] = v
        return v
