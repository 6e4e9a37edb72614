"""Shared pieces of the theory tests: the paper's Example 3, F(mu) built by brute force, an
exponential envelope, and Example 3's transient constant (computed once per session)."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np

from etswarm.protocol.discretize import zoh
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.theory.transient import TransientConstant, transient_constant
from etswarm.protocol.triggers import ExponentialEnvelope

LIBRARY = Path(__file__).resolve().parents[2] / "scenarios" / "library"
S3 = np.array([[0.0, 1.0], [-1.0, 0.0]])
H3 = np.array([[2, 0, 0, -1], [-1, 3, -1, 0], [0, -1, 2, -1], [0, -1, -1, 2]], dtype=float)
MU3, H3_STEP = 1.5, 1e-3


def build_F(S: np.ndarray, Hd: np.ndarray, h: float, mu: float) -> np.ndarray:
    """Eq. (10): F(mu) = I_N (x) e^{Sh} - mu Hd (x) int_0^h e^{S tau} d tau, by brute force."""
    E, Phi = zoh(S, h)
    return np.kron(np.eye(Hd.shape[0]), E) - mu * np.kron(Hd, Phi)


@cache
def example3_transient() -> TransientConstant:
    return transient_constant(build_F(S3, H3, H3_STEP, MU3))


def env(sigma_m: float, sigma_M: float, alpha: float) -> ExponentialEnvelope:
    return ExponentialEnvelope(sigma_m, sigma_M, alpha, math.inf, "test")


def direct_bound(gamma: float, alpha: float, h: float, **kw: float) -> InterEventBound:
    """An :class:`InterEventBound` from chosen constants (chi1, chi2 consistent with them)."""
    base = dict(beta=1.2, norm_G=0.05, norm_H=2.0, norm_S=0.0, sigma_m=0.5, sigma_M=1.0,
                mu=1.0, N=4, eta_tilde0_norm=1.5, skew=True)
    base.update(kw)
    chi1 = base["mu"] * base["norm_H"] * math.sqrt(base["N"]) * base["sigma_M"]
    L = math.log(gamma) + alpha * h
    c = chi1 * base["beta"] * base["norm_G"] * math.exp(alpha * h)
    chi2 = c / -math.expm1(L) if L != 0 else math.inf
    return InterEventBound(gamma=gamma, alpha=alpha, h=h, chi1=chi1, chi2=chi2, **base)
