r"""Vectorised, exact whole-network simulation of the mixed time- and event-triggered observers.

The network of paper eqs. (compensatorcancel), (exosystem1), (setrigger) is simulated at the
sampling instants :math:`t_k = kh`, exactly for the zero-order hold (eq. (solution1)), with
:math:`E = e^{Sh}` and :math:`\Phi = \int_0^h e^{S\tau}d\tau` from :func:`protocol.discretize.zoh`.

State. Write :math:`\tilde\eta_i = \eta_i - v` (estimation error) and
:math:`\bar\eta_i = \eta_i - \hat\eta_i` (absolute auxiliary error). Every copy of follower
:math:`i`'s predictor agrees (all are reset by the same broadcast and propagated by :math:`E`),
so one :math:`\hat\eta_i` per follower suffices, and because :math:`H\mathbf 1 = a_0` (eq. (relaH))
the input :math:`u_i = \mu d_i[\sum_j a_{ij}(\hat\eta_j - \hat\eta_i) + a_{i0}(v - \hat\eta_i)]`
is :math:`u = -\mu (DH\otimes I_n)(\tilde\eta - \bar\eta)`. With
:math:`K = \mu DH\otimes\Phi`, one step from the post-event state at :math:`t_k` is

.. math::
    \tilde\eta(t_{k+1}) &= F\tilde\eta(t_k) + K\bar\eta(t_k), \qquad
        F = I_N\otimes E - \mu DH\otimes\Phi \quad\text{(eq. (solution1cancel))},\\
    \bar\eta(t_{k+1}^-) &= -K\tilde\eta(t_k) + (I_N\otimes E + K)\bar\eta(t_k),

and follower :math:`i` fires at :math:`t_{k+1}` iff :math:`\|\bar\eta_i(t_{k+1}^-)\| >
f_i(t_{k+1})` (eq. (setrigger), strict), which resets :math:`\bar\eta_i(t_{k+1}) = 0`. The leader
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
  time-triggered :math:`F^j` of (solutionsa1).

Engine ``"pattern"`` predicts that a cycle seen twice in the last firing sets (period 2..16)
goes on, else that the followers that fired at both of the last two steps keep firing; engine
``"quiet"`` (any size) uses quiet blocks only, with ``B`` adapting down to 1, a lean
vectorised step with a sparse ``H``.

Conventions (as :mod:`protocol.observer`): :math:`t_0` is every follower's 0-th event
(:math:`\hat\eta_i(0) = \eta_i(0)`); decisions are made at every :math:`t_k`, ``k = 0..steps``.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import sparse

from ..discretize import zoh
from ..errors import SpecError
from ..triggers import Trigger
from ..validate import as_matrix, as_vector

__all__ = ["SimulationResult", "NonFiniteStateError", "simulate"]

Method = Literal["auto", "pattern", "quiet"]
_PATTERN_MAX_DIM = 32      # "auto" uses the pattern engine while 2 N n <= this
_PATTERN_HARD_MAX = 512    # beyond this the dense 2Nn x 2Nn stacks make no sense
_STACK_BYTES = 2 << 20     # memory of one cached block stack
_CACHE_BYTES = 64 << 20    # memory of all cached pattern stacks
_BIG, _TINY = 1e150, 1e-250  # stacks stop growing before overflow / denormals
_E_OVERFLOW = "an estimation error eta_i - v overflowed"
_V_OVERFLOW = "the leader state v overflowed (S is unstable)"


class NonFiniteStateError(SpecError):
    """The simulated state overflowed (unstable ``S`` over a long horizon, or ``F(mu)`` not Schur).

    ``step`` is the first sampling step at which the leader or an estimation error is not finite.
    """

    def __init__(self, step: int, h: float, detail: str):
        self.step = step
        super().__init__(
            f"the simulated state is no longer finite at step {step} (t = {step * h:g}): "
            f"{detail}; shorten the horizon, or choose a feasible mu "
            "(Theorem (radio): F(mu) Schur)",
            field="steps")


@dataclass(frozen=True, eq=False)
class SimulationResult:
    r"""Outcome of a simulation over :math:`t_0..t_{\text{steps}}` (arrays are read-only).

    ``event_steps[i-1]`` are follower ``i``'s event steps :math:`t^i_l/h` (sorted, starting with
    0); ``error[k, i-1]`` is :math:`\|\eta_i(t_k) - v(t_k)\|` (``None`` if not recorded);
    ``eta``, ``v`` and ``eta_hat`` (own predictors, after the decisions at the last step) are the
    final states at :math:`t_{\text{steps}}`, ``eta`` and ``eta_hat`` of shape (N, n).
    """

    steps: int
    h: float
    followers: int
    event_steps: tuple[np.ndarray, ...]
    eta: np.ndarray
    v: np.ndarray
    error: np.ndarray | None
    eta_hat: np.ndarray

    def __post_init__(self) -> None:
        for a in (*self.event_steps, self.eta, self.v, self.eta_hat, self.error):
            if a is not None:
                a.setflags(write=False)

    @property
    def events_per_follower(self) -> np.ndarray:
        """Number of events of each follower after :math:`t_0`, shape (N,)."""
        return np.array([len(s) - 1 for s in self.event_steps], dtype=np.int64)

    @property
    def total_events(self) -> int:
        """All events after :math:`t_0`."""
        return int(self.events_per_follower.sum())

    def inter_event_steps(self, i: int) -> np.ndarray:
        r"""Follower ``i``'s inter-event steps :math:`s^i_l` (eq. (setrigger1)), ``i`` in 1..N."""
        if not 1 <= i <= self.followers:
            raise ValueError(f"follower ids are 1 .. {self.followers}, got {i}")
        return np.diff(self.event_steps[i - 1])

    @property
    def final_error(self) -> float:
        r""":math:`\max_i \|\eta_i(t_{\text{steps}}) - v(t_{\text{steps}})\|`."""
        if self.error is not None:
            return float(self.error[-1].max())
        return float(np.linalg.norm(self.eta - self.v, axis=1).max())


