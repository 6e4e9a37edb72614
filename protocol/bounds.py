r"""Lower bounds on the inter-event steps and times (paper, Section "Inter-event analysis").

With the exact discretisation :math:`E = e^{Sh}`, :math:`\Phi = \int_0^h e^{S\tau}d\tau` and the
effective leader-following matrix :math:`H_d` (:math:`H`, or :math:`DH` for the modified
observer (compensatorcancel) of Corollary 3), the error dynamics (solution1) are
:math:`\tilde\eta(t_{k+1}) = F\tilde\eta(t_k) + G\bar\eta(t_k)` with

.. math::
    F(\mu) = I_N\otimes E - \mu H_d\otimes\Phi, \qquad G(\mu) = \mu H_d\otimes\Phi .

The section's constants are :math:`\gamma = \rho(F)`, :math:`\beta = \sup_{k\ge0}
\|F^k\|_2/\gamma^k` (so :math:`\|F^k\|\le\beta\gamma^k`), and, for triggers inside the
exponential envelope (setriggerex)
:math:`\sigma_m e^{-\alpha t}\le f_i(t)\le\sigma_M e^{-\alpha t}`,

.. math::
    \chi_1 = \mu\|H_d\|\sqrt N\sigma_M,\qquad
    \chi_2(h) = \frac{\chi_1\beta\|G\|e^{\alpha h}}{1 - x},\qquad
    \chi_3(k,h) = \mu\|H_d\|\beta\|\tilde\eta(t_0)\|x^k + \chi_2(h)(1 - x^k),
    \qquad x = \gamma e^{\alpha h}.

**Theorem 3** (label ``cor5``): every inter-event step :math:`s^i_l = k - k^i_l` of follower
:math:`i`, where :math:`k` is the step of the event that *ends* the interval, satisfies
:math:`s^i_l > s(k,h)`, the unique :math:`s\ge0` with

.. math::
    \frac{e^{\|S\|sh} - 1}{\|S\|} = \frac{\sigma_m}{\gamma^{-s}\chi_3(k,h) + \chi_1 e^{\alpha hs}}
    \qquad(\text{left side } = sh \text{ when } \|S\| = 0),

and :math:`s(k,h)\to s^*(h)` (same equation with :math:`\chi_2` for :math:`\chi_3`) when
:math:`x<1`, :math:`s(k,h)\to0` when :math:`x\ge1`.
**Corollary 4** (``corsin7``): when :math:`\|e^{St}\| = 1` (:math:`S = 0` or :math:`S^T = -S`) the
left side is :math:`sh`. **Theorem 4** (``corsin8``): :math:`\tau_d(k,h)` and :math:`\tau_d^*(h)`
solve the same equations in :math:`\tau = sh`, hence :math:`\tau_d(k,h) = h\,s(k,h)` and
:math:`\tau_d^*(h) = h\,s^*(h)` exactly.

The proof needs :math:`0<\gamma<1` and :math:`\beta<\infty`; it holds for :math:`\alpha = 0` too.
See ``docs/bounds.md`` for the numerics and the check of the paper's Example 3.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from scipy.linalg import schur, solve_sylvester

from .discretize import zoh
from .errors import DimensionError, SpecError
from .triggers import ExponentialEnvelope
from .validate import as_matrix

__all__ = [
    "TransientConstant",
    "transient_constant",
    "InterEventBound",
    "BoundCheck",
    "check_inter_event_steps",
]

_EPS = float(np.finfo(float).eps)
_SKEW_RTOL = 1e-12          # ||S + S^T|| <= _SKEW_RTOL ||S||  ->  Corollary 4 applies
_CLUSTER_RTOL = 1e-5        # dominant eigenvalues closer than this (relative): one cluster
_SQUARINGS = 20             # growth test on the dominant block up to k = 2**20
_UPPER_MAX_COND = 1e7       # cond(V) above this: diagonalisability not certified, upper = None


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


def _power_table(A: np.ndarray, B: int) -> np.ndarray:
    """``[A^1, ..., A^B]`` stacked, by doubling (``log2 B`` batched products)."""
    P = A[None].copy()
    while P.shape[0] < B:
        P = np.concatenate([P, P[-1] @ P], axis=0)
    return P[:B]


def transient_constant(F: np.ndarray, gamma: float | None = None, *, k_max: int = 200_000,
                       time_budget: float | None = None, tail_tol: float = 1e-12,
                       periods: float = 3.0, dominance_rtol: float = 1e-6,
                       quasi_periodic_steps: int = 16384,
                       batch: int | None = None) -> TransientConstant:
    r"""Return :math:`\beta = \sup_{k\ge0}\|F^k\|_2/\gamma^k` (default :math:`\gamma=\rho(F)`).

    This is the constant of the paper's Section "Inter-event analysis",
    :math:`\|F^k(\mu)\|\le\beta\gamma^k`, used by Theorems 3 and 4. How it is computed, with
    :math:`A = F/\gamma` (so :math:`\beta = \sup_k\|A^k\|_2`):

    1. ``gamma``: :math:`\rho(F) = \max|\lambda(F)|` from ``numpy.linalg.eigvals``. If ``F`` is
       numerically nilpotent (:math:`\rho = 0`, or :math:`\|(F/\|F\|)^n\|\le 10^3 n\epsilon`:
       :math:`F^n` vanishes to working precision),
       :math:`\gamma = 0` and no finite :math:`\beta` exists for :math:`\gamma = 0`: the result is
       ``value = inf``; call again with any ``gamma`` in :math:`(0, 1)` to get a finite pair. A
       given ``gamma`` below :math:`\rho(F)(1-\text{dominance\_rtol})` also gives ``inf``; a
       given ``gamma`` above :math:`\rho(F)` gives the finite
       :math:`\sup_k\|F^k\|/\gamma^k` (no eigenvalue is then dominant).
    2. Dominant eigenvalues: :math:`|\lambda/\gamma|\ge 1 - \text{dominance\_rtol}`. If one is
       defective, :math:`\|A^k\|\sim k^{m-1}` and ``value = inf``. Defectiveness is decided per
       cluster of nearly equal computed eigenvalues by SVD ranks of :math:`A - zI` (see
       ``_dominant_defect``) and, for Jordan blocks too large to cluster, by the growth of
       :math:`\|A_{11}^{2^j}\|`, :math:`j\le 20`, for the dominant block :math:`A_{11}` of a
       sorted complex Schur form.
    3. Otherwise the powers :math:`A^k` are formed exactly, ``batch`` at a time (default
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
       hard caps ``k_max`` and ``time_budget`` (seconds) are reported in ``method``; if a cap
       stops the scan, ``value`` is a lower bound of :math:`\beta`.
    4. ``upper`` (rigorous up to rounding, or ``None``): the smaller of (i)
       :math:`\max(\text{value}, u_{dom} + \text{tail}\cdot\text{value})` when the tail test
       (a) passed, where :math:`u_{dom} = \|X_1V_1\|\,\|V_1^{-1}Y_1\|\ge\sup_k\|A^kP\|` from
       :math:`P = X_1Y_1`, :math:`T_{11} = V_1\Lambda V_1^{-1}` (so ``upper == value`` certifies
       the scan), and (ii) :math:`\kappa_2(V)` for unit-norm eigenvectors of :math:`F` when it is
       below 1e7 (numerically certified diagonalisable: :math:`\|A^k\|\le\kappa_2(V)`).
    """
    F = as_matrix(F, name="F", square=True)
    n = F.shape[0]
    w = np.linalg.eigvals(F)
    rho = float(np.max(np.abs(w)))
    normF = float(np.linalg.norm(F, 2))

    if gamma is None:
        # F^n vanishes to working precision (scaled by ||F||^n, so nothing overflows).
        nilpotent = rho == 0.0 or (
            float(np.linalg.norm(np.linalg.matrix_power(F / normF, n), 2)) <= 1e3 * n * _EPS)
        if nilpotent:
            return TransientConstant(
                math.inf, 0.0,
                "F is nilpotent, gamma = rho(F) = 0: no finite beta with gamma = 0; call "
                "transient_constant(F, gamma=g) with 0 < g < 1 for a finite pair (beta, g)",
                0, normF > 0.0, None)
        gamma = rho
        how_gamma = "gamma = rho(F) = max|eig(F)|"
    else:
        if not (math.isfinite(gamma) and gamma > 0):
            raise SpecError(f"must be a finite number > 0, got {gamma!r}", field="gamma")
        gamma = float(gamma)
        how_gamma = f"gamma = {gamma!r} given (rho(F) = {rho!r})"
        if gamma < rho * (1.0 - dominance_rtol):
            return TransientConstant(
                math.inf, gamma, f"{how_gamma}: gamma < rho(F), ||F^k||/gamma^k is unbounded",
                0, False, None)

    A = F / gamma
    wa = w / gamma
    dom = np.abs(wa) >= 1.0 - dominance_rtol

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
        P = P.real if np.isrealobj(F) else P
    elif d == n:
        T11, X1, Y1 = T, Q, Q.conj().T
        P = np.eye(n)
    else:
        T11 = np.zeros((0, 0))
        P = np.zeros((n, n))
    if not defective and d > 0:
        defective, why = _growth_defect(T11)
    if defective:
        return TransientConstant(math.inf, gamma, f"{how_gamma}; {why}: ||F^k||/gamma^k grows "
                                 "polynomially, beta = inf", 0, True, None)
    # sup_k ||A^k P|| <= ||X1 V1|| ||V1^-1 Y1|| with T11 = V1 diag(e^{i theta}) V1^-1.
    if d:
        _, V1 = np.linalg.eig(T11)
        u_dom = float(np.linalg.norm(X1 @ V1, 2) * np.linalg.norm(np.linalg.solve(V1, Y1), 2))
    else:
        u_dom = 0.0

    # Required number of steps: several periods of the slowest dominant rotation.
    theta = np.abs(np.angle(wa[dom]))
    rot = theta[(theta > 1e-300) & (theta < math.pi * (1 - 1e-12))]
    k_req = int(math.ceil(periods * 2.0 * math.pi / float(theta[theta > 1e-300].min()))) \
        if np.any(theta > 1e-300) else 0
    n_freq = len(_clusters(rot.astype(complex), 1e-9)) if rot.size else 0
    if n_freq >= 2:
        k_req = max(k_req, quasi_periodic_steps)
    IP = np.eye(n) - P
    nIP = float(np.linalg.norm(IP, 2))

    if batch is None:
        batch = min(512, max(16, 2 ** 21 // (n * n)))
    pows = _power_table(A, batch)
    # The subdominant part R_k = A^k (I - P) = (A (I - P))^k is tracked as its own power
    # sequence: forming A^k (I - P) from A^k would cancel down to a rounding floor.
    B_batch = np.linalg.matrix_power(A @ IP, batch)
    cur_R = np.eye(n, dtype=B_batch.dtype)
    cur = np.eye(n, dtype=A.dtype)
    value, k, k_arg = 1.0, 0, 0
    t_start = time.perf_counter()
    tail = nIP
    while True:
        stack = cur @ pows                                   # A^(k+1) .. A^(k+batch)
        norms = np.linalg.norm(stack, ord=2, axis=(1, 2))
        j = int(np.argmax(norms))
        if norms[j] > value * (1.0 + 1e-12):
            k_arg = k + j + 1
        value = max(value, float(norms[j]))
        cur = stack[-1]
        k += batch
        cur_R = cur_R @ B_batch
        tail = float(np.linalg.norm(cur_R, 2)) * nIP if d < n else 0.0
        if tail <= tail_tol and k >= k_req and 2 * k_arg <= k:
            stop = (f"stopped at K = {k}: subdominant tail ||A^K(I-P)||*||I-P|| = {tail:.2e} "
                    f"<= {tail_tol:g}, running max (at k = {k_arg}) unchanged over (K/2, K]")
            if k_req:
                stop += (f", {periods:g} periods ({k_req} steps) of the slowest dominant "
                         f"rotation (theta = {float(theta[theta > 1e-300].min()):.3e} rad/step) "
                         "covered")
            break
        if k >= k_max:
            stop = (f"CAP k_max = {k_max} reached (tail {tail:.2e}, required periods "
                    f"{k_req} steps, last increase at k = {k_arg}): value is a lower bound")
            break
        if time_budget is not None and time.perf_counter() - t_start > time_budget:
            stop = (f"CAP time_budget = {time_budget:g} s reached at K = {k} (tail {tail:.2e}, "
                    f"required {k_req} steps, last increase at k = {k_arg}): value is a lower "
                    "bound")
            break
    if n_freq >= 2:
        stop += (f"; the dominant part rotates with {n_freq} distinct frequencies "
                 "(quasi-periodic): the sup may only be approached beyond K, value is the scan "
                 "maximum (a lower bound), see upper")
    # Upper bound: for k > K, ||A^k|| <= ||A^k P|| + ||R_K|| max_{r<K} ||R_r||
    #                                  <= u_dom + tail * value.
    upper = max(value, u_dom + tail * value) if tail <= tail_tol else None
    _, V = np.linalg.eig(F)
    kappa = float(np.linalg.cond(V))
    if np.isfinite(kappa) and kappa < _UPPER_MAX_COND:
        upper = kappa if upper is None else min(upper, kappa)
    method = (f"{how_gamma}; exact power scan max_k ||(F/gamma)^k||_2, k = 0..{k}, batches of "
              f"{batch}; {stop}")
    return TransientConstant(value, gamma, method, k, False, upper)


# --------------------------------------------------------------------------------------------
# Theorems 3 and 4, Corollary 4
# --------------------------------------------------------------------------------------------

def _log_expm1_over(z: np.ndarray) -> np.ndarray:
    r""":math:`\ln(\mathrm{expm1}(z)/z)` for :math:`z\ge0`, without overflow or cancellation."""
    z = np.asarray(z, dtype=float)
    small = z < 1e-8
    big = z > 700.0
    mid = np.clip(z, 1e-8, 700.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.log(np.expm1(mid) / mid)
        out = np.where(small, 0.5 * z, out)
        zb = np.maximum(z, 700.0)
        out = np.where(big, zb + np.log1p(-np.exp(-zb)) - np.log(zb), out)
    return out


@dataclass(frozen=True)
class InterEventBound:
    r"""The bounds :math:`s(k,h)`, :math:`s^*(h)` of Theorem 3 / Corollary 4 and
    :math:`\tau_d = h s`, :math:`\tau_d^* = h s^*` of Theorem 4.

    Fields are the section's constants: ``norm_G`` :math:`=\|G\|_2`, ``norm_H``
    :math:`=\|H_d\|_2`, ``norm_S`` :math:`=\|S\|_2`, ``chi1``, ``chi2`` (:math:`+\infty` when
    :math:`x = 1`, negative when :math:`x>1`), the envelope ``sigma_m``, ``sigma_M``, ``alpha``,
    the sampling period ``h``, gain ``mu``, followers ``N``, ``eta_tilde0_norm``
    :math:`=\|\tilde\eta(t_0)\|`, and ``skew``: use Corollary 4's left side :math:`sh` (valid when
    :math:`\|e^{St}\|\le1`). ``valid_until`` is the envelope's validity horizon (time).

    Build it with :meth:`from_system`. ``applicable`` is False (and ``reason`` says why) when
    :math:`\beta = \infty` or :math:`\gamma\notin(0,1)`; then :meth:`s` is 0 (vacuous bound) and
    :attr:`s_star` is ``None``.
    """

    gamma: float
    beta: float
    norm_G: float  # noqa: N815 (the paper's ||G||)
    norm_H: float  # noqa: N815
    norm_S: float  # noqa: N815
    chi1: float
    chi2: float
    sigma_m: float
    sigma_M: float  # noqa: N815 (the paper's sigma_M)
    alpha: float
    h: float
    mu: float
    N: int
    eta_tilde0_norm: float
    skew: bool
    valid_until: float = math.inf
    beta_info: TransientConstant | None = field(default=None, compare=False, repr=False)

    def __post_init__(self) -> None:
        for name in ("sigma_m", "sigma_M", "h", "mu"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise SpecError(f"must be a finite number > 0, got {v!r}", field=name)
        for name in ("alpha", "eta_tilde0_norm", "norm_G", "norm_H", "norm_S", "gamma"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise SpecError(f"must be a finite number >= 0, got {v!r}", field=name)
        if not (self.beta > 0):
            raise SpecError(f"must be > 0 (may be inf), got {self.beta!r}", field="beta")
        chi1 = self.mu * self.norm_H * math.sqrt(self.N) * self.sigma_M
        if not math.isclose(self.chi1, chi1, rel_tol=1e-9):
            raise SpecError(f"is {self.chi1!r} but mu ||Hd|| sqrt(N) sigma_M = {chi1!r}",
                            field="chi1")

    # ---- derived constants -----------------------------------------------------------------
    @property
    def log_x(self) -> float:
        r""":math:`\ln x = \ln\gamma + \alpha h` (``-inf`` when :math:`\gamma = 0`)."""
        return math.log(self.gamma) + self.alpha * self.h if self.gamma > 0 else -math.inf

    @property
    def x(self) -> float:
        r""":math:`x = \gamma e^{\alpha h}`; Theorem 3's cases are :math:`x<1`, :math:`x\ge1`."""
        return self.gamma * math.exp(self.alpha * self.h)

    @property
    def applicable(self) -> bool:
        """True iff the theorem's hypotheses on (beta, gamma) hold: beta finite, 0 < gamma < 1."""
        return math.isfinite(self.beta) and 0.0 < self.gamma < 1.0

    @property
    def reason(self) -> str:
        """Why the bound is (not) applicable."""
        if self.gamma >= 1.0:
            return (f"gamma = rho(F) = {self.gamma:.6g} >= 1: F is not Schur, Theorem 3 does "
                    "not apply (s = 0)")
        if self.gamma == 0.0:
            return ("gamma = 0 (nilpotent F): pass beta=transient_constant(F, gamma=g) with "
                    "0 < g < 1")
        if not math.isfinite(self.beta):
            why = self.beta_info.method if self.beta_info is not None else "beta = inf"
            return f"beta is infinite ({why}): the bound is vacuous (s = 0)"
        return "0 < gamma < 1 and beta < inf: Theorem 3 applies"

    @property
    def _c(self) -> float:
        r""":math:`c = \chi_1\beta\|G\|e^{\alpha h}`, so :math:`\chi_2 = c/(1-x)`."""
        return self.chi1 * self.beta * self.norm_G * math.exp(self.alpha * self.h)

    @property
    def _a(self) -> float:
        r""":math:`a = \mu\|H_d\|\beta\|\tilde\eta(t_0)\|`, the coefficient of :math:`x^k`."""
        return self.mu * self.norm_H * self.beta * self.eta_tilde0_norm

    # ---- chi3 --------------------------------------------------------------------------------
    @staticmethod
    def _as_steps(k: Any) -> np.ndarray:
        karr = np.asarray(k, dtype=float)
        if not np.all(np.isfinite(karr)) or np.any(karr < 0):
            raise SpecError("steps k must be finite and >= 0", field="k")
        return karr

    def _log_chi3(self, k: np.ndarray) -> np.ndarray:
        r""":math:`\ln\chi_3(k,h)` with :math:`\chi_3 = a x^k + c\,q_k`,
        :math:`q_k = (1-x^k)/(1-x) = \sum_{j<k}x^j` (:math:`= k` at :math:`x = 1`), formed in logs
        so that it never overflows."""
        a, c, L = self._a, self._c, self.log_x
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            if L > 0:
                # chi3 = x^k (a + c (1 - x^-k)/(x - 1))
                q = -np.expm1(-k * L) / math.expm1(L)
                return k * L + np.log(a + c * q)
            if L == 0:
                return np.log(a + c * k)
            if math.isinf(L):                       # gamma = 0: x^k = [k == 0]
                xk = np.where(k == 0, 1.0, 0.0)
                q = np.where(k == 0, 0.0, 1.0)
            else:
                xk = np.exp(k * L)
                q = np.expm1(k * L) / math.expm1(L)
            return np.log(a * xk + c * q)

    def chi3(self, k: Any) -> np.ndarray:
        r""":math:`\chi_3(k,h)` elementwise (``inf`` only when it exceeds the float range)."""
        karr = self._as_steps(k)
        with np.errstate(over="ignore"):
            return np.exp(self._log_chi3(karr))

    # ---- the root solve ------------------------------------------------------------------------
    def _residual(self, u: np.ndarray, log_c3: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""``r(u) = ln(lhs(s) * denominator(s)) - ln sigma_m`` at :math:`s = e^u`, and dr/du."""
        s = np.exp(u)
        lg = math.log(self.gamma)
        ah = self.alpha * self.h
        if self.skew or self.norm_S == 0.0:
            log_psi = u + math.log(self.h)
            dpsi = np.ones_like(u)
        else:
            z = self.norm_S * self.h * s
            log_psi = u + math.log(self.h) + _log_expm1_over(z)
            with np.errstate(divide="ignore", invalid="ignore"):
                dpsi = np.where(z > 1e-300, z / -np.expm1(-np.maximum(z, 1e-300)), 1.0)
        a1 = -s * lg + log_c3
        a2 = math.log(self.chi1) + ah * s
        log_D = np.logaddexp(a1, a2)
        r = log_psi + log_D - math.log(self.sigma_m)
        with np.errstate(invalid="ignore"):
            w3 = np.where(np.isneginf(a1), 0.0, np.exp(a1 - log_D))
            w1 = np.exp(a2 - log_D)
        dr = dpsi + s * (w3 * (-lg) + w1 * ah)
        return r, dr

    def _solve(self, log_c3: np.ndarray) -> np.ndarray:
        r"""Solve ``r(u) = 0`` elementwise; return :math:`s = e^u`.

        Bracket (proved): :math:`s_{hi} = \sigma_m/(h(\chi_1+\chi_3))` has :math:`r\ge0` because
        the left side is :math:`\ge sh` and the denominator :math:`\ge\chi_1+\chi_3`;
        :math:`s_{lo} = s_{hi}e^{-r(s_{hi})}` has :math:`r\le0` because the left side is convex
        with value 0 at 0 (so :math:`\le s\,\mathrm{lhs}(s_{hi})/s_{hi}` on
        :math:`[0,s_{hi}]`) and the denominator is increasing. Newton steps in
        :math:`u = \ln s`, replaced by bisection whenever they leave the bracket.
        """
        u_hi = (math.log(self.sigma_m) - math.log(self.h)
                - np.logaddexp(math.log(self.chi1), log_c3))
        r_hi, _ = self._residual(u_hi, log_c3)
        u_lo = u_hi - r_hi
        u = u_lo.copy()
        for _ in range(200):
            r, dr = self._residual(u, log_c3)
            u_hi = np.where(r >= 0, u, u_hi)
            u_lo = np.where(r <= 0, u, u_lo)
            u_new = u - r / dr
            out = ~((u_new > u_lo) & (u_new < u_hi))
            u_new = np.where(out, 0.5 * (u_lo + u_hi), u_new)
            tol = 1e-15 * np.maximum(1.0, np.abs(u))
            done = (np.abs(u_new - u) <= tol) | (u_hi - u_lo <= tol) | (r == 0)
            u = np.where(r == 0, u, u_new)
            if np.all(done):
                break
        return np.exp(u)

    def s(self, k: Any) -> np.ndarray:
        r"""Theorem 3's :math:`s(k,h)` (Corollary 4's when ``skew``), elementwise in ``k``.

        Vectorised safeguarded Newton/bisection in :math:`\ln s` on the proved bracket of
        :meth:`_solve`, to about 1e-15 relative. Zero when the bound is not ``applicable``.
        """
        karr = self._as_steps(k)
        if not self.applicable:
            return np.zeros(karr.shape)
        return self._solve(np.atleast_1d(self._log_chi3(karr))).reshape(karr.shape)

    @cached_property
    def s_star(self) -> float | None:
        r""":math:`s^*(h)` of Theorem 3 (eq. (chiii)): :math:`\chi_3\to\chi_2`; ``None`` when
        :math:`x\ge1` (then :math:`s(k,h)\to0`) or when the bound is not applicable."""
        if not self.applicable or self.log_x >= 0:
            return None
        log_c2 = math.log(self._c) - math.log(-math.expm1(self.log_x))
        return float(self._solve(np.array([log_c2]))[0])

    @property
    def s_limit(self) -> float:
        r""":math:`\lim_{k\to\infty}s(k,h)`: :math:`s^*(h)` if :math:`x<1`, else 0."""
        return self.s_star if self.s_star is not None else 0.0

    def tau_d(self, k: Any) -> np.ndarray:
        r"""Theorem 4's :math:`\tau_d(k,h) = h\,s(k,h)` (the equations coincide under
        :math:`\tau = sh`)."""
        return self.h * self.s(k)

    @property
    def tau_d_star(self) -> float | None:
        r"""Theorem 4's :math:`\tau_d^*(h) = h\,s^*(h)`, or ``None`` when :math:`s^*` is."""
        return None if self.s_star is None else self.h * self.s_star

    # ---- construction -------------------------------------------------------------------------
    @classmethod
    def from_system(cls, S: np.ndarray, Hd: np.ndarray, h: float, mu: float,
                    envelope: ExponentialEnvelope, eta_tilde0_norm: float,
                    beta: TransientConstant | None = None, *,
                    corollary4: bool | None = None) -> InterEventBound:
        r"""Build the bound from the leader matrix ``S``, effective ``Hd``, ``h``, ``mu``.

        :math:`F = I_N\otimes E - \mu H_d\otimes\Phi`, :math:`G = \mu H_d\otimes\Phi` (``np.kron``,
        exact ZOH), :math:`\beta,\gamma` from :func:`transient_constant` unless ``beta`` is given.
        ``corollary4``: ``None`` (default) uses Corollary 4 iff
        :math:`\|S+S^T\|\le10^{-12}\|S\|` (covers :math:`S = 0`); ``False`` always uses
        Theorem 3's :math:`(e^{\|S\|sh}-1)/\|S\|`; ``True`` forces :math:`sh`, which the proof
        allows whenever :math:`\|e^{St}\|\le1` for :math:`t\ge0`, i.e.
        :math:`\lambda_{max}(S+S^T)\le0` (checked to :math:`10^{-12}\|S\|`, else ``SpecError``).
        """
        S = as_matrix(S, name="S", square=True)
        Hd = as_matrix(Hd, name="Hd", square=True)
        for name, v in (("h", h), ("mu", mu)):
            if not (math.isfinite(v) and v > 0):
                raise SpecError(f"must be a finite number > 0, got {v!r}", field=name)
        if not (math.isfinite(eta_tilde0_norm) and eta_tilde0_norm >= 0):
            raise SpecError(f"must be a finite number >= 0, got {eta_tilde0_norm!r}",
                            field="eta_tilde0_norm")
        if not (envelope.sigma_m > 0 and envelope.sigma_M >= envelope.sigma_m
                and envelope.alpha >= 0):
            raise SpecError("needs 0 < sigma_m <= sigma_M and alpha >= 0, got "
                            f"{envelope!r}", field="envelope")
        N = Hd.shape[0]
        E, Phi = zoh(S, h)
        F = np.kron(np.eye(N), E) - mu * np.kron(Hd, Phi)
        G = mu * np.kron(Hd, Phi)
        norm_S = float(np.linalg.norm(S, 2))
        sym = S + S.T
        if corollary4 is None:
            skew = float(np.linalg.norm(sym, 2)) <= _SKEW_RTOL * norm_S
        elif corollary4:
            lmax = float(np.linalg.eigvalsh(sym).max())
            if lmax > _SKEW_RTOL * norm_S:
                raise SpecError(f"Corollary 4 needs ||e^(St)|| <= 1, i.e. S + S^T <= 0, but "
                                f"lambda_max(S + S^T) = {lmax:.3g}", field="corollary4")
            skew = True
        else:
            skew = False
        if beta is None:
            beta = transient_constant(F)
        else:
            rho = float(np.max(np.abs(np.linalg.eigvals(F))))
            if beta.gamma < rho * (1 - 1e-9) and math.isfinite(beta.value):
                raise SpecError(f"gamma = {beta.gamma!r} < rho(F) = {rho!r}: this beta was "
                                "computed for another F", field="beta")
        norm_H = float(np.linalg.norm(Hd, 2))
        norm_G = float(np.linalg.norm(G, 2))
        sigma_M = float(envelope.sigma_M)
        chi1 = mu * norm_H * math.sqrt(N) * sigma_M
        g = float(beta.gamma)
        if g > 0 and math.isfinite(beta.value):
            L = math.log(g) + envelope.alpha * h
            c = chi1 * beta.value * norm_G * math.exp(envelope.alpha * h)
            chi2 = c / -math.expm1(L) if L != 0 else math.inf
        else:
            chi2 = math.inf
        return cls(gamma=g, beta=float(beta.value), norm_G=norm_G, norm_H=norm_H,
                   norm_S=norm_S, chi1=chi1, chi2=chi2, sigma_m=float(envelope.sigma_m),
                   sigma_M=sigma_M, alpha=float(envelope.alpha), h=float(h), mu=float(mu),
                   N=N, eta_tilde0_norm=float(eta_tilde0_norm), skew=bool(skew),
                   valid_until=float(envelope.valid_until), beta_info=beta)


