r"""Spectral measures of :math:`DH` for Corollary 3: is its spectrum real, positive and simple,
and by how much (the objectives of :func:`~etswarm.protocol.theory.scaling.fisher_fuller_scaling`).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import scipy.linalg

from etswarm.protocol.validate import as_matrix

__all__ = ["REAL_TOL", "Objective", "spectral_separation", "spectral_robustness",
           "has_real_simple_spectrum", "relative_gap", "admissible_eig", "kappas", "score"]

Objective = Literal["separation", "robustness"]

#: An eigenvalue counts as real when ``|Im| <= REAL_TOL * max|lambda|``.
REAL_TOL = 1e-9


def relative_gap(lam: np.ndarray) -> float:
    """``min(diff(sorted lam)) / max|lam|`` for real ``lam`` (1.0 for one value)."""
    if lam.size == 1:
        return 1.0
    s = np.sort(lam)
    top = float(np.max(np.abs(s)))
    if top == 0.0:
        return 0.0
    return float(np.min(np.diff(s))) / top


def spectral_separation(eigenvalues: object) -> float:
    r"""Gaps of :math:`0 < \lambda_1 < \dots < \lambda_N`, zero included, over :math:`\lambda_N`.

    .. math:: s = \min(\lambda_1, \lambda_2 - \lambda_1, \dots, \lambda_N - \lambda_{N-1})
              / \lambda_N \in (0, 1/N],

    or ``-inf`` if an eigenvalue is not positive. Counting the distance to zero penalises a tiny
    eigenvalue (a tiny :math:`d_k`) as well as two close ones; :math:`s = 1/N` exactly for
    :math:`\{1, 2, \dots, N\}/N`. A large :math:`\lambda_1/\lambda_N` also widens the
    intersection in condition (IV) of Corollary 3, whose bounds scale as :math:`1/\lambda_i(DH)`.
    """
    lam = np.sort(np.asarray(eigenvalues, dtype=float).ravel())
    if lam.size == 0 or lam[0] <= 0.0:
        return -np.inf
    return float(np.min(np.diff(np.concatenate(([0.0], lam))))) / float(lam[-1])


def admissible_eig(M: np.ndarray, vectors: bool):
    """``(w, vl, vr)`` of ``M`` sorted by real part if real within tol and positive, else None."""
    if vectors:
        w, vl, vr = scipy.linalg.eig(M, left=True, right=True)
    else:
        w, vl, vr = np.linalg.eigvals(M), None, None
    scale = float(np.max(np.abs(w)))
    if scale == 0.0 or float(np.max(np.abs(w.imag))) > REAL_TOL * scale:
        return None
    order = np.argsort(w.real)
    if w.real[order[0]] <= 0.0:
        return None
    if vectors:
        return w.real[order], vl[:, order], vr[:, order]
    return w.real[order], None, None


def kappas(vl: np.ndarray, vr: np.ndarray) -> np.ndarray:
    """Eigenvalue condition numbers ``||x|| ||y|| / |y^H x|`` column by column."""
    cos = np.abs(np.sum(vl.conj() * vr, axis=0))
    cos /= np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0)
    with np.errstate(divide="ignore"):
        return 1.0 / cos


def robustness(lam: np.ndarray, kap: np.ndarray) -> float:
    r = lam[0] / kap[0]
    if lam.size > 1:
        r = min(r, float(np.min(np.diff(lam) / (kap[:-1] + kap[1:]))))
    return float(r / lam[-1])


def spectral_robustness(M: object) -> float:
    r"""Relative first-order distance from ``M`` to losing a real, positive, simple spectrum.

    With sorted eigenvalues :math:`0<\lambda_1<\dots<\lambda_N` and condition numbers
    :math:`\kappa_j = \|x_j\|\|y_j\|/|y_j^H x_j|`,

    .. math:: r = \min\Big(\frac{\lambda_1}{\kappa_1},
              \min_j \frac{\lambda_{j+1}-\lambda_j}{\kappa_j+\kappa_{j+1}}\Big)\Big/\lambda_N .

    Since :math:`|\delta\lambda_j| \le \kappa_j\|E\|_2 + O(\|E\|^2)`, a perturbation with
    :math:`\|E\|_2 < r\lambda_N` cannot (to first order) make two eigenvalues meet (the only
    way real eigenvalues of a real matrix leave the real axis) or one reach zero. ``-inf`` if
    the spectrum of ``M`` is not real and positive.
    """
    M = as_matrix(M, name="M", square=True)
    eig = admissible_eig(M, vectors=True)
    if eig is None:
        return -np.inf
    lam, vl, vr = eig
    return robustness(lam, kappas(vl, vr))


def has_real_simple_spectrum(M: object, tol: float = REAL_TOL) -> bool:
    """Whether every eigenvalue of square ``M`` is real and simple, relative to ``max|lambda|``.

    Real: ``|Im| <= tol * max|lambda|``. Simple: consecutive sorted real parts differ by more
    than ``tol * max|lambda|``. A 1x1 matrix is always simple; the zero matrix of order > 1
    never is. Positivity is not required.
    """
    M = as_matrix(M, name="M", square=True)
    if M.shape[0] == 1:
        return True
    w = np.linalg.eigvals(M)
    scale = float(np.max(np.abs(w)))
    if scale == 0.0 or float(np.max(np.abs(w.imag))) > tol * scale:
        return False
    return bool(np.min(np.diff(np.sort(w.real))) > tol * scale)


def score(M: np.ndarray, objective: Objective) -> tuple[float, np.ndarray] | None:
    """``(objective value, sorted eigenvalues)`` if ``M`` is admissible with a value > 0."""
    eig = admissible_eig(M, vectors=objective == "robustness")
    if eig is None:
        return None
    lam, vl, vr = eig
    if objective == "robustness":
        value = robustness(lam, kappas(vl, vr))
    else:
        value = spectral_separation(lam)
    if not (np.isfinite(value) and value > 0.0):
        return None
    return value, lam
