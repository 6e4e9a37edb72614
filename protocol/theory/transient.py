r"""The transient constant of Section IV: :math:`\|F^k\|_2 \le \beta\gamma^k`.

:math:`\gamma = \rho(F)` and :math:`\beta = \sup_{k\ge0}\|F^k\|_2/\gamma^k`, computed by
:func:`transient_constant` (how, exactly, is in its docstring and ``docs/bounds.md``): an infinite
:math:`\beta` (a defective dominant eigenvalue) is detected, otherwise the exact powers are
scanned until the subdominant part has decayed, with a rigorous upper bound alongside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import schur, solve_sylvester, svd

from etswarm.protocol.errors import SpecError
from etswarm.protocol.validate import as_matrix

__all__ = ["TransientConstant", "transient_constant", "default_scan_steps", "SCAN_FLOPS",
           "SCAN_STEPS_MAX"]

_EPS = float(np.finfo(float).eps)
_CLUSTER_RTOL = 1e-5        # dominant eigenvalues closer than this (relative): one cluster
_NILPOTENT_RHO = 1e-2       # rho(F) <= this * ||F||: F may be nilpotent (then the power test)
_SQUARINGS = 20             # growth test on the dominant block up to k = 2**20
_UPPER_MAX_COND = 1e7       # cond(V) above this: diagonalisability not certified, upper = None
#: the default cap of the power scan is about this many floating-point operations (one power
#: and its 2-norm cost about 12 n^3): a few seconds here, and the same on every machine
SCAN_FLOPS = 4e10
#: the default cap never exceeds this many powers (and never goes below 4096)
SCAN_STEPS_MAX = 200_000


def default_scan_steps(n: int) -> int:
    """The default number of powers :func:`transient_constant` may scan for an n×n ``F``.

    A count, not a time: the result (and every report built on it) is the same on a busy and
    an idle machine. About :data:`SCAN_FLOPS` operations, clamped to [4096, 200000].
    """
    return int(min(SCAN_STEPS_MAX, max(4096, SCAN_FLOPS / (12.0 * max(n, 1) ** 3))))


# --------------------------------------------------------------------------------------------
# beta and gamma
# --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TransientConstant:
    r"""The constant :math:`\beta = \sup_{k\ge0}\|F^k\|_2/\gamma^k` and how it was obtained.

    ``value`` may be ``math.inf`` (a defective dominant eigenvalue, a nilpotent ``F`` with
    :math:`\gamma = 0`, or a requested :math:`\gamma < \rho(F)`). ``k_max_scanned`` is the last
    power examined. ``upper`` is a rigorous (up to rounding) upper bound of :math:`\beta`, or
    ``None``: the dominant-part bound of the scan and/or :math:`\kappa_2(V)` for a numerically
    certified diagonalisable :math:`F` (see :func:`transient_constant`, step 4);
    ``upper == value`` certifies ``value``. ``defective`` is True iff a dominant eigenvalue is
    defective (or ``F`` is nilpotent and nonzero).
    """

    value: float
    gamma: float
    method: str
    k_max_scanned: int
    defective: bool
    upper: float | None


def _clusters(z: np.ndarray, tol: float) -> list[np.ndarray]:
    """Single-linkage clusters (index arrays) of the points ``z`` at distance ``<= tol``."""
    n = z.size
    label = -np.ones(n, dtype=int)
    out: list[np.ndarray] = []
    for i in range(n):
        if label[i] >= 0:
            continue
        members = [i]
        label[i] = len(out)
        j = 0
        while j < len(members):
            near = np.flatnonzero((np.abs(z - z[members[j]]) <= tol) & (label < 0))
            label[near] = len(out)
            members.extend(near.tolist())
            j += 1
        out.append(np.array(sorted(members)))
    return out


def _dominant_defect(A: np.ndarray, wa: np.ndarray, dom: np.ndarray) -> tuple[bool, str]:
    """Decide whether a dominant eigenvalue of ``A`` (spectral radius ~1) is defective.

    For each cluster of computed dominant eigenvalues (algebraic multiplicity ``m`` = cluster
    size, centre ``c``) the geometric multiplicity is ``n - rank(A - cI)`` with the SVD rank at
    tolerance ``10 * spread + 1e3 * n * eps * ||A||`` (``spread`` = largest distance of a cluster
    member from ``c``): a perturbed Jordan block of size ``m`` splits into ``~eps**(1/m)`` but keeps
    ``m - 1`` singular values of order one, whereas a semisimple cluster has ``m`` singular values
    of order ``spread``.
    """
    n = A.shape[0]
    nA = float(np.linalg.norm(A, 2))
    for idx in _clusters(wa[dom], _CLUSTER_RTOL):
        zc = wa[dom][idx]
        m = zc.size
        c = zc.mean()
        spread = float(np.max(np.abs(zc - c)))
        sv = np.linalg.svd(A - c * np.eye(n), compute_uv=False)
        tol = 10.0 * spread + 1e3 * n * _EPS * max(nA, 1.0)
        geometric = int(np.sum(sv <= tol))
        if geometric < m:
            return True, (f"the dominant eigenvalue cluster at gamma * ({c:.6g}) has algebraic "
                          f"multiplicity {m} but geometric multiplicity {geometric} "
                          f"(SVD rank of A - zI at tol {tol:.1e})")
    return False, ""


def _growth_defect(T11: np.ndarray) -> tuple[bool, str]:
    """Secondary test: ``||T11^(2^j)||`` growing like ``2^j`` means a (large) Jordan block."""
    g = []
    P = T11.copy()
    for _ in range(_SQUARINGS + 1):
        nrm = float(np.linalg.norm(P, 2))
        g.append(nrm)
        if not np.isfinite(nrm) or nrm > 1e150:
            break
        P = P @ P
    g_arr = np.array(g)
    last = g_arr[-1]
    early = g_arr[: max(1, len(g_arr) - 5)].max()
    if not np.isfinite(last) or (last >= 1e3 and last >= 16.0 * early):
        return True, (f"||A_dom^k|| grows without bound (||A_dom^(2^{len(g_arr) - 1})|| = "
                      f"{last:.3g} vs {early:.3g} earlier): numerically defective")
    return False, ""


def _spectral_norms(stack: np.ndarray) -> np.ndarray:
    """``||M||_2`` of each (finite) matrix of ``stack``: LAPACK's divide-and-conquer SVD,
    batched; where it does not converge, each matrix again with the QR-iteration SVD
    (``gesvd``)."""
    try:
        return np.linalg.norm(stack, ord=2, axis=(1, 2))
    except np.linalg.LinAlgError:
        return np.array([float(svd(M, compute_uv=False, lapack_driver="gesvd")[0])
                         for M in stack])


def _power_table(A: np.ndarray, B: int) -> np.ndarray:
    """``[A^1, ..., A^B]`` stacked, by doubling (``log2 B`` batched products)."""
    P = A[None].copy()
    while P.shape[0] < B:
        P = np.concatenate([P, P[-1] @ P], axis=0)
    return P[:B]


def transient_constant(F: np.ndarray, gamma: float | None = None, *, k_max: int | None = None,
                       tail_tol: float = 1e-12,
                       periods: float = 3.0, dominance_rtol: float = 1e-6,
                       quasi_periodic_steps: int = 16384,
                       batch: int | None = None) -> TransientConstant:
    r"""Return :math:`\beta = \sup_{k\ge0}\|F^k\|_2/\gamma^k` (default :math:`\gamma=\rho(F)`).

    This is the constant of the paper's Section IV,
    :math:`\|F^k(\mu)\|\le\beta\gamma^k`, used by Theorems 3 and 4. How it is computed, with
    :math:`A = F/\gamma` (so :math:`\beta = \sup_k\|A^k\|_2`):

    1. ``gamma`` (:func:`_gamma`): :math:`\rho(F)`, or the one given; a nilpotent ``F`` or a
       ``gamma`` below :math:`\rho(F)` gives ``value = inf``;
    2. the dominant eigenvalues, :math:`|\lambda/\gamma|\ge 1 - \text{dominance\_rtol}`
       (:func:`_dominant_part`): a defective one gives ``value = inf``;
    3. otherwise the exact powers :math:`A^k`, ``batch`` at a time, until the subdominant part
       has decayed (``tail_tol``) over ``periods`` periods of the slowest dominant rotation
       (at least ``quasi_periodic_steps`` when it is quasi-periodic), or the cap ``k_max``
       (default :func:`default_scan_steps`: a number of powers, never a time)
       (:func:`_required_steps`, :func:`_power_scan`); ``value`` is the maximum over
       :math:`k = 0..K`, a lower bound of :math:`\beta` when the cap or quasi-periodicity
       stopped it (``method`` says so);
    4. ``upper``, a rigorous upper bound (:func:`_upper_bound`).

    Each step's docstring has the details (also ``docs/bounds.md``).
    """
    F = as_matrix(F, name="F", square=True)
    n = F.shape[0]
    if k_max is None:
        k_max = default_scan_steps(n)
    if isinstance(k_max, bool) or not isinstance(k_max, (int, np.integer)) or k_max < 1:
        raise SpecError(f"must be an integer >= 1, got {k_max!r}", field="k_max")
    w = np.linalg.eigvals(F)
    found = _gamma(F, w, gamma, dominance_rtol)                               # step 1
    if isinstance(found, TransientConstant):
        return found
    gamma, how_gamma = found
    A = F / gamma
    wa = w / gamma
    dom = np.abs(wa) >= 1.0 - dominance_rtol
    part = _dominant_part(A, wa, dom, dominance_rtol, real=np.isrealobj(F))   # step 2
    if part.defect:
        return TransientConstant(math.inf, gamma, f"{how_gamma}; {part.defect}: ||F^k||/gamma^k "
                                 "grows polynomially, beta = inf", 0, True, None)
    need = _required_steps(wa[dom], periods, quasi_periodic_steps)
    if batch is None:
        batch = min(512, max(16, 2 ** 21 // (n * n)))
    scan = _power_scan(A, part, need, batch=batch, k_max=k_max, tail_tol=tail_tol,
                       periods=periods)                                        # step 3
    if scan.overflow:
        # ||A^k|| beyond the floating-point range: the dominant eigenvalue is defective
        # though its computed copies split beyond the cluster tolerance (a Jordan block of
        # size m splits by ~eps^(1/m)), or gamma underestimates rho(F)
        return TransientConstant(
            math.inf, gamma, f"{how_gamma}; ||F^k||/gamma^k overflows by k = {scan.k} "
            "(a defective dominant eigenvalue whose computed copies split apart, or an "
            "ill-conditioned gamma): unbounded at working precision, beta = inf",
            scan.k, True, None)
    stop = scan.stop
    if need.frequencies >= 2:
        stop += (f"; the dominant part rotates with {need.frequencies} distinct frequencies "
                 "(quasi-periodic): the sup may only be approached beyond K, value is the scan "
                 "maximum (a lower bound), see upper")
    upper = _upper_bound(F, scan.value, part.u_dom, scan.tail, tail_tol)       # step 4
    method = (f"{how_gamma}; exact power scan max_k ||(F/gamma)^k||_2, k = 0..{scan.k}, "
              f"batches of {batch}; {stop}")
    return TransientConstant(scan.value, gamma, method, scan.k, False, upper)


def _gamma(F: np.ndarray, w: np.ndarray, gamma: float | None, dominance_rtol: float
           ) -> tuple[float, str] | TransientConstant:
    r"""Step 1 of :func:`transient_constant`: ``(gamma, how it was chosen)``, or the result
    itself when no finite beta exists (a nilpotent ``F``, a ``gamma`` below rho(F)).

    ``gamma``: :math:`\rho(F) = \max|\lambda(F)|` from ``numpy.linalg.eigvals``. If ``F`` is
    numerically nilpotent (:math:`\rho = 0`, or :math:`\|(F/\|F\|)^n\|\le 10^3 n\epsilon`:
    :math:`F^n` vanishes to working precision),
    :math:`\gamma = 0` and no finite :math:`\beta` exists for :math:`\gamma = 0`: the result is
    ``value = inf``; call again with any ``gamma`` in :math:`(0, 1)` to get a finite pair. A
    given ``gamma`` below :math:`\rho(F)(1-\text{dominance\_rtol})` also gives ``inf``; a
    given ``gamma`` above :math:`\rho(F)` gives the finite
    :math:`\sup_k\|F^k\|/\gamma^k` (no eigenvalue is then dominant).
    """
    n = F.shape[0]
    rho = float(np.max(np.abs(w)))
    normF = float(np.linalg.norm(F, 2))
    if gamma is None:
        # F^n vanishes to working precision (scaled by ||F||^n, so nothing overflows), and the
        # computed eigenvalues are as small as a rounded nilpotent matrix's (~eps^(1/n) ||F||):
        # for large n, (rho/||F||)^n alone underflows for any rho < ||F|| (rho/||F|| = 0.9 at
        # n = 240 already passes the power test)
        nilpotent = rho == 0.0 or (rho <= _NILPOTENT_RHO * normF and float(
            np.linalg.norm(np.linalg.matrix_power(F / normF, n), 2)) <= 1e3 * n * _EPS)
        if nilpotent:
            return TransientConstant(
                math.inf, 0.0,
                "F is nilpotent, gamma = rho(F) = 0: no finite beta with gamma = 0; call "
                "transient_constant(F, gamma=g) with 0 < g < 1 for a finite pair (beta, g)",
                0, normF > 0.0, None)
        return rho, "gamma = rho(F) = max|eig(F)|"
    if not (math.isfinite(gamma) and gamma > 0):
        raise SpecError(f"must be a finite number > 0, got {gamma!r}", field="gamma")
    gamma = float(gamma)
    how_gamma = f"gamma = {gamma!r} given (rho(F) = {rho!r})"
    if gamma < rho * (1.0 - dominance_rtol):
        return TransientConstant(
            math.inf, gamma, f"{how_gamma}: gamma < rho(F), ||F^k||/gamma^k is unbounded",
            0, False, None)
    return gamma, how_gamma


@dataclass(frozen=True)
class _DominantPart:
    r"""The dominant eigenvalues of :math:`A = F/\gamma`: their count ``d``, the spectral
    projector ``P`` on them, :math:`u_{dom}\ge\sup_k\|A^kP\|`, and why :math:`eta = \infty`
    (``defect``, empty when they are semisimple)."""

    d: int
    P: np.ndarray
    u_dom: float
    defect: str


def _dominant_part(A: np.ndarray, wa: np.ndarray, dom: np.ndarray, dominance_rtol: float, *,
                   real: bool) -> _DominantPart:
    r"""Step 2 of :func:`transient_constant`: defectiveness of the dominant eigenvalues (SVD
    ranks per cluster, then the growth of the dominant Schur block), their projector and the
    bound of the dominant part.

    Dominant eigenvalues: :math:`|\lambda/\gamma|\ge 1 - \text{dominance\_rtol}`. If one is
    defective, :math:`\|A^k\|\sim k^{m-1}` and ``value = inf``. Defectiveness is decided per
    cluster of nearly equal computed eigenvalues by SVD ranks of :math:`A - zI` (see
    ``_dominant_defect``) and, for Jordan blocks too large to cluster, by the growth of
    :math:`\|A_{11}^{2^j}\|`, :math:`j\le 20`, for the dominant block :math:`A_{11}` of a
    sorted complex Schur form.
    """
    n = A.shape[0]
    defective, why = _dominant_defect(A, wa, dom) if dom.any() else (False, "")
    # Dominant block T11 and spectral projector P = X1 Y1 from a sorted complex Schur form
    # A = Q [[T11, T12], [0, T22]] Q^H and the Sylvester equation T11 Z - Z T22 = -T12:
    # A = (Q X) diag(T11, T22) (Q X)^-1 with X = [[I, Z], [0, I]].
    d = int(dom.sum())
    if d:
        T, Q, sdim = schur(A.astype(complex), output="complex",
                           sort=lambda z: abs(z) >= 1.0 - dominance_rtol)
        d = int(sdim)
    if 0 < d < n:
        T11, T12, T22 = T[:d, :d], T[:d, d:], T[d:, d:]
        Z = solve_sylvester(T11, -T22, -T12)
        X1 = Q[:, :d]
        Y1 = np.hstack([np.eye(d), -Z]) @ Q.conj().T
        P = X1 @ Y1
        P = P.real if real else P
    elif d == n:
        T11, X1, Y1 = T, Q, Q.conj().T
        P = np.eye(n)
    else:
        T11 = np.zeros((0, 0))
        P = np.zeros((n, n))
    if not defective and d > 0:
        defective, why = _growth_defect(T11)
    if defective:
        return _DominantPart(d, P, math.inf, why)
    # sup_k ||A^k P|| <= ||X1 V1|| ||V1^-1 Y1|| with T11 = V1 diag(e^{i theta}) V1^-1.
    if d:
        _, V1 = np.linalg.eig(T11)
        u_dom = float(np.linalg.norm(X1 @ V1, 2) * np.linalg.norm(np.linalg.solve(V1, Y1), 2))
    else:
        u_dom = 0.0
    return _DominantPart(d, P, u_dom, "")


@dataclass(frozen=True)
class _RequiredSteps:
    """Powers the scan must cover: ``steps`` (several periods of the slowest dominant rotation
    ``theta`` rad/step, at least ``quasi_periodic_steps`` with two or more ``frequencies``)."""

    steps: int
    theta: float | None
    frequencies: int


def _required_steps(w_dom: np.ndarray, periods: float, quasi_periodic_steps: int
                    ) -> _RequiredSteps:
    """The number of steps the dominant rotations ask for (step 3's condition (b))."""
    theta = np.abs(np.angle(w_dom))
    rot = theta[(theta > 1e-300) & (theta < math.pi * (1 - 1e-12))]
    slowest = float(theta[theta > 1e-300].min()) if np.any(theta > 1e-300) else None
    k_req = int(math.ceil(periods * 2.0 * math.pi / slowest)) if slowest is not None else 0
    n_freq = len(_clusters(rot.astype(complex), 1e-9)) if rot.size else 0
    if n_freq >= 2:
        k_req = max(k_req, quasi_periodic_steps)
    return _RequiredSteps(k_req, slowest, n_freq)


@dataclass(frozen=True)
class _Scan:
    """What the power scan found: the maximum ``value`` over ``k = 0..k``, the subdominant
    ``tail`` at ``k``, why it stopped; ``overflow`` when the powers left the float range."""

    value: float
    k: int
    tail: float
    stop: str
    overflow: bool = False


def _power_scan(A: np.ndarray, part: _DominantPart, need: _RequiredSteps, *, batch: int,
                k_max: int, tail_tol: float, periods: float) -> _Scan:
    r"""Step 3 of :func:`transient_constant`: the exact powers, ``batch`` at a time, until the
    subdominant tail has decayed over the required steps, or the cap.

    The powers :math:`A^k` are formed exactly, ``batch`` at a time (default
    :math:`\min(512, \max(16, 2^{21}/n^2))`, i.e. at most 16 MB per stack)
    (:math:`A^{k_0+j} = A^{k_0}A^j` from a table of :math:`A^1..A^B`), and their 2-norms taken
    in one vectorised call; ``value`` is the maximum over :math:`k = 0..K`. :math:`K` is
    adaptive: the scan stops at the first batch end where (a) the subdominant part has
    decayed, :math:`\|A^K(I-P)\|\,\|I-P\|\le` ``tail_tol``, with :math:`P` the spectral
    projector on the dominant eigenvalues (Schur reordering + Sylvester equation) and
    :math:`A^K(I-P) = (A(I-P))^K` formed as its own power sequence (no cancellation) — then
    :math:`\|A^k(I-P)\|\le\text{tail\_tol}\cdot\text{value}` for every :math:`k\ge K`
    (submultiplicativity) — and (b) :math:`K\ge` ``periods`` :math:`\times 2\pi/|\theta|` for
    the slowest rotation :math:`e^{i\theta}` among the dominant eigenvalues of :math:`A`, so
    the quasi-periodic dominant part :math:`A^kP` has been sampled over several periods, and
    (c) the running maximum did not grow (by more than 1e-12 relative) over
    :math:`(K/2, K]`. With two or more distinct dominant rotation frequencies the sequence is
    quasi-periodic, its sup may only be approached at large :math:`k`, and at least
    ``quasi_periodic_steps`` steps are scanned; ``value`` is then the scan maximum, a lower
    bound of :math:`\beta` (``method`` says so; see ``upper``). The
    hard cap ``k_max`` (default :func:`default_scan_steps`, a number of powers, never a
    time, so the result does not depend on the machine's load) is reported in ``method``;
    if it stops the scan, ``value`` is a lower bound of :math:`\beta`.
    """
    n = A.shape[0]
    IP = np.eye(n) - part.P
    nIP = float(np.linalg.norm(IP, 2))
    pows = _power_table(A, batch)
    # The subdominant part R_k = A^k (I - P) = (A (I - P))^k is tracked as its own power
    # sequence: forming A^k (I - P) from A^k would cancel down to a rounding floor.
    B_batch = np.linalg.matrix_power(A @ IP, batch)
    cur_R = np.eye(n, dtype=B_batch.dtype)
    cur = np.eye(n, dtype=A.dtype)
    value, k, k_arg = 1.0, 0, 0
    tail = nIP
    while True:
        with np.errstate(over="ignore", invalid="ignore"):
            stack = cur @ pows                               # A^(k+1) .. A^(k+batch)
        if not np.all(np.isfinite(stack)):
            return _Scan(value, k + batch, tail, "", overflow=True)
        norms = _spectral_norms(stack)
        j = int(np.argmax(norms))
        if norms[j] > value * (1.0 + 1e-12):
            k_arg = k + j + 1
        value = max(value, float(norms[j]))
        cur = stack[-1]
        k += batch
        cur_R = cur_R @ B_batch
        tail = float(np.linalg.norm(cur_R, 2)) * nIP if part.d < n else 0.0
        if tail <= tail_tol and k >= need.steps and 2 * k_arg <= k:
            stop = (f"stopped at K = {k}: subdominant tail ||A^K(I-P)||*||I-P|| = {tail:.2e} "
                    f"<= {tail_tol:g}, running max (at k = {k_arg}) unchanged over (K/2, K]")
            if need.steps:
                stop += (f", {periods:g} periods ({need.steps} steps) of the slowest dominant "
                         f"rotation (theta = {need.theta:.3e} rad/step) covered")
            return _Scan(value, k, tail, stop)
        if k >= k_max:
            return _Scan(value, k, tail, (
                f"CAP k_max = {k_max} reached (tail {tail:.2e}, required periods "
                f"{need.steps} steps, last increase at k = {k_arg}): value is a lower bound"))


def _upper_bound(F: np.ndarray, value: float, u_dom: float, tail: float, tail_tol: float
                 ) -> float | None:
    r"""Step 4 of :func:`transient_constant`: the rigorous upper bound of beta, or ``None``.

    ``upper`` (rigorous up to rounding, or ``None``): the smaller of (i)
    :math:`\max(\text{value}, u_{dom} + \text{tail}\cdot\text{value})` when the tail test
    (a) passed, where :math:`u_{dom} = \|X_1V_1\|\,\|V_1^{-1}Y_1\|\ge\sup_k\|A^kP\|` from
    :math:`P = X_1Y_1`, :math:`T_{11} = V_1\Lambda V_1^{-1}` (so ``upper == value`` certifies
    the scan), and (ii) :math:`\kappa_2(V)` for unit-norm eigenvectors of :math:`F` when it is
    below 1e7 (numerically certified diagonalisable: :math:`\|A^k\|\le\kappa_2(V)`).
    """
    # Upper bound: for k > K, ||A^k|| <= ||A^k P|| + ||R_K|| max_{r<K} ||R_r||
    #                                  <= u_dom + tail * value.
    upper = max(value, u_dom + tail * value) if tail <= tail_tol else None
    _, V = np.linalg.eig(F)
    kappa = float(np.linalg.cond(V))
    if np.isfinite(kappa) and kappa < _UPPER_MAX_COND:
        upper = kappa if upper is None else min(upper, kappa)
    return upper
