r"""Theorem 3's constants of a large graph from the block structure of :math:`F` (no dense
:math:`Nn\times Nn` matrix).

With :math:`H_d = V\Lambda V^{-1}` (eigenvalues :math:`\lambda_1..\lambda_N`),

.. math:: (V^{-1}\otimes I_n)\,F\,(V\otimes I_n) = I_N\otimes E - \mu\Lambda\otimes\Phi
          = \mathrm{blkdiag}_j(B_j), \qquad B_j = E - \mu\lambda_j\Phi ,

and the same holds with a Schur form of :math:`H_d` (block triangular instead of diagonal), so

- :math:`\gamma = \rho(F) = \max_j\rho(B_j)` over the distinct eigenvalues of :math:`H_d`
  (exact; the eigenvalues come from :class:`~etswarm.protocol.spectra.Spectra`, whose cost is
  that of the largest strongly connected block of the graph);
- with :math:`B_j = W_jD_jW_j^{-1}` and :math:`X = (V\otimes I)\,\mathrm{blkdiag}(W_j/\|W_j\|)`,
  (any column scaling of :math:`V` is as valid: the smaller of unit and balanced columns),
  :math:`F = XDX^{-1}` and :math:`\|F^k\|_2\le\kappa_2(X)\gamma^k`, hence the **similarity
  bound** :math:`\beta\le\kappa_2(V)\max_j\kappa_2(W_j)` (an upper bound of the sup, so
  Theorem 3 stays valid with it: a larger :math:`\beta` only lowers :math:`s(k,h)`). It needs
  :math:`V`: one dense :math:`N\times N` eigen-decomposition (:math:`O(N^3)`, reused from the
  spectra when the graph is one strongly connected block; norms by Lanczos); when
  that does not fit :data:`BETA_SECONDS_MAX` / :data:`BETA_BYTES_MAX`, or :math:`V` is not
  numerically invertible (:math:`\kappa_2(V) > 10^7`, e.g. a repeated, defective eigenvalue of
  a tree with equal weights), :math:`\beta` is not computed (``inf``, the bound is vacuous) and
  ``method`` says why and what it would have cost;
- :math:`\|G\|_2 = \mu\|H_d\|_2\|\Phi\|_2` (singular values of a Kronecker product multiply) and
  :math:`\|H_d\|_2` by Lanczos on the sparse :math:`H_d^TH_d` (to rounding).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from etswarm.protocol import budget
from etswarm.protocol.spectra import Spectra
from etswarm.protocol.theory.transient import TransientConstant

__all__ = ["StructuredConstants", "structured_constants", "beta_is_upper_bound", "SIMILARITY",
           "kappa_eigenvectors", "block_radii", "sparse_norm2",
           "similarity_cost", "BETA_SECONDS_MAX", "BETA_BYTES_MAX", "MAX_COND_V"]

#: the similarity bound is computed when its estimated cost is at most this (seconds, bytes);
#: an estimate from N, so the result is the same on every machine
BETA_SECONDS_MAX = 20.0
BETA_BYTES_MAX = 2e9
#: above this kappa_2(V), H_d counts as numerically not diagonalisable
MAX_COND_V = 1e7
#: the name of the similarity bound in ``TransientConstant.method``
SIMILARITY = "similarity bound"


@dataclass(frozen=True)
class StructuredConstants:
    """``gamma``, ``beta`` (a :class:`TransientConstant`, ``value`` an upper bound or inf),
    ``norm_H`` :math:`=\\|H_d\\|_2` and ``norm_G`` :math:`=\\|G\\|_2`."""

    gamma: float
    beta: TransientConstant
    norm_H: float   # noqa: N815
    norm_G: float   # noqa: N815


def beta_is_upper_bound(bound: Any) -> bool:
    """True when an :class:`~etswarm.protocol.theory.bounds.InterEventBound`'s finite beta is
    the similarity bound (an upper bound of the sup), not the scanned sup itself."""
    info = bound.beta_info
    return bool(info is not None and math.isfinite(bound.beta) and SIMILARITY in info.method)


def similarity_cost(N: int) -> tuple[float, float]:
    """Estimated (seconds, bytes) of the similarity bound's eigenvectors and SVD."""
    c = budget.similarity_bound(N)
    return c.seconds, c.bytes