# --------------------------------------------------------------------------------------------
# Checking measured inter-event steps against Theorem 3
# --------------------------------------------------------------------------------------------

@dataclass
class BoundCheck:
    r"""Result of :func:`check_inter_event_steps`.

    ``violations`` counts intervals with NOT :math:`s^i_l > s(k_{l+1},h)` among ``checked``;
    ``min_margin`` is :math:`\min(s^i_l - s(k_{l+1},h))` (``inf`` if nothing was checked);
    ``skipped`` counts intervals ending after the envelope's ``valid_until``;
    ``first_violation`` is the earliest (by ``k``) violating interval as a dict
    ``{follower, l, k, s, bound}`` or ``None``.
    """

    violations: int
    checked: int
    min_margin: float
    per_follower: list[dict[str, Any]]
    first_violation: dict[str, Any] | None
    skipped: int = 0
    applicable: bool = True


def check_inter_event_steps(event_steps: Sequence[np.ndarray], bound: InterEventBound, *,
                            late_fraction: float = 0.9,
                            horizon: int | None = None) -> BoundCheck:
    r"""Compare measured inter-event steps with Theorem 3's bound :math:`s(k,h)`.

    ``event_steps[i]`` is the strictly increasing integer array of the steps at which follower
    ``i + 1`` fired, **including step 0** (the :math:`t_0` event). Each consecutive pair
    :math:`(k_l, k_{l+1})` gives :math:`s^i_l = k_{l+1} - k_l`, compared with
    :math:`s(k_{l+1}, h)` (``k`` is the step of the event that ends the interval); a violation is
    NOT :math:`s^i_l > s(k_{l+1},h)`. All intervals are evaluated in one vectorised call.

    ``per_follower[i]`` has ``follower``, ``events``, ``intervals``, ``min_step``,
    ``mean_step``, ``max_step``, ``violations``, ``min_margin``, and, for the intervals ending at
    or after ``late_fraction * horizon`` (``horizon`` defaults to the last event step of all
    followers), ``late_min_step`` (or ``None``), ``s_star`` and ``late_minus_s_star``
    (``late_min_step - s_star``, ``None`` if either is ``None``).
    """
    if len(event_steps) != bound.N:
        raise DimensionError(f"has {len(event_steps)} followers but the bound has N = {bound.N}",
                             field="event_steps")
    arrs: list[np.ndarray] = []
    for i, ev in enumerate(event_steps):
        a = np.asarray(ev)
        if a.ndim != 1 or a.size == 0:
            raise DimensionError(f"must be a non-empty 1-D array, got shape {a.shape}",
                                 field=f"event_steps[{i}]")
        if not np.all(np.isfinite(a)) or not np.all(a == np.round(a)):
            raise SpecError("must hold integer steps", field=f"event_steps[{i}]")
        a = a.astype(np.int64)
        if a[0] != 0:
            raise SpecError(f"must start with step 0 (the t0 event), starts with {a[0]}",
                            field=f"event_steps[{i}]")
        if np.any(np.diff(a) <= 0):
            raise SpecError("must be strictly increasing", field=f"event_steps[{i}]")
        arrs.append(a)

    ends = np.concatenate([a[1:] for a in arrs])
    steps = np.concatenate([np.diff(a) for a in arrs])
    who = np.concatenate([np.full(a.size - 1, i + 1) for i, a in enumerate(arrs)])
    ell = np.concatenate([np.arange(a.size - 1) for a in arrs])
    valid = ends * bound.h <= bound.valid_until
    sb = np.zeros(ends.shape)
    if valid.any():
        sb[valid] = bound.s(ends[valid])
    margin = steps - sb
    viol = valid & ~(steps > sb)
    hz = int(max(a[-1] for a in arrs)) if horizon is None else int(horizon)
    late = valid & (ends >= late_fraction * hz)
    s_star = bound.s_star

    per: list[dict[str, Any]] = []
    for i, a in enumerate(arrs):
        m = who == i + 1
        mv = m & valid
        ml = m & late
        st = steps[m]
        late_min = int(steps[ml].min()) if ml.any() else None
        per.append({
            "follower": i + 1,
            "events": int(a.size),
            "intervals": int(st.size),
            "min_step": int(st.min()) if st.size else None,
            "mean_step": float(st.mean()) if st.size else None,
            "max_step": int(st.max()) if st.size else None,
            "violations": int(viol[m].sum()),
            "min_margin": float(margin[mv].min()) if mv.any() else math.inf,
            "late_min_step": late_min,
            "s_star": s_star,
            "late_minus_s_star": (late_min - s_star
                                  if late_min is not None and s_star is not None else None),
        })

    first = None
    if viol.any():
        iv = np.flatnonzero(viol)
        j = iv[np.lexsort((who[iv], ends[iv]))[0]]
        first = {"follower": int(who[j]), "l": int(ell[j]), "k": int(ends[j]),
                 "s": int(steps[j]), "bound": float(sb[j])}
    return BoundCheck(
        violations=int(viol.sum()),
        checked=int(valid.sum()),
        min_margin=float(margin[valid].min()) if valid.any() else math.inf,
        per_follower=per,
        first_violation=first,
        skipped=int((~valid).sum()),
        applicable=bound.applicable,
    )
