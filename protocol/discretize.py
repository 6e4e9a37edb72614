r"""Exact zero-order-hold discretisation of the leader and observer dynamics.

Between sampling instants :math:`t_k = kh` the observer input is held, so (paper, eq. (10))

.. math::
    \eta(t_{k+1}) = e^{Sh}\eta(t_k) + \Big(\int_0^h e^{S\tau}\,d\tau\Big) u(t_k).

Both matrices come from one exponential of the augmented matrix
:math:`\begin{bmatrix} S & I \\ 0 & 0\end{bmatrix} h`, whose upper blocks are
:math:`e^{Sh}` and :math:`\int_0^h e^{S\tau}d\tau` (Van Loan, 1978). This needs no inverse of
:math:`S`, so singular :math:`S` (integrators, :math:`\lambda_q = 0`) is exact.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from etswarm.protocol.errors import SpecError
from etswarm.protocol.validate import as_matrix

__all__ = ["zoh", "phi1"]


def zoh(S: object, h: float) -> tuple[np.ndarray, np.ndarray]:
    r"""Return ``(E, Phi)`` with :math:`E = e^{Sh}` and :math:`\Phi = \int_0^h e^{S\tau}d\tau`.

    Parameters
    ----------
    S
        The leader matrix, n×n.
    h
        The sampling period, finite and > 0.

    Returns
    -------
    E, Phi : ndarray
        The two n×n matrices of eq. (10), from one ``expm`` of the augmented matrix.
    """
    S = as_matrix(S, name="S", square=True)
    if not np.isfinite(h) or h <= 0:
        raise SpecError(f"sampling period must be a finite number > 0, got {h!r}", field="h")
    n = S.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = S * h
    M[:n, n:] = np.eye(n) * h
    with np.errstate(all="ignore"):
        X = expm(M)
    if not np.all(np.isfinite(X)):
        growth = float(np.max(np.linalg.eigvals(S).real)) * h
        raise SpecError(f"e^(Sh) overflows float64 (h * max Re lambda(S) = {growth:.3g} > 709); "
                        "choose a smaller h", field="h")
    return X[:n, :n].copy(), X[:n, n:].copy()


def phi1(z: np.ndarray) -> np.ndarray:
    r"""Elementwise :math:`\varphi_1(z) = (e^z - 1)/z`, :math:`\varphi_1(0) = 1`.

    Accurate to rounding for every complex ``z``, including :math:`|z| \ll 1`: the numerator is
    formed as :math:`\mathrm{expm1}(x)\cos y - 2\sin^2(y/2) + j e^x \sin y` for :math:`z = x + jy`,
    which has no cancellation. Then :math:`\int_0^h e^{\lambda\tau}d\tau = h\,\varphi_1(\lambda h)`.
    """
    z = np.asarray(z, dtype=complex)
    x, y = z.real, z.imag
    num = np.expm1(x) * np.cos(y) - 2.0 * np.sin(0.5 * y) ** 2 + 1j * np.exp(x) * np.sin(y)
    small = np.abs(z) < 1e-8
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(small, 1.0 + 0.5 * z + z * z / 6.0, num / np.where(small, 1.0, z))
    return out
