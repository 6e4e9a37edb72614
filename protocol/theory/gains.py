r"""The observer gain: spectral radius, the optimal gain, Properties 1 and 2.

Every eigenvalue of :math:`F(\mu)` has :math:`|z_{i,q}(\mu)|^2 = y_{i,q}(\mu) + 1 =
a(\mu - m)^2 + b` (see :mod:`etswarm.protocol.theory.sampling`), so

.. math:: \rho^2(F(\mu)) = \max_{i,q}\; a_{i,q}(\mu - m_{i,q})^2 + b_{i,q},

a maximum of convex parabolas: convex in :math:`\mu`. Its minimiser over :math:`\mu \ge 0`,
:math:`\mu^* = \arg\min_\mu\rho(F(\mu))`, is therefore either

* a vertex :math:`\mu = m_{p}` of one parabola that is the maximum there, or
* an intersection point of two parabolas, or
* the end :math:`\mu = 0`,

and evaluating :math:`\rho` at every such candidate gives :math:`\mu^*` exactly (to rounding).
Property 2 of the paper claims the optimum is always at an intersection point; that is false
when the optimum is a vertex (e.g. a single eigen-pair, where the minimum
:math:`e^{\mathrm{Re}(\lambda_q)h}|\sin\psi|` of Property 1 is attained) — :class:`OptimalGain`
reports which case occurs (``kind``) so the claim is checked, not assumed.

Property 1: :math:`\min_\mu\rho(F(\mu)) \ge \max_{i,q} e^{\mathrm{Re}(\lambda_q)h}
|\sin\psi_{i,q}(h)| = \max_{i,q}\sqrt{b_{i,q}}` (the max over pairs of each parabola's minimum).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etswarm.protocol.theory.sampling import PairGeometry

__all__ = ["OptimalGain", "optimal_gain", "rho_at", "property1_bound", "parabolas"]

_ENUMERATE_MAX_PAIRS = 24


def parabolas(geo: PairGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(a, m, b)`` with pairs at condition III as constants ``|e^{lambda h}|^2 = 1``."""
    z = geo.zero_map
    return (np.where(z, 0.0, geo.a), np.where(z, 0.0, geo.m), np.where(z, geo.e2, geo.b))


def rho_at(geo: PairGeometry, mu: np.ndarray | float) -> np.ndarray:
    r""":math:`\rho(F(\mu))` at every ``h`` of ``geo`` (``mu`` broadcasts against ``h``)."""
    a, m, b = parabolas(geo)
    mu = np.asarray(mu, dtype=float)[..., None]
    return np.sqrt(np.max(a * (mu - m) ** 2 + b, axis=-1))


def property1_bound(geo: PairGeometry) -> np.ndarray:
    r"""Property 1: :math:`\max_{i,q} e^{\mathrm{Re}(\lambda_q)h}|\sin\psi_{i,q}(h)|`."""
    return np.sqrt(np.max(parabolas(geo)[2], axis=-1))


@dataclass(frozen=True)
class OptimalGain:
    r""":math:`\mu^*`, :math:`\rho(F(\mu^*))` and where the optimum lies, per ``h``.

    ``kind``: ``"vertex"`` (one parabola's minimum), ``"intersection"`` (two or more distinct
    parabolas meet — Property 2's case) or ``"boundary"`` (:math:`\mu^* = 0`).
    """

    mu: np.ndarray
    rho: np.ndarray
    kind: np.ndarray