# -- inputs ------------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Problem:
    E: np.ndarray
    Phi: np.ndarray
    A: sparse.csr_array
    a0: np.ndarray
    H: sparse.csr_array
    gains: np.ndarray          # mu d_i
    triggers: tuple[Trigger, ...]
    v0: np.ndarray
    eta0: np.ndarray           # (N, n)
    steps: int
    h: float

    @property
    def N(self) -> int:
        return int(self.a0.shape[0])

    @property
    def n(self) -> int:
        return int(self.E.shape[0])


def _prepare(S: object, topology: object, *, h: float, mu: float, d: object,
             triggers: Trigger | Sequence[Trigger], v0: object, eta0: object,
             steps: int) -> _Problem:
    """Validate the arguments shared by :func:`simulate` and ``simulate_agents``."""
    E, Phi = zoh(S, h)
    n = E.shape[0]
    a0 = as_vector(getattr(topology, "a0", None), name="topology.a0")
    N = a0.shape[0]
    A_in = getattr(topology, "A", None)
    A = sparse.csr_array(A_in if sparse.issparse(A_in)
                         else as_matrix(A_in, name="topology.A", rows=N, cols=N), dtype=float)
    if A.shape != (N, N):
        raise SpecError(f"has shape {A.shape} but should be ({N}, {N})", field="topology.A")
    if not (isinstance(mu, (int, float, np.number)) and np.isfinite(mu) and mu > 0):
        raise SpecError(f"must be a finite number > 0, got {mu!r}", field="mu")
    dv = np.ones(N) if d is None else as_vector(d, name="d", length=N)
    if np.any(dv <= 0):
        raise SpecError(f"gains d_i must be > 0, got {dv.tolist()}", field="d")
    if isinstance(triggers, Trigger):
        trs = (triggers,) * N
    else:
        trs = tuple(triggers)
        if len(trs) != N or not all(isinstance(t, Trigger) for t in trs):
            raise SpecError(f"expected one Trigger or {N} Triggers (one per follower)",
                            field="triggers")
    v = as_vector(v0, name="v0", length=n)
    try:
        X = np.array(np.broadcast_to(np.asarray(eta0, dtype=float), (N, n)))
    except (TypeError, ValueError):
        raise SpecError(f"must broadcast to shape ({N}, {n}), got shape "
                        f"{np.shape(np.asarray(eta0, dtype=object))}", field="eta0") from None
    if not np.all(np.isfinite(X)):
        raise SpecError("contains NaN or infinite entries; every entry must be finite",
                        field="eta0")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise SpecError(f"must be an integer >= 0, got {steps!r}", field="steps")
    H = sparse.csr_array(sparse.diags_array(A.sum(axis=1) + a0) - A)
    return _Problem(E, Phi, A, a0, H, float(mu) * dv, trs, v, X, int(steps), float(h))