def block_radii(E: np.ndarray, Phi: np.ndarray, mu: float, lam: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    r""":math:`\rho(B_j)` and :math:`\kappa_2(W_j)` (unit eigenvectors) of
    :math:`B_j = E - \mu\lambda_j\Phi` for each ``lam[j]`` (batched n×n problems)."""
    B = E[None].astype(complex) - mu * lam[:, None, None] * Phi[None]
    w, W = np.linalg.eig(B)
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(W)
    return np.abs(w).max(axis=1), np.where(np.isfinite(cond), cond, math.inf)


def sparse_norm2(M: Any) -> float:
    r""":math:`\|M\|_2` of a sparse matrix: :math:`\sqrt{\lambda_{max}(M^TM)}` by Lanczos
    (``eigsh``, a fixed start vector, converged to rounding); dense for small ``M``."""
    from scipy.sparse.linalg import eigsh

    n = M.shape[0]
    if n <= 8:
        return float(np.linalg.norm(M.toarray(), 2))
    gram = (M.T @ M).tocsr()
    top = eigsh(gram, k=1, which="LA", tol=0.0, v0=np.ones(n), return_eigenvectors=False)
    return math.sqrt(max(float(top[0]), 0.0))


def _dense_norm2(M: np.ndarray) -> float:
    r""":math:`\|M\|_2` by Lanczos on :math:`M^*M` (matrix-vector products only, no SVD),
    plus the residual :math:`\|M^*Mx - \theta x\|` of the converged Ritz pair (an eigenvalue
    lies within it), so the result is not below the computed norm; an SVD for small ``M``."""
    from scipy.sparse.linalg import LinearOperator, eigsh

    n = M.shape[0]
    if n <= 32:
        return float(np.linalg.norm(M, 2))
    Mh = M.conj().T
    op = LinearOperator((n, n), matvec=lambda x: Mh @ (M @ x), dtype=complex)
    theta, x = eigsh(op, k=1, which="LA", tol=1e-10, v0=np.ones(n, complex))
    x = x[:, 0]
    r = float(np.linalg.norm(Mh @ (M @ x) - theta[0] * x))
    return math.sqrt(max(float(theta[0]), 0.0) + r)


def kappa_eigenvectors(spectra: Spectra, Hd_sparse: Any) -> tuple[float, str]:
    r""":math:`\kappa_2(V) = \|V\|_2\|V^{-1}\|_2` for eigenvectors of :math:`H_d`, the smaller
    of unit-norm columns and columns scaled by :math:`d_i = (\|w_i\|/\|x_i\|)^{1/2}`
    (:math:`w_i` the rows of :math:`V^{-1}`; any scaling is a valid similarity): LAPACK's
    ``(w, vl, vr)`` reused from the spectra when the graph is one strongly connected block
    (else computed once), :math:`V^{-1}` from the left eigenvectors
    (:math:`y_i^*/(y_i^*x_i)`, simple eigenvalues) or an inverse, the 2-norms by Lanczos."""
    from scipy.linalg import eig

    dec = spectra.decomposition
    how = "eigenvectors reused from Theorem 1's spectra"
    if dec is None:
        dec = eig(Hd_sparse.toarray(), left=True, right=True)
        how = "eigenvectors computed"
    _, vl, vr = dec
    n = vr.shape[0]
    dots = np.einsum("ij,ij->j", vl.conj(), vr)
    z = np.cos(np.arange(n)) + 1j * np.sin(0.5 * np.arange(n))
    Winv = None
    if int(spectra.mult_H.max()) == 1 and np.all(np.abs(dots) > 0):
        Winv = (vl.conj() / dots[None, :]).T
        if not np.linalg.norm(Winv @ (vr @ z) - z) <= 1e-8 * np.linalg.norm(z):
            Winv = None
    if Winv is None:
        try:
            Winv = np.linalg.inv(vr)
        except np.linalg.LinAlgError:
            return math.inf, how + "; V is singular"
        how += "; V inverted"
    with np.errstate(all="ignore"):        # a nearly singular V: an overflow is an inf kappa
        unit = _dense_norm2(vr) * _dense_norm2(Winv)
        # any column scaling VD is as valid; D balancing ||x_i d_i|| = ||w_i / d_i|| (the rows
        # of V^-1) is often 2-3 times better on random digraphs: keep the smaller
        d = np.sqrt(np.linalg.norm(Winv, axis=1) / np.linalg.norm(vr, axis=0))
        balanced = _dense_norm2(vr * d[None, :]) * _dense_norm2(Winv / d[:, None]) \
            if np.all(np.isfinite(d) & (d > 0)) else math.inf
    kappa = min(unit, balanced)
    how += "; columns balanced" if balanced < unit else "; unit columns"
    return (kappa if math.isfinite(kappa) else math.inf), how


def structured_constants(spectra: Spectra, Hd_sparse: Any, E: np.ndarray, Phi: np.ndarray,
                         mu: float) -> StructuredConstants:
    """Theorem 3's :math:`\\gamma`, :math:`\\beta`, :math:`\\|H_d\\|`, :math:`\\|G\\|` from the
    block structure (module docstring); ``Hd_sparse`` is :math:`H_d` as ``scipy.sparse``."""
    N = Hd_sparse.shape[0]
    rho, kappa_W = block_radii(E, Phi, mu, spectra.lam_H)
    gamma = float(rho.max())
    norm_H = sparse_norm2(Hd_sparse)
    norm_G = mu * norm_H * float(np.linalg.norm(Phi, 2))
    head = (f"gamma = max_j rho(E - mu lambda_j Phi) over the {spectra.lam_H.shape[0]} distinct "
            f"eigenvalues of H_d (exact: spec F is their union)")
    if gamma >= 1:
        return StructuredConstants(gamma, TransientConstant(
            math.inf, gamma, f"not computed: gamma = rho(F) = {gamma!r} >= 1 (F is not Schur)",
            0, False, None), norm_H, norm_G)
    sec, byt = similarity_cost(N)
    cost = f"O(N^3) for N = {N}: about {sec:.3g} s and {byt / 1e9:.3g} GB"
    if sec > BETA_SECONDS_MAX or byt > BETA_BYTES_MAX:
        return StructuredConstants(gamma, TransientConstant(
            math.inf, gamma, f"{head}; beta not computed: the similarity bound kappa(V) max_j "
            f"kappa(W_j) needs the eigenvectors V of H_d, {cost}, more than the "
            f"{BETA_SECONDS_MAX:g} s / {BETA_BYTES_MAX / 1e9:g} GB allowed (the bound is vacuous)",
            0, False, None), norm_H, norm_G)
    kappa_V, how = kappa_eigenvectors(spectra, Hd_sparse)
    kW = float(kappa_W.max())
    if not (kappa_V <= MAX_COND_V and math.isfinite(kW)):
        return StructuredConstants(gamma, TransientConstant(
            math.inf, gamma, f"{head}; beta not computed: kappa_2(V) = {kappa_V:.3g} > "
            f"{MAX_COND_V:g} (H_d not numerically diagonalisable, e.g. a repeated eigenvalue) "
            f"or a block B_j defective (max kappa(W_j) = {kW:.3g}); the bound is vacuous",
            0, False, None), norm_H, norm_G)
    value = max(1.0, kappa_V * kW)
    method = (f"{head}; beta <= kappa_2(V) max_j kappa_2(W_j) = {kappa_V:.6g} x {kW:.6g} "
              f"({SIMILARITY}, an upper bound of sup_k ||F^k||/gamma^k; {how}; cost {cost})")
    return StructuredConstants(gamma, TransientConstant(value, gamma, method, 0, False, value),
                               norm_H, norm_G)
