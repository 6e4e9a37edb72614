r"""The two block engines of :func:`etswarm.protocol.sim.simulator.simulate`.

While the firing pattern is known the dynamics are linear with known matrices, so a whole block
of ``B`` candidate steps is evaluated at once and the simulation jumps to the first step whose
firing set differs from the predicted one; the decisions up to and at that step are exact, so
each block advances at least one step (``docs/simulator.md``).

State layout (n, 2, N): ``X[:, 0]`` :math:`= \tilde\eta^T`, ``X[:, 1]`` :math:`= \bar\eta^T`.

* :func:`run_quiet` (any size): quiet blocks only (nobody fires in :math:`l+1..l+m`), with
  ``B`` adapting down to 1, a lean vectorised step with a sparse ``H``.
* :func:`run_pattern` (small networks): cached stacks per predicted cyclic firing pattern.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Sequence

import numpy as np

from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import NonFiniteStateError
from etswarm.protocol.triggers import Trigger

__all__ = ["Thresholds", "Recorder", "run_pattern", "run_quiet"]

_STACK_BYTES = 2 << 20     # memory of one cached block stack
_CACHE_BYTES = 64 << 20    # memory of all cached pattern stacks
_BIG, _TINY = 1e150, 1e-250  # stacks stop growing before overflow / denormals


class Thresholds:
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


class Recorder:
    """Collects events, as (step, follower) index arrays per block, and optionally error norms;
    ``forced`` marks the keepalive broadcasts apart."""

    def __init__(self, N: int, steps: int, record_errors: bool):
        self.N = N
        self.error = np.empty((steps + 1, N)) if record_errors else None
        self.steps: list[np.ndarray] = [np.zeros(N, dtype=np.int64)]
        self.who: list[np.ndarray] = [np.arange(N)]
        self.forced_steps: list[np.ndarray] = []
        self.forced_who: list[np.ndarray] = []

    def block(self, k: int, j: int, fire: np.ndarray, nrm: np.ndarray,
              forced: np.ndarray | None = None) -> None:
        """Steps ``k+1 .. k+j`` of a block: firing decisions ``fire[:j]``, norms ``nrm[:j]``,
        the keepalive-only ones ``forced[:j]``."""
        rows, who = np.nonzero(fire[:j])
        if who.size:
            self.steps.append(rows + (k + 1))
            self.who.append(who)
        if forced is not None:
            rows, who = np.nonzero(forced[:j])
            if who.size:
                self.forced_steps.append(rows + (k + 1))
                self.forced_who.append(who)
        if self.error is not None:
            self.error[k + 1:k + j + 1] = nrm[:j, 0]

    @staticmethod
    def _split(parts: list[np.ndarray], whos: list[np.ndarray], N: int
               ) -> tuple[np.ndarray, ...]:
        steps = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        who = np.concatenate(whos) if whos else np.zeros(0, dtype=np.int64)
        order = np.lexsort((steps, who))
        counts = np.bincount(who, minlength=N)
        return tuple(np.split(steps[order].astype(np.int64), np.cumsum(counts)[:-1]))

    def event_steps(self) -> tuple[np.ndarray, ...]:
        return self._split(self.steps, self.who, self.N)

    def forced(self) -> tuple[np.ndarray, ...]:
        """Each follower's keepalive broadcast steps (a subset of its event steps)."""
        return self._split(self.forced_steps, self.forced_who, self.N)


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
        raise NonFiniteStateError(k + 1 + int(np.argmin(ok)), h, NonFiniteStateError.ESTIMATE)


def _usable(Y: np.ndarray) -> int:
    """How many leading matrices of the stack ``Y`` stay within (_TINY, _BIG)."""
    peak = np.abs(Y).reshape(Y.shape[0], -1).max(axis=1)
    bad = ~((peak < _BIG) & (peak > _TINY))
    return int(np.argmax(bad)) if bad.any() else Y.shape[0]


def _initial(p: Problem) -> np.ndarray:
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
    raveled). :math:`p = 1, T = ` all is the time-triggered map :math:`F^j` of (11).
    Stacks grow by doubling, :math:`Y_{L+r} = Y_r\,\Pi_{T_L} Y_L` for :math:`p \mid L`, and stop
    before their entries overflow or turn denormal.
    """

    def __init__(self, p: Problem):
        N, n = p.N, p.n
        IE = np.kron(np.eye(N), p.E)
        K = np.kron(p.gains[:, None] * p.H, p.Phi)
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


def run_pattern(p: Problem, thr: Thresholds, rec: Recorder) -> np.ndarray:
    r"""Engine ``"pattern"``; returns the final state, layout (n, 2, N).

    The predicted pattern comes from :func:`_predict`. The quiet pattern uses the per-follower
    quiet block (fewer roundings than the stacked ``M``).
    """
    N, n, steps = p.N, p.n, p.steps
    stacks = _PatternStacks(p)
    quiet = _QuietStacks(p.E, p.Phi, 4096)
    G = p.H.T * -p.gains            # c = (e - b)^T G: c_i = -mu d_i (H(e - b))_i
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
def run_quiet(p: Problem, thr: Thresholds, rec: Recorder) -> np.ndarray:
    r"""Engine ``"quiet"``; returns the final state, layout (n, 2, N).

    Block length ``B`` adapts: it doubles while nobody fires and drops to the distance of the
    last event; ``B = 1`` is the lean vectorised step :math:`X \leftarrow EX + \Phi c`. With a
    keepalive of ``M`` steps (:attr:`Problem.keepalive`), follower ``i`` also fires at the
    first step ``k >= last_i + M`` (nobody fires inside a quiet block, so ``last`` is fixed
    over it).
    """
    N, n, steps = p.N, p.n, p.steps
    M = p.keepalive
    last = np.zeros(N, dtype=np.int64)          # last event step of each follower
    X = _initial(p)
    E, Phi, H, ng = p.E, p.Phi, p.H_sparse, -p.gains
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
        fire = nrm[:, 1] > thr.rows(k + 1, k + R.shape[0] + 1)
        forced = None
        if M:
            due = (np.arange(k + 1, k + R.shape[0] + 1)[:, None] - last[None, :]) >= M
            forced = due & ~fire
            fire |= due
        anyf = fire.any(axis=1)
        if anyf.any():
            j = int(np.argmax(anyf)) + 1
            B = j
        else:
            j, B = R.shape[0], 2 * R.shape[0]
        if not finite:
            _check_finite(nrm[:j], k, p.h)
        rec.block(k, j, fire, nrm, forced)
        fj = fire[j - 1]
        X = R[j - 1]
        X[:, 1, fj] = 0.0
        last[fj] = k + j
        k += j
    return X