class _Thresholds:
    """:math:`f_i(t_k)` for blocks of steps, from :meth:`Trigger.threshold` (one call per distinct
    trigger and chunk of steps, so the values are those the per-agent rule compares with)."""

    def __init__(self, triggers: Sequence[Trigger], h: float, steps: int):
        uniq: dict[Trigger, int] = {}
        gid = np.array([uniq.setdefault(tr, len(uniq)) for tr in triggers])
        self.trs = list(uniq)
        self.gid = None if len(uniq) == 1 else gid      # None: one trigger, broadcast (B, 1)
        G = len(uniq)
        self.h, self.last = h, steps
        self.chunk = steps + 1 if G * (steps + 1) <= 1 << 22 else max(64, (1 << 22) // G)
        self.k0, self.table = 0, np.empty((0, G))

    def rows(self, k0: int, k1: int) -> np.ndarray:
        """Rows ``k0 <= k < k1`` (``k1 <= steps + 1``), shape (k1 - k0, N) or (k1 - k0, 1)."""
        if not (self.k0 <= k0 and k1 <= self.k0 + self.table.shape[0]):
            stop = min(self.last + 1, k0 + max(k1 - k0, self.chunk))
            t = np.arange(k0, stop) * self.h
            self.k0 = k0
            self.table = np.stack([np.broadcast_to(tr.threshold(t), t.shape)
                                   for tr in self.trs], axis=1)
        out = self.table[k0 - self.k0:k1 - self.k0]
        return out if self.gid is None else out[:, self.gid]


class _Recorder:
    """Collects events, as (step, follower) index arrays per block, and optionally error norms."""

    def __init__(self, N: int, steps: int, record_errors: bool):
        self.N = N
        self.error = np.empty((steps + 1, N)) if record_errors else None
        self.steps: list[np.ndarray] = [np.zeros(N, dtype=np.int64)]
        self.who: list[np.ndarray] = [np.arange(N)]

    def block(self, k: int, j: int, fire: np.ndarray, nrm: np.ndarray) -> None:
        """Steps ``k+1 .. k+j`` of a block: firing decisions ``fire[:j]``, norms ``nrm[:j]``."""
        rows, who = np.nonzero(fire[:j])
        if who.size:
            self.steps.append(rows + (k + 1))
            self.who.append(who)
        if self.error is not None:
            self.error[k + 1:k + j + 1] = nrm[:j, 0]

    def event_steps(self) -> tuple[np.ndarray, ...]:
        steps, who = np.concatenate(self.steps), np.concatenate(self.who)
        order = np.lexsort((steps, who))
        counts = np.bincount(who, minlength=self.N)
        return tuple(np.split(steps[order].astype(np.int64), np.cumsum(counts)[:-1]))


def _norms(R: np.ndarray) -> tuple[np.ndarray, bool]:
    """Euclidean norms over axis 1 (the coordinates) of states laid out as (B, n, 2, N), and
    whether all are finite. Chained ``hypot`` cannot overflow for a finite state."""
    if R.shape[1] == 1:
        out = np.abs(R[:, 0])
    else:
        out = np.hypot(R[:, 0], R[:, 1])
        for q in range(2, R.shape[1]):
            np.hypot(out, R[:, q], out=out)
    return out, bool(np.isfinite(out.sum()))


def _check_finite(norms: np.ndarray, k: int, h: float) -> None:
    """Raise :class:`NonFiniteStateError` at the first step ``k + 1 + row`` with a bad norm."""
    ok = np.isfinite(norms).reshape(norms.shape[0], -1).all(axis=1)
    if not ok.all():
        raise NonFiniteStateError(k + 1 + int(np.argmin(ok)), h, _E_OVERFLOW)


def _usable(Y: np.ndarray) -> int:
    """How many leading matrices of the stack ``Y`` stay within (_TINY, _BIG)."""
    peak = np.abs(Y).reshape(Y.shape[0], -1).max(axis=1)
    bad = ~((peak < _BIG) & (peak > _TINY))
    return int(np.argmax(bad)) if bad.any() else Y.shape[0]


def _initial(p: _Problem) -> np.ndarray:
    r"""State layout (n, 2, N): ``X[:, 0]`` :math:`= \tilde\eta^T`, ``X[:, 1]`` :math:`= \bar\eta^T`
    (:math:`\bar\eta(t_0) = 0`: everybody fires at :math:`t_0`)."""
    X = np.zeros((p.n, 2, p.N))
    X[:, 0] = (p.eta0 - p.v0).T
    return X


# -- the quiet block (nobody fires) --------------------------------------------------------------
class _QuietStacks:
    r""":math:`P_m = E^m` and :math:`Q_m = \sum_{j<m}E^{m-1-j}\Phi E^j`, ``m = 1..L``, by doubling:
    :math:`P_{L+r} = P_r P_L`, :math:`Q_{L+r} = P_r Q_L + Q_r P_L`."""

    def __init__(self, E: np.ndarray, Phi: np.ndarray, cap: int):
        self.P, self.Q = E[None].copy(), Phi[None].copy()
        self.cap, self.full = cap, False

    def grow(self, need: int) -> int:
        while self.P.shape[0] < min(need, self.cap) and not self.full:
            PL, QL = self.P[-1], self.Q[-1]
            with np.errstate(all="ignore"):
                P2 = np.matmul(self.P, PL)
                Q2 = np.matmul(self.P, QL) + np.matmul(self.Q, PL)
            use = min(_usable(P2), _usable(Q2))
            self.P = np.concatenate([self.P, P2[:use]])[:self.cap]
            self.Q = np.concatenate([self.Q, Q2[:use]])[:self.cap]
            self.full = use < P2.shape[0] or self.P.shape[0] >= self.cap
        return self.P.shape[0]


def _quiet_block(P: np.ndarray, Q: np.ndarray, X: np.ndarray, c: np.ndarray) -> np.ndarray:
    r"""Pre-event states at :math:`t_{l+1..l+B}` if nobody fires: :math:`E^m x_i + Q_m c_i`.

    ``X`` (n, 2, N) holds :math:`(\tilde\eta, \bar\eta)` at :math:`t_l` (post-event), ``c``
    (n, N) the held inputs' coefficients :math:`c_i = -\mu d_i (H(\tilde\eta-\bar\eta))_i`;
    returns (B, n, 2, N) from two BLAS products.
    """
    B, n = P.shape[0], P.shape[1]
    N = c.shape[1]
    R = (P.reshape(B * n, n) @ X.reshape(n, 2 * N)).reshape(B, n, 2, N)
    R += (Q.reshape(B * n, n) @ c).reshape(B, n, 1, N)
    return R


# -- engine "pattern": cached stacks per predicted firing pattern ------------------------------
class _Stack:
    """``Y[j-1]`` maps the post-event state at :math:`t_l` to the pre-event state at
    :math:`t_{l+j}`, if ``pred[0..j-2]`` fired at :math:`t_{l+1}..t_{l+j-1}`; ``full``: cannot
    grow; ``B``: next block length."""

    __slots__ = ("Y", "pred", "full", "B")

    def __init__(self, Y: np.ndarray, pred: np.ndarray):
        self.Y, self.pred, self.full, self.B = Y, pred, False, 16


class _PatternStacks:
    r"""Stacks :math:`Y_j` for a predicted cyclic firing pattern :math:`T_1, \dots, T_p`.

    With :math:`\Pi_T` zeroing :math:`\bar\eta_i, i \in T` (the event resets),
    :math:`Y_1 = M` and :math:`Y_{j+1} = M\,\Pi_{T_j} Y_j` (:math:`T_j` periodic); then
    :math:`Y_j z(t_l)` is the pre-event state at :math:`t_{l+j}` (``z`` = the (n, 2, N) state,
    raveled). :math:`p = 1, T = ` all is the time-triggered map :math:`F^j` of (solutionsa1).
    Stacks grow by doubling, :math:`Y_{L+r} = Y_r\,\Pi_{T_L} Y_L` for :math:`p \mid L`, and stop
    before their entries overflow or turn denormal.
    """

    def __init__(self, p: _Problem):
        N, n = p.N, p.n
        IE = np.kron(np.eye(N), p.E)
        K = np.kron(p.gains[:, None] * p.H.toarray(), p.Phi)
        M = np.block([[IE - K, K], [-K, IE + K]])            # order (s, i, p)
        q = np.arange(2 * N * n).reshape(2, N, n).transpose(2, 0, 1).ravel()   # -> (p, s, i)
        self.M = M[np.ix_(q, q)]
        self.m, self.N, self.n = 2 * N * n, N, n
        self.cap = max(1, _STACK_BYTES // (8 * self.m * self.m))
        self.cache: OrderedDict[bytes, _Stack] = OrderedDict()

    def _reset(self, Y: np.ndarray, fired: np.ndarray) -> np.ndarray:
        """:math:`\\Pi_T Y` for the ``fired`` set ``T``."""
        W = Y.copy()
        W.reshape(self.n, 2, self.N, self.m)[:, 1, fired] = 0.0
        return W

    def entry(self, cycle: np.ndarray) -> _Stack:
        """The stack of the pattern ``cycle`` (p, N) (cached, least recently used evicted)."""
        key = cycle.tobytes()
        st = self.cache.get(key)
        if st is None:
            Y = [self.M]
            for T in cycle[:-1]:
                Y.append(self.M @ self._reset(Y[-1], T))
            st = self.cache[key] = _Stack(np.array(Y), cycle.copy())
            while len(self.cache) > 1 and \
                    sum(s.Y.nbytes for s in self.cache.values()) > _CACHE_BYTES:
                self.cache.popitem(last=False)
        self.cache.move_to_end(key)
        return st

    def grow(self, st: _Stack, need: int) -> np.ndarray:
        while st.Y.shape[0] < min(need, self.cap) and not st.full:
            W = self._reset(st.Y[-1], st.pred[-1])                 # post-event map of L steps
            with np.errstate(all="ignore"):
                Z = np.matmul(st.Y, W)
            use = _usable(Z)
            st.Y = np.concatenate([st.Y, Z[:use]])[:self.cap]
            st.pred = np.concatenate([st.pred, st.pred[:use]])[:self.cap]
            st.full = use < Z.shape[0] or st.Y.shape[0] >= self.cap
        return st.Y


_MAX_PERIOD = 16             # longest cyclic firing pattern _predict looks for


def _predict(hist: list[np.ndarray], keys: list[bytes]) -> np.ndarray:
    """The firing pattern to try next, (p, N), from the last firing sets (newest last).

    If the last ``2p`` sets repeat with a period ``2 <= p <= _MAX_PERIOD`` (smallest first),
    the cycle is predicted to continue; otherwise the followers that fired at each of the last
    two steps keep firing (p = 1; ``∅`` is the quiet block). ``keys`` are the sets' bytes.
    """
    if keys[-1] != keys[-2]:
        for p in range(2, min(_MAX_PERIOD, len(keys) // 2) + 1):
            if keys[-p:] == keys[-2 * p:-p]:
                return np.stack(hist[-p:])
    return (hist[-1] & hist[-2])[None]


def _run_pattern(p: _Problem, thr: _Thresholds, rec: _Recorder) -> np.ndarray:
    r"""Engine ``"pattern"``; returns the final state, layout (n, 2, N).

    The predicted pattern comes from :func:`_predict`. The quiet pattern uses the per-follower
    quiet block (fewer roundings than the stacked ``M``).
    """
    N, n, steps = p.N, p.n, p.steps
    stacks = _PatternStacks(p)
    quiet = _QuietStacks(p.E, p.Phi, 4096)
    G = p.H.toarray().T * -p.gains            # c = (e - b)^T G: c_i = -mu d_i (H(e - b))_i
    X = _initial(p)
    hist = [np.zeros(N, dtype=bool), np.ones(N, dtype=bool)]   # t_0: everybody fired
    keys = [h.tobytes() for h in hist]
    quiet_B, k = 16, 0
    while k < steps:
        cycle = _predict(hist, keys)
        busy = cycle.shape[0] > 1 or bool(cycle.any())
        if busy:
            st = stacks.entry(cycle)
            Y = stacks.grow(st, min(st.B, steps - k))
            B = min(st.B, Y.shape[0], steps - k)
            R = (Y[:B].reshape(B * stacks.m, stacks.m) @ X.ravel()).reshape(B, n, 2, N)
        else:
            B = min(quiet_B, steps - k)
            if quiet.P.shape[0] < B:
                B = min(B, quiet.grow(B))
            c = (X[:, 0] - X[:, 1]) @ G
            R = _quiet_block(quiet.P[:B], quiet.Q[:B], X, c)
        nrm, finite = _norms(R)                            # (B, 2, N): errors, gaps
        fire = nrm[:, 1] > thr.rows(k + 1, k + B + 1)
        off = np.flatnonzero(fire != st.pred[:B] if busy else fire)   # deviations, row-major
        if off.size:
            j = int(off[0]) // N + 1
            B_next = max(16, 2 * j)
        else:
            j, B_next = B, 2 * B
        if busy:
            st.B = B_next
        else:
            quiet_B = B_next
        if not finite:
            _check_finite(nrm[:j], k, p.h)
        rec.block(k, j, fire, nrm)
        X = R[j - 1].copy()
        X[:, 1, fire[j - 1]] = 0.0
        new = list(fire[max(0, j - 2 * _MAX_PERIOD):j])
        hist = (hist + new)[-2 * _MAX_PERIOD:]
        keys = (keys + [f.tobytes() for f in new])[-2 * _MAX_PERIOD:]
        k += j
    return X


# -- engine "quiet": quiet blocks, per step when busy --------------------------------------------
def _run_quiet(p: _Problem, thr: _Thresholds, rec: _Recorder) -> np.ndarray:
    r"""Engine ``"quiet"``; returns the final state, layout (n, 2, N).

    Block length ``B`` adapts: it doubles while nobody fires and drops to the distance of the
    last event; ``B = 1`` is the lean vectorised step :math:`X \leftarrow EX + \Phi c`.
    """
    N, n, steps = p.N, p.n, p.steps
    X = _initial(p)
    E, Phi, H, ng = p.E, p.Phi, p.H, -p.gains
    stacks = _QuietStacks(E, Phi, int(np.clip(_STACK_BYTES // (16 * N * n), 2, 4096)))
    B, k = 1, 0
    while k < steps:
        W = X[:, 0] - X[:, 1]
        c = np.stack([H @ W[q] for q in range(n)]) * ng      # (n, N)
        if B == 1:
            R = (E @ X.reshape(n, 2 * N)).reshape(1, n, 2, N)
            R += (Phi @ c).reshape(1, n, 1, N)
        else:
            B = min(B, steps - k, stacks.grow(B))
            R = _quiet_block(stacks.P[:B], stacks.Q[:B], X, c)
        nrm, finite = _norms(R)                             # (B, 2, N): errors, gaps
        fire = nrm[:, 1] > thr.rows(k + 1, k + B + 1)
        anyf = fire.any(axis=1)
        if anyf.any():
            j = int(np.argmax(anyf)) + 1
            B = j
        else:
            j, B = B, 2 * B
        if not finite:
            _check_finite(nrm[:j], k, p.h)
        rec.block(k, j, fire, nrm)
        fj = fire[j - 1]
        X = R[j - 1]
        X[:, 1, fj] = 0.0
        k += j
    return X


# -- public entry ---------------------------------------------------------------------------------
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


def simulate(S: object, topology: object, *, h: float, mu: float, d: object = None,
             triggers: Trigger | Sequence[Trigger], v0: object, eta0: object, steps: int,
             record_errors: bool = True, method: Method = "auto") -> SimulationResult:
    r"""Simulate the whole network at :math:`t_0..t_{\text{steps}}`, exactly for the ZOH.

    Implements eqs. (compensatorcancel) with :math:`D = \mathrm{diag}(d)` (``d = None``: the
    plain (compensator)), (exosystem1) and the event rule (setrigger); identical, up to rounding,
    to stepping the per-agent :class:`~protocol.observer.FollowerObserver` state machines
    (``protocol.reference.simulate_agents``), including the event sequence.

    ``topology`` has ``A`` (N×N, dense or ``scipy.sparse``) and ``a0`` (N,), e.g. a
    :class:`~protocol.graph.Topology`; ``triggers`` is one :class:`~protocol.triggers.Trigger` or
    one per follower; ``eta0`` broadcasts to (N, n). ``method`` picks the block engine
    (module docstring); both are exact, ``"auto"`` takes ``"pattern"`` when
    :math:`2Nn \le 32`.

    Raises :class:`SpecError` for invalid arguments and :class:`NonFiniteStateError` (naming
    the step) if the state overflows.
    """
    p = _prepare(S, topology, h=h, mu=mu, d=d, triggers=triggers, v0=v0, eta0=eta0, steps=steps)
    if method not in ("auto", "pattern", "quiet"):
        raise SpecError(f"unknown method {method!r}; expected 'auto', 'pattern' or 'quiet'",
                        field="method")
    if method == "auto":
        method = "pattern" if 2 * p.N * p.n <= _PATTERN_MAX_DIM else "quiet"
    elif method == "pattern" and 2 * p.N * p.n > _PATTERN_HARD_MAX:
        raise SpecError(f"the pattern engine works with dense 2Nn x 2Nn matrices and 2Nn = "
                        f"{2 * p.N * p.n} > {_PATTERN_HARD_MAX}; use method='quiet' or 'auto'",
                        field="method")
    v, v_bad = _leader(p.E, p.v0, p.steps)
    rec = _Recorder(p.N, p.steps, record_errors)
    if rec.error is not None:
        rec.error[0] = np.linalg.norm(p.eta0 - p.v0, axis=1)
    thr = _Thresholds(p.triggers, p.h, p.steps)
    run = _run_pattern if method == "pattern" else _run_quiet
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            X = run(p, thr, rec)
    except NonFiniteStateError as exc:
        if v_bad is None or exc.step <= v_bad:
            raise
    if v_bad is not None:
        raise NonFiniteStateError(v_bad, p.h, _V_OVERFLOW)
    eta = X[:, 0].T + v
    return SimulationResult(steps=p.steps, h=p.h, followers=p.N, event_steps=rec.event_steps(),
                            eta=eta, v=v, error=rec.error, eta_hat=eta - X[:, 1].T)
