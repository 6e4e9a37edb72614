r"""Eigenvalues that survive repeated eigenvalues and Jordan blocks.

Theorem 1 depends on the spectra :math:`\lambda_i(H)` and :math:`\lambda_q(S)` only. A plain
``eigvals`` is not good enough for the matrices this project meets most: a chain graph gives
:math:`H` with one eigenvalue 1 in a single Jordan block of size :math:`N`, which LAPACK returns
spread on a circle of radius :math:`\approx (\varepsilon\|H\|)^{1/N}` (0.03 for :math:`N = 10`),
enough to invent a graph phase :math:`\theta_i \ne 0` and change the feasible sampling periods.

:func:`robust_eigenvalues` therefore

1. splits the matrix into its strongly connected blocks (of the sparsity digraph): under the
   topological order of the condensation the matrix is block triangular, so its spectrum is the
   union of the diagonal blocks' spectra — exact for every triangular structure (chains, trees,
   DAGs, integrator chains in ``S``), with no rounding at all for 1×1 blocks;
2. within a block, merges computed eigenvalues that are closer than their first-order error
   bounds :math:`\kappa(\lambda)\,\varepsilon\,\|A\|` (:math:`\kappa` = the eigenvalue condition
   number from left and right eigenvectors): such eigenvalues are indistinguishable in floating
   point, and the mean of the cluster is accurate to :math:`O(\varepsilon)` (it is a trace);
3. sets real or imaginary parts below their error bound to exactly zero, so that the partition
   :math:`\mathcal Q_1..\mathcal Q_4` of the paper (eq. (5)) is decided correctly.

The matrix may be dense or ``scipy.sparse`` (a large graph's :math:`H`): the blocks are found on
the sparsity pattern and only they are made dense, so the cost is that of the largest strongly
connected block, not of :math:`N`. Blocks larger than :data:`LARGE_BLOCK` take two shortcuts that
are exact in exact arithmetic: a simple eigenvalue's projector norm is
:math:`\|x\|\|y\|/|y^*x|` (its rank-one 2-norm) instead of an SVD, and the scale
:math:`\|B\|_2` of the error bounds is replaced by its upper bound
:math:`\min(\|B\|_F, \sqrt{\|B\|_1\|B\|_\infty})` (thresholds a little wider).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.linalg import eig
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from etswarm.protocol.errors import SpecError

__all__ = ["robust_eigenvalues", "Spectra", "EIG_SAFETY", "MAX_MERGE", "LARGE_BLOCK"]

#: multiple of the first-order error bound within which computed eigenvalues are merged
EIG_SAFETY = 16.0
#: eigenvalues farther apart than this (relative to the norm) are never merged
MAX_MERGE = 1e-4
_EPS = np.finfo(float).eps
#: blocks above this size take the O(b^3) shortcuts of the module docstring
LARGE_BLOCK = 64


def _union_find(n: int, edges: np.ndarray) -> np.ndarray:
    parent = np.arange(n)

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return int(a)

    for a, b in edges:
        ra, rb = find(int(a)), find(int(b))
        if ra != rb:
            parent[rb] = ra
    return np.array([find(i) for i in range(n)])


def _block_eigenvalues(B: np.ndarray, keep: list[Any] | None = None) -> np.ndarray:
    if B.shape[0] == 1:
        return B[0].astype(complex)
    w, vl, vr = eig(B, left=True, right=True)
    if keep is not None:
        keep.append((w, vl, vr))
    n = w.shape[0]
    large = n > LARGE_BLOCK
    if large:
        norm = min(float(np.linalg.norm(B)), math.sqrt(float(np.abs(B).sum(axis=0).max())
                                                       * float(np.abs(B).sum(axis=1).max())))
    else:
        norm = float(np.linalg.norm(B, 2))
    scale = max(norm, np.finfo(float).tiny)
    dist = np.abs(w[:, None] - w[None, :])
    # (a) numerically equal eigenvalues (semisimple repeats come out equal to rounding); their
    #     individual condition numbers are meaningless, use the group's spectral projector
    groups = _union_find(n, np.argwhere(np.triu(dist <= 1e3 * _EPS * scale, 1)))
    kappa = np.empty(n)
    gs, sizes = np.unique(groups, return_counts=True)
    if large:                      # simple eigenvalues: the rank-one projector's 2-norm
        single = np.isin(groups, gs[sizes == 1])
        dots = np.abs(np.einsum("ij,ij->j", vl[:, single].conj(), vr[:, single]))
        with np.errstate(divide="ignore"):
            kappa[single] = (np.linalg.norm(vl[:, single], axis=0)
                             * np.linalg.norm(vr[:, single], axis=0) / dots)
        kappa[single] = np.where(np.isfinite(kappa[single]), kappa[single], 1.0 / _EPS)
        gs = gs[sizes > 1]
    for g in gs:
        C = groups == g
        M = vl[:, C].conj().T @ vr[:, C]
        try:
            P = vr[:, C] @ np.linalg.solve(M, vl[:, C].conj().T)
            kappa[C] = np.linalg.norm(P, 2)
        except np.linalg.LinAlgError:
            kappa[C] = 1.0 / _EPS
        if not np.isfinite(kappa[C]).all():
            kappa[C] = 1.0 / _EPS
    # (b) eigenvalues closer than their first-order error bounds kappa*eps*|B| are one
    #     eigenvalue (a perturbed Jordan block spreads as eps^(1/m) with kappa ~ eps^(1/m - 1));
    #     never merge beyond MAX_MERGE*|B|
    err = np.minimum(EIG_SAFETY * kappa * _EPS * scale, MAX_MERGE * scale) + 4 * _EPS * scale
    roots = _union_find(n, np.argwhere(np.triu(dist <= err[:, None] + err[None, :], 1)))
    out = w.copy()
    cerr = err.copy()
    for r in np.unique(roots):
        members = roots == r
        out[members] = w[members].mean()
        cerr[members] = err[members].max()
    # (c) parts below their error bound are zero (decides Q1..Q4 of the paper)
    re = np.where(np.abs(out.real) <= cerr, 0.0, out.real)
    im = np.where(np.abs(out.imag) <= cerr, 0.0, out.imag)
    return re + 1j * im


def robust_eigenvalues(A: Any, *, keep: list[Any] | None = None) -> np.ndarray:
    """All eigenvalues of the real square matrix ``A`` (dense or ``scipy.sparse``) with
    multiplicity, sorted by (Re, Im).

    See the module docstring for the three steps. The result is exactly conjugate-symmetric.
    ``keep``: when ``A`` is one strongly connected block of more than one row, LAPACK's
    ``(w, vl, vr)`` of ``A`` itself is appended to it (for reuse, e.g. Theorem 3's
    similarity bound).
    """
    if hasattr(A, "tocsr"):
        C = csr_matrix(A, dtype=float)
        C.eliminate_zeros()
        n = C.shape[0]
        ncomp, labels = connected_components(C, directed=True, connection="strong")
        order = np.argsort(labels, kind="stable")
        bounds = np.searchsorted(labels[order], np.arange(ncomp + 1))
        P = C[order][:, order]
        diag = P.diagonal()
        sizes = np.diff(bounds)
        kept = keep if ncomp == 1 else None
        parts = [np.array([complex(diag[bounds[c]])]) if sizes[c] == 1 else
                 _block_eigenvalues(P[bounds[c]:bounds[c + 1], bounds[c]:bounds[c + 1]]
                                    .toarray(), kept) for c in range(ncomp)]
    else:
        A = np.asarray(A, dtype=float)
        n = A.shape[0]
        ncomp, labels = connected_components(csr_matrix(A != 0), directed=True,
                                             connection="strong")
        kept = keep if ncomp == 1 else None
        parts = [_block_eigenvalues(A[np.ix_(labels == c, labels == c)], kept)
                 for c in range(ncomp)]
    w = np.concatenate(parts) if parts else np.zeros(0, complex)
    assert w.shape[0] == n
    # enforce exact conjugate symmetry (real input): pair each Im>0 with its conjugate
    pos = w[w.imag > 0]
    w = np.concatenate([w[w.imag == 0], pos, pos.conj()])
    order = np.lexsort((w.imag, w.real))
    return w[order]


#: entries of H spanning more than this (largest / smallest) leave its small eigenvalues
#: below float64's rounding of the large ones
MAX_SPAN = 1e12


def _unresolved(H: Any, bad: np.ndarray) -> None:
    """Raise the precision error when eigenvalues ``bad`` (real part <= 0) are rounding: H's
    nonzero entries span more than :data:`MAX_SPAN` (a graph of Assumption 1 has none; its
    spanning tree is checked before)."""
    data = np.abs(H.data if hasattr(H, "data") and not isinstance(H, np.ndarray)
                  else np.asarray(H)).ravel()
    data = data[data > 0]
    if not data.size:
        return
    lo, hi = float(data.min()), float(data.max())
    if hi / lo > MAX_SPAN:
        raise SpecError(f"H's eigenvalues cannot be resolved in float64: its entries span "
                        f"{lo:g} .. {hi:g} ({hi / lo:.0e}, more than {MAX_SPAN:.0e}), so its "
                        f"small eigenvalues are lost to rounding (one came out as {bad[0]:.3g}); "
                        "give weights within a smaller range", field="graph")


@dataclass(frozen=True)
class Spectra:
    r"""Distinct eigenvalues of :math:`H` (or :math:`DH`) and :math:`S` with multiplicities.

    Everything Theorem 1 needs of the two matrices: by the Lemma of eq. (12) the eigenvalues of
    :math:`F(\mu)` are :math:`e^{\lambda_q h} - \mu\lambda_i\int_0^h e^{\lambda_q\tau}d\tau`.
    Only one of each conjugate pair of eigen-pairs :math:`(\lambda_i,\lambda_q)` and
    :math:`(\bar\lambda_i,\bar\lambda_q)` is needed (they give conjugate eigenvalues of
    :math:`F`); :attr:`pairs` lists the representatives as index pairs into ``lam_H``, ``lam_S``.
    """

    lam_H: np.ndarray
    mult_H: np.ndarray
    lam_S: np.ndarray
    mult_S: np.ndarray
    pairs: np.ndarray  # (P, 2) int: (index into lam_H, index into lam_S)
    #: LAPACK's (w, vl, vr) of H when it is one strongly connected block (``keep_vectors``)
    decomposition: tuple[np.ndarray, np.ndarray, np.ndarray] | None = field(
        default=None, compare=False, repr=False)

    def __repr__(self) -> str:
        return (f"Spectra(eig_H={int(self.mult_H.sum())} ({self.lam_H.size} distinct), "
                f"eig_S={int(self.mult_S.sum())} ({self.lam_S.size} distinct), "
                f"pairs={len(self.pairs)})")

    @classmethod
    def of(cls, S: np.ndarray, H: Any, *, keep_vectors: bool = False) -> Spectra:
        """The spectra of ``S`` and ``H`` (dense or ``scipy.sparse``; by
        :func:`robust_eigenvalues`), checked against Assumption 1 (every eigenvalue of ``H``
        in the open right half-plane); ``keep_vectors`` keeps :attr:`decomposition`."""
        keep: list[Any] = []
        lH, mH = np.unique(robust_eigenvalues(H, keep=keep if keep_vectors else None),
                           return_counts=True)
        lS, mS = np.unique(robust_eigenvalues(S), return_counts=True)
        if np.any(lH.real <= 0):
            _unresolved(H, lH[lH.real <= 0])
            raise SpecError("every eigenvalue of H must have a positive real part (Assumption 1); "
                            f"got {lH[lH.real <= 0]}", field="graph")
        pairs = [(i, q) for i, li in enumerate(lH) for q, lq in enumerate(lS)
                 if lq.imag > 0 or (lq.imag == 0 and li.imag >= 0)]
        return cls(lH, mH, lS, mS, np.array(pairs, dtype=np.int64).reshape(-1, 2),
                   keep[0] if keep else None)

    @property
    def eig_H(self) -> np.ndarray:
        """Every eigenvalue of ``H`` with multiplicity, sorted by (Re, Im): what
        :func:`robust_eigenvalues` returned."""
        return np.repeat(self.lam_H, self.mult_H)

    @property
    def pair_lam_H(self) -> np.ndarray:
        return self.lam_H[self.pairs[:, 0]]

    @property
    def pair_lam_S(self) -> np.ndarray:
        return self.lam_S[self.pairs[:, 1]]