def _quadratic_roots(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real roots of ``A x^2 + B x + C = 0`` (NaN where none), stable, ``A`` may be 0."""
    with np.errstate(divide="ignore", invalid="ignore"):
        disc = B * B - 4 * A * C
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        qq = -0.5 * (B + np.where(B >= 0, sq, -sq))
        r1 = np.where(A != 0, qq / A, np.where(B != 0, -C / B, np.nan))
        r2 = np.where(qq != 0, C / qq, np.nan)
        r2 = np.where(A != 0, r2, np.nan)
    return r1, r2


def _candidates(a: np.ndarray, m: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Candidate minimisers (..., C): 0, the vertices, all pairwise intersections."""
    P = a.shape[-1]
    iu, ju = np.triu_indices(P, 1)
    ap, aq, mp, mq, bp, bq = a[..., iu], a[..., ju], m[..., iu], m[..., ju], b[..., iu], b[..., ju]
    r1, r2 = _quadratic_roots(ap - aq, -2 * (ap * mp - aq * mq),
                              ap * mp * mp - aq * mq * mq + bp - bq)
    zero = np.zeros(a.shape[:-1] + (1,))
    cands = np.concatenate([zero, m, r1, r2], axis=-1)
    return np.where(np.isfinite(cands) & (cands >= 0), cands, 0.0)


def _classify(a: np.ndarray, m: np.ndarray, b: np.ndarray, mu: np.ndarray, g: np.ndarray
              ) -> np.ndarray:
    y = a * (mu[..., None] - m) ** 2 + b
    active = y >= g[..., None] * (1 - 1e-9)

    def spread(x: np.ndarray) -> np.ndarray:
        hi = np.max(np.where(active, x, -np.inf), axis=-1)
        lo = np.min(np.where(active, x, np.inf), axis=-1)
        return (hi - lo) > 1e-9 * np.maximum(np.abs(hi), 1e-300)

    distinct = spread(a) | spread(m) | spread(b)
    return np.where(mu == 0, "boundary", np.where(distinct, "intersection", "vertex"))


def _minimise_one(a: np.ndarray, m: np.ndarray, b: np.ndarray) -> float:
    """Exact minimiser for one ``h`` with many pairs: golden section, then active-set candidates."""
    def g(x: np.ndarray) -> np.ndarray:
        return np.max(a * (x[..., None] - m) ** 2 + b, axis=-1)

    hi = max(float(np.max(np.where(a > 0, m, 0.0))), 0.0)
    lo = 0.0
    if hi == 0.0:
        return 0.0
    phi = (np.sqrt(5) - 1) / 2
    for _ in range(200):
        if hi - lo <= 1e-9 * max(hi, 1e-300):
            break
        x1, x2 = hi - phi * (hi - lo), lo + phi * (hi - lo)
        g1, g2 = g(np.array([x1, x2]))
        if g1 <= g2:
            hi = x2
        else:
            lo = x1
    xm = 0.5 * (lo + hi)
    gm = float(g(np.array(xm)))
    slope = float(np.max(2 * a * (np.abs(xm - m) + (hi - lo))))
    near = a * (xm - m) ** 2 + b >= gm - 4 * slope * (hi - lo) - 1e-12 * abs(gm)
    sub = _candidates(a[near], m[near], b[near])
    sub = sub[(sub >= lo - 2 * (hi - lo)) & (sub <= hi + 2 * (hi - lo))]
    cands = np.concatenate([[xm, 0.0], sub])
    vals = g(cands)
    return float(cands[int(np.argmin(vals))])


def optimal_gain(geo: PairGeometry) -> OptimalGain:
    r""":math:`\mu^* = \arg\min_{\mu\ge0}\rho(F(\mu))` exactly (minimax of parabolas), per ``h``.

    Parameters
    ----------
    geo
        :func:`~etswarm.protocol.theory.sampling.pair_geometry` at one or many ``h``.

    Returns
    -------
    OptimalGain
        ``mu`` (:math:`\mu^*`), ``rho`` (:math:`\rho(F(\mu^*))`) and ``kind`` (vertex,
        intersection — Property 2's case — or boundary), each of ``geo.h``'s shape.
    """
    a, m, b = parabolas(geo)
    shape = a.shape[:-1]
    P = a.shape[-1]
    if P <= _ENUMERATE_MAX_PAIRS:
        fa, fm, fb = a.reshape(-1, P), m.reshape(-1, P), b.reshape(-1, P)
        C = 1 + P + P * (P - 1)
        chunk = max(1, 4_000_000 // (C * P))
        out = np.empty(fa.shape[0])
        for s0 in range(0, fa.shape[0], chunk):
            sa, sm, sb = fa[s0:s0 + chunk], fm[s0:s0 + chunk], fb[s0:s0 + chunk]
            cands = _candidates(sa, sm, sb)                                    # (M, C)
            vals = np.max(sa[:, None, :] * (cands[..., None] - sm[:, None, :]) ** 2
                          + sb[:, None, :], axis=-1)                           # (M, C)
            out[s0:s0 + chunk] = cands[np.arange(cands.shape[0]), np.argmin(vals, axis=-1)]
        mu = out.reshape(shape)
    else:
        mu = np.empty(shape)
        for idx in np.ndindex(shape):
            mu[idx] = _minimise_one(a[idx], m[idx], b[idx])
    g = np.max(a * (mu[..., None] - m) ** 2 + b, axis=-1)
    return OptimalGain(mu, np.sqrt(g), _classify(a, m, b, mu, g))
