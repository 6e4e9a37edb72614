r"""Brute-force references: :math:`F(\mu)` built explicitly with ``scipy.linalg.expm``.

These are deliberately naive (no closed form is used) and serve the tests and the benchmarks
as the ground truth for Theorem 1, the gain interval and the optimal gain.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from etswarm.protocol.discretize import zoh

__all__ = ["build_F", "spectral_radius", "brute_force_gain_interval", "brute_force_optimal_gain"]


def build_F(S: np.ndarray, H: np.ndarray, h: float, mu: float) -> np.ndarray:
    r"""Eq. (10): :math:`F(\mu) = I_N\otimes e^{Sh} - \mu H\otimes\int_0^h e^{S\tau}`."""
    E, Phi = zoh(S, h)
    N = H.shape[0]
    return np.kron(np.eye(N), E) - mu * np.kron(H, Phi)


def spectral_radius(S: np.ndarray, H: np.ndarray, h: float, mu: float) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(build_F(S, H, h, mu)))))


def brute_force_gain_interval(S: np.ndarray, H: np.ndarray, h: float, *, mu_max: float,
                              grid: int = 4000, xtol: float = 1e-13
                              ) -> tuple[float, float] | None:
    """The set {mu in (0, mu_max): rho(F(mu)) < 1} by a grid scan refined with brentq.

    Returns the (lo, hi) of the first sub-interval found (the set is an interval: it is an
    intersection of intervals), or ``None``.
    """
    E, Phi = zoh(S, h)
    N = H.shape[0]
    A = np.kron(np.eye(N), E)
    B = np.kron(H, Phi)

    def f(mu: float) -> float:
        return float(np.max(np.abs(np.linalg.eigvals(A - mu * B)))) - 1.0

    mus = np.linspace(0.0, mu_max, grid + 1)[1:]
    vals = np.array([f(m) for m in mus])
    inside = np.flatnonzero(vals < 0)
    if inside.size == 0:
        return None
    j0, j1 = inside[0], inside[-1]
    if j0 == 0:
        tiny = mus[0] * 1e-9
        lo = brentq(f, tiny, mus[0], xtol=xtol, rtol=1e-15) if f(tiny) > 0 else 0.0
    else:
        lo = brentq(f, mus[j0 - 1], mus[j0], xtol=xtol, rtol=1e-15)
    hi = mu_max if j1 == len(mus) - 1 else brentq(f, mus[j1], mus[j1 + 1], xtol=xtol,
                                                  rtol=1e-15)
    return float(lo), float(hi)


def brute_force_optimal_gain(S: np.ndarray, H: np.ndarray, h: float, lo: float, hi: float
                             ) -> tuple[float, float]:
    """argmin and min of rho(F(mu)) on [lo, hi] by bounded scalar minimisation (not exact)."""
    E, Phi = zoh(S, h)
    N = H.shape[0]
    A = np.kron(np.eye(N), E)
    B = np.kron(H, Phi)
    res = minimize_scalar(lambda m: float(np.max(np.abs(np.linalg.eigvals(A - m * B)))),
                          bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    return float(res.x), float(res.fun)
