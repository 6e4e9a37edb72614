r"""Diagonal gains :math:`d_i` that make the spectrum of :math:`DH` real (Corollary 3).

Section III-F ("An approach to cancel the effect of imaginary parts") modifies the compensator to

.. math:: \dot\eta_i = S\eta_i + \mu d_i \sum_{j\in\mathcal N_i}(\hat\eta_j - \hat\eta_i),

so that the error dynamics are :math:`F(\mu) = I_N\otimes e^{Sh} - \mu DH\otimes\int_0^h e^{S\tau}
d\tau` with :math:`D = \mathrm{diag}(d_1,\dots,d_N)`. If every eigenvalue of :math:`DH` is real,
positive and simple, Theorem 1 holds with :math:`\lambda_i(H)` replaced by :math:`\lambda_i(DH)`
and every graph phase :math:`\theta_i(DH) = 0` (Corollary 3). This module constructs such a
:math:`D` (Fisher & Fuller, 1958) and checks it independently.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from etswarm.protocol.errors import AssumptionError
from etswarm.protocol.theory.spectral_measures import (
    REAL_TOL,
    Objective,
    kappas,
    relative_gap,
    score,
    spectral_robustness,
    spectral_separation,
)
from etswarm.protocol.theory.spectral_measures import (
    has_real_simple_spectrum as has_real_simple_spectrum,
)
from etswarm.protocol.validate import as_matrix

__all__ = [
    "IDENTITY_GAP",
    "REAL_TOL",
    "VERIFY_GAP",
    "Objective",
    "ScalingError",
    "ScalingResult",
    "ScalingStep",
    "fisher_fuller_scaling",
    "has_real_simple_spectrum",
    "leading_pivots",
    "spectral_robustness",
    "spectral_separation",
]


#: The final check demands ``min_relative_gap > VERIFY_GAP``.
VERIFY_GAP = 1e-9
#: ``D = I`` is returned at once when ``H`` is admissible with at least this relative gap
#: (used when ``min_gap`` is not given).
IDENTITY_GAP = 1e-3

# Candidate grid for d_k: 10^1 .. 10^-6, four per decade, times each reference scale.
_GRID = 10.0 ** np.linspace(1.0, -6.0, 29)
# Pattern-search refinement of d_k after the grid: step factors 10^(1/8), 10^(1/16), ...
_REFINE = 10.0 ** (0.25 / 2.0 ** np.arange(1, 7))
# Final polish: coordinate pattern search on every d_i of the full matrix.
_POLISH = 10.0 ** (0.25 / 2.0 ** np.arange(0, 5))
_POLISH_SWEEPS = 3
# Fallback when nothing on the grid is admissible: keep dividing by 10^(1/4) down to this.
_FLOOR = 1e-15
# A pivot det(H_k)/det(H_{k-1}) at or below this times ||H_k||_inf counts as zero.
_PIVOT_TOL = 1e-12
# Relative improvement a candidate needs to displace the incumbent (deterministic ties).
_BETTER = 1.0 + 1e-12


class ScalingError(ArithmeticError):
    """The construction or its independent check failed (not expected under Assumption 1)."""


@dataclass(frozen=True)
class ScalingStep:
    """One induction step: the leading ``k x k`` block after ``d_k`` was chosen.

    ``d`` holds ``d_1..d_k`` scaled so that their maximum is 1; ``pivot`` is
    :math:`\\det H_k/\\det H_{k-1}`; ``candidates`` values of ``d_k`` were tried and
    ``admissible`` of them gave a real, positive, simple spectrum; ``score`` is the objective
    for :math:`D_k H_k`, whose eigenvalues (sorted) are ``eigenvalues``.
    """

    k: int
    d: tuple[float, ...]
    pivot: float
    candidates: int
    admissible: int
    score: float
    eigenvalues: tuple[float, ...]


@dataclass(frozen=True)
class ScalingResult:
    """A positive diagonal ``d`` (``max d = 1``) and the verified spectrum of ``diag(d) @ H``.

    ``eigenvalues``: real parts, ascending. ``max_imag``: largest ``|Im|`` before the real part
    was taken. ``min_relative_gap``: ``min(diff(eigenvalues)) / max(eigenvalues)`` (1.0 for one
    follower). ``separation`` and ``robustness``: :func:`spectral_separation` and
    :func:`spectral_robustness` of ``diag(d) @ H``. ``condition``: largest eigenvalue condition
    number :math:`\\|x\\|\\|y\\|/|y^H x|`. ``method``: ``"identity"`` if ``H`` was accepted as
    it is, else ``"fisher-fuller"``. ``objective``: what the search maximised. ``steps``: the
    induction trace (empty for ``"identity"``); ``polished_from``: the objective at the end of
    the induction, before the final polish (equal to the final value for ``"identity"``).
    """

    d: np.ndarray
    eigenvalues: np.ndarray
    min_relative_gap: float
    separation: float
    robustness: float
    max_imag: float
    condition: float
    method: str
    objective: str
    steps: tuple[ScalingStep, ...]
    polished_from: float

    @property
    def D(self) -> np.ndarray:
        """``diag(d)``."""
        return np.diag(self.d)


# --------------------------------------------------------------------------------------------
# Hypothesis of the theorem


def leading_pivots(H: object, *, field: str = "H") -> np.ndarray:
    r"""Pivots :math:`p_k = \det H_k / \det H_{k-1}` of the leading blocks (:math:`\det H_0=1`).

    Raises :class:`~etswarm.protocol.errors.AssumptionError` naming the first leading principal
    minor that is :math:`\le 0` or numerically zero (:math:`p_k \le 10^{-12}\|H_k\|_\infty`). For a
    leader-following matrix under Assumption 1, :math:`H` is a nonsingular M-matrix and every
    principal minor is positive, so this never fires.
    """
    H = as_matrix(H, name=field, square=True)
    N = H.shape[0]
    pivots = np.empty(N)
    prev_log = 0.0
    for k in range(1, N + 1):
        Hk = H[:k, :k]
        sign, logdet = np.linalg.slogdet(Hk)
        det = float(sign * np.exp(logdet)) if sign != 0 else 0.0
        p = float(sign * np.exp(logdet - prev_log)) if sign != 0 else 0.0
        if sign <= 0 or p <= _PIVOT_TOL * float(np.max(np.sum(np.abs(Hk), axis=1))):
            what = "numerically zero" if sign > 0 else "not > 0"
            raise AssumptionError(
                f"leading principal minor of order {k} (rows/columns 1..{k}) is {det:.6g}, "
                f"{what}: H is not a nonsingular M-matrix, so Assumption 1 (a spanning tree "
                "rooted at the leader) fails; Fisher-Fuller scaling needs every leading "
                "principal minor > 0", field=field)
        pivots[k - 1] = p
        prev_log = logdet
    return pivots


# --------------------------------------------------------------------------------------------
# The construction


def _choose_dk(Hk: np.ndarray, d_prev: np.ndarray, lam_prev: np.ndarray, pivot: float,
               objective: Objective) -> tuple[float, float, np.ndarray, int, int]:
    """Best ``d_k`` for the block ``Hk`` given ``d_prev`` (``max d_prev = 1``).

    Returns ``(d_k, score, eigenvalues, tried, admissible)``. Candidates are ``_GRID`` times
    two reference scales, 1 (the largest previous gain) and ``lambda_max(D_{k-1}H_{k-1}) /
    pivot`` (for small ``d_k`` the new eigenvalue is about ``d_k * pivot``), in decreasing
    order; the admissible one of largest score wins, ties to the larger ``d_k``. A pattern
    search in ``log d_k`` refines it.
    """
    def score_at(t: float) -> tuple[float, np.ndarray] | None:
        return score(np.concatenate((d_prev, [t]))[:, None] * Hk, objective)

    refs = (1.0, float(lam_prev[-1]) / pivot)
    cands = sorted({float(r * g) for r in refs for g in _GRID}, reverse=True)
    tried = admissible = 0
    best: tuple[float, float, np.ndarray] | None = None
    for t in cands:
        tried += 1
        got = score_at(t)
        if got is not None:
            admissible += 1
            if best is None or got[0] > best[1] * _BETTER:
                best = (t, got[0], got[1])
    t = cands[-1]
    while best is None:
        # Fisher-Fuller: a small enough d_k always works; walk down past the grid.
        t /= 10.0 ** 0.25
        if t < _FLOOR * min(refs):
            k = Hk.shape[0]
            raise ScalingError(
                f"no d_{k} >= {t:.3g} keeps the spectrum of the leading {k}x{k} block of "
                "diag(d) @ H real, positive and simple (numerical breakdown; not expected "
                "under Assumption 1)")
        tried += 1
        got = score_at(t)
        if got is not None:
            admissible += 1
            best = (t, got[0], got[1])
    for step in _REFINE:
        for t in (best[0] * step, best[0] / step):
            tried += 1
            got = score_at(t)
            if got is not None:
                admissible += 1
                if got[0] > best[1] * _BETTER:
                    best = (t, got[0], got[1])
    return best[0], best[1], best[2], tried, admissible


def _polish(H: np.ndarray, d: np.ndarray, value: float,
            objective: Objective) -> tuple[np.ndarray, float]:
    """Coordinate pattern search on each ``log d_i`` over the full ``H``, admissible moves only.

    A sweep visits ``i = 1..N`` and, for step factors ``10^(1/4), 10^(1/8), ..., 10^(1/64)``,
    accepts ``d_i * f`` or ``d_i / f`` whenever the objective strictly improves. At most
    ``_POLISH_SWEEPS`` sweeps, fewer if a sweep gains nothing.
    """
    for _ in range(_POLISH_SWEEPS):
        before = value
        for i in range(d.size):
            for step in _POLISH:
                for factor in (step, 1.0 / step):
                    trial = d.copy()
                    trial[i] *= factor
                    got = score(trial[:, None] * H, objective)
                    if got is not None and got[0] > value * _BETTER:
                        d, value = trial / float(trial.max()), got[0]
        if value <= before * (1.0 + 1e-9):
            break
    return d, value


def _result(H: np.ndarray, d: np.ndarray, required: float, method: str, objective: Objective,
            steps: tuple[ScalingStep, ...], polished_from: float | None) -> ScalingResult:
    """Independent check of ``diag(d) @ H`` and the result; :class:`ScalingError` if it fails.

    Real: ``|Im| <= REAL_TOL * max|lambda|``; positive; ``min_relative_gap >= required``.
    """
    d = d / float(d.max())
    if not (np.all(np.isfinite(d)) and np.all(d > 0.0)):
        raise ScalingError(f"construction produced a non-positive gain vector d = {d}")
    M = d[:, None] * H
    w = np.linalg.eigvals(M)
    scale = float(np.max(np.abs(w)))
    imag = float(np.max(np.abs(w.imag)))
    if imag > REAL_TOL * scale:
        raise ScalingError(f"eigenvalues of diag(d) @ H are not real: max |Im| = {imag:.3g} > "
                           f"{REAL_TOL:g} * {scale:.3g}")
    lam = np.sort(w.real)
    if lam[0] <= 0.0:
        raise ScalingError(f"eigenvalue {lam[0]:.6g} of diag(d) @ H is not positive")
    gap = relative_gap(lam)
    if not gap >= required:
        raise ScalingError(f"eigenvalues of diag(d) @ H have relative gap {gap:.3g} < the "
                           f"required {required:.3g}; the best D found is d = {d}")
    _, vl, vr = scipy.linalg.eig(M, left=True, right=True)
    kap = kappas(vl, vr)
    robust = spectral_robustness(M)
    sep = spectral_separation(lam)
    final = robust if objective == "robustness" else sep
    d.setflags(write=False)
    lam.setflags(write=False)
    return ScalingResult(d=d, eigenvalues=lam, min_relative_gap=gap, separation=sep,
                         robustness=robust, max_imag=imag, condition=float(np.max(kap)),
                         method=method, objective=objective, steps=steps,
                         polished_from=final if polished_from is None else polished_from)


def _induction(H: np.ndarray, pivots: np.ndarray, objective: Objective
               ) -> tuple[np.ndarray, float, list[ScalingStep]]:
    r"""The greedy construction of :func:`fisher_fuller_scaling`: ``(d, objective, steps)``.

    Induction on the leading blocks :math:`H_k`. Take :math:`d_1 = 1`. Given :math:`D_{k-1}`
    with :math:`D_{k-1}H_{k-1}` of real, positive, simple spectrum,

    .. math:: \mathrm{diag}(D_{k-1}, t)\,H_k \xrightarrow{t\to 0}
              \begin{bmatrix} D_{k-1}H_{k-1} & * \\ 0 & 0 \end{bmatrix},

    whose eigenvalues are the old ones and 0, all simple. For small :math:`t > 0` the old ones
    move by :math:`O(t)` and stay real (a simple real eigenvalue of a real matrix cannot leave
    the real axis under a small real perturbation), and 0 moves to :math:`t\,p_k + O(t^2)` with
    :math:`p_k = \det H_k/\det H_{k-1} > 0`. Rather than shrinking :math:`t` until this works,
    :math:`d_k` is chosen by a deterministic search: the grid :math:`10^{1}, 10^{0.75}, \dots,
    10^{-6}` times the two scales :math:`\max d_{<k} = 1` and
    :math:`\lambda_{\max}(D_{k-1}H_{k-1})/p_k`, then a pattern search in :math:`\log t`. Among
    the values giving a real (``|Im| <= REAL_TOL * max|lambda|``) and positive spectrum, the one
    maximising the objective wins:

    * ``"separation"`` (default): :func:`spectral_separation`, the smallest gap of
      :math:`0 < \lambda_1 < \dots < \lambda_k` with zero included, over :math:`\lambda_k`.
      This spreads the spectrum over :math:`(0, \lambda_{\max}]` instead of making
      :math:`d_k` exponentially small (for a chain it finds about :math:`\{1,\dots,N\}/N`).
    * ``"robustness"``: :func:`spectral_robustness`, the gaps weighted by the eigenvalue
      condition numbers. It trades some separation for far better conditioned eigenvectors
      (a chain of 30: condition ~1e2 instead of ~1e12).

    :math:`d` is rescaled to :math:`\max d = 1` after every step. Greedy steps are not jointly
    optimal, so a final polish (coordinate pattern search on each :math:`\log d_i` over the
    full :math:`DH`, admissible moves only) raises the objective further.
    """
    N = H.shape[0]
    d = np.ones(1)
    lam = np.array([H[0, 0]])
    value = 1.0     # both objectives are 1 for a positive 1x1 block
    steps = [ScalingStep(1, (1.0,), float(pivots[0]), 1, 1, value, (float(lam[0]),))]
    for k in range(2, N + 1):
        t, value, lam, tried, admissible = _choose_dk(H[:k, :k], d, lam, float(pivots[k - 1]),
                                                      objective)
        d = np.concatenate((d, [t]))
        top = float(d.max())
        d, lam = d / top, lam / top
        steps.append(ScalingStep(k, tuple(map(float, d)), float(pivots[k - 1]), tried,
                                 admissible, value, tuple(map(float, lam))))
    return d, value, steps


def fisher_fuller_scaling(H: object, *, min_gap: float | None = None,
                          objective: Objective = "separation") -> ScalingResult:
    r"""Positive diagonal :math:`D` with :math:`DH` of real, positive, simple spectrum.

    Implements the gains :math:`d_i` of Corollary 3 (eq. (25)).

    **Theorem** (Fisher & Fuller, 1958). If every leading principal minor of a real matrix
    :math:`H` is positive, there is a positive diagonal :math:`D` such that all eigenvalues
    of :math:`DH` are real, positive and simple. Under Assumption 1, :math:`H = \mathrm{diag}(A
    \mathbf 1 + a_0) - A` is a nonsingular M-matrix, so the hypothesis holds.

    **Construction**: by induction on the leading blocks :math:`H_k` (:func:`_induction`), then
    a polish (:func:`_polish`), maximising the ``objective``:

    * ``"separation"`` (default): :func:`spectral_separation`, the smallest gap of
      :math:`0 < \lambda_1 < \dots < \lambda_k` with zero included, over :math:`\lambda_k`;
    * ``"robustness"``: :func:`spectral_robustness`, the gaps weighted by the eigenvalue
      condition numbers.

    **Identity rule.** If :math:`H` itself has a real, positive spectrum with
    ``min_relative_gap >= min_gap`` (``IDENTITY_GAP = 1e-3`` when ``min_gap`` is None),
    ``D = I`` is returned at once (``method="identity"``): the compensator then needs no change.
    Otherwise the construction runs, and ``D = I`` is still returned if it is admissible and
    scores at least as well as the constructed :math:`D`.

    **Verification.** The result is checked afresh: ``eigvals(diag(d) @ H)`` real within
    ``REAL_TOL``, positive, with ``min_relative_gap > VERIFY_GAP`` (and ``>= min_gap`` if
    given); otherwise :class:`ScalingError`.

    Parameters
    ----------
    H : (N, N) array_like
        Leader-following matrix (any real matrix with positive leading principal minors).
    min_gap : float, optional
        Required ``min_relative_gap`` of the result, in ``(0, 1)``; also the threshold of the
        identity rule.
    objective : {"separation", "robustness"}
        What the search maximises (see above).

    Raises
    ------
    AssumptionError
        A leading principal minor of ``H`` is not positive.
    ScalingError
        Numerical breakdown, or ``min_gap`` cannot be met.

    References
    ----------
    M. E. Fisher and A. T. Fuller, "On the stabilization of matrices and the convergence of
    linear iterative processes", Proc. Cambridge Philos. Soc. 54 (1958).

    Examples
    --------
    >>> r = fisher_fuller_scaling([[2, -1, 0], [0, 1, -1], [-1, -1, 2]])   # Example 1
    >>> bool(r.max_imag == 0.0 and r.eigenvalues[0] > 0 and r.d.max() == 1.0)
    True
    """
    H = as_matrix(H, name="H", square=True)
    if objective not in ("separation", "robustness"):
        raise ValueError(f"objective must be 'separation' or 'robustness', got {objective!r}")
    if min_gap is not None and not (0.0 < float(min_gap) < 1.0):
        raise ValueError(f"min_gap must be in (0, 1), got {min_gap!r}")
    pivots = leading_pivots(H)
    N = H.shape[0]
    threshold = IDENTITY_GAP if min_gap is None else float(min_gap)
    required = max(VERIFY_GAP * (1.0 + 1e-12), 0.0 if min_gap is None else float(min_gap))

    ones = np.ones(N)
    identity = score(H, objective)
    if identity is not None and relative_gap(identity[1]) >= max(threshold, required):
        return _result(H, ones, required, "identity", objective, (), None)

    d, induction, steps = _induction(H, pivots, objective)
    d, value = _polish(H, d, induction, objective)
    if (identity is not None and identity[0] >= value
            and relative_gap(identity[1]) >= required):
        return _result(H, ones, required, "identity", objective, (), None)
    return _result(H, d, required, "fisher-fuller", objective, tuple(steps), induction)
