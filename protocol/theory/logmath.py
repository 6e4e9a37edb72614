"""A logarithm that Theorem 3's root solve (:mod:`.bounds`) needs without overflow."""

from __future__ import annotations

import numpy as np

__all__ = ["log_expm1_over"]


def log_expm1_over(z: np.ndarray) -> np.ndarray:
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
