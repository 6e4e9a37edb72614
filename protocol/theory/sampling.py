r"""Non-pathological sampling: Theorem 1, Corollaries 1–3, vectorised over many ``h``.

The eigenvalues of :math:`F(\mu) = I_N\otimes e^{Sh} - \mu H\otimes\int_0^h e^{S\tau}d\tau` are
(Lemma 3, eq. (12))

.. math:: z_{i,q}(\mu) = e^{\lambda_q h} - \mu\,\lambda_i c_q, \qquad
          c_q = \int_0^h e^{\lambda_q\tau}d\tau = h\,\varphi_1(\lambda_q h).

With :math:`w = \lambda_i c_q` and :math:`\zeta = e^{\lambda_q h}/w`, :math:`z = w(\zeta - \mu)`:
the eigenvalue is inside the unit circle iff :math:`\mu` lies in the open disc of centre
:math:`\zeta` and radius :math:`1/|w|`. In the paper's notation (eqs. (6), (15),
(16)) :math:`|w| = |\lambda_i|\sqrt{U_q^2+V_q^2}/|\lambda_q|`,
:math:`\arg\zeta = -\psi_{i,q}(h)`, :math:`|\zeta| = e^{\mathrm{Re}(\lambda_q)h}/|w|`, so

.. math:: |z_{i,q}(\mu)|^2 = a(\mu - m)^2 + b,\quad a = \alpha_{i,q} = |w|^2,\quad
          m = \mathrm{Re}\,\zeta = -\beta_{i,q}/(2\alpha_{i,q}),\quad
          b = e^{2\mathrm{Re}(\lambda_q)h}\sin^2\psi_{i,q}(h),

and the roots of :math:`|z|^2 = 1` are :math:`\underline\mu_{i,q}, \bar\mu_{i,q} = m \mp
\sqrt{(1-b)/a}` — exactly (13). This form is what we compute: it has no
:math:`0\cdot\infty` at :math:`\lambda_q = 0` (:math:`\mathcal Q_4`, where the paper needs
limits), the smaller root is taken from the product of the roots
:math:`(e^{2\mathrm{Re}(\lambda_q)h}-1)/a` (exactly 0 on :math:`\mathcal Q_3\cup\mathcal Q_4`,
no cancellation), and condition III (:math:`U_q = V_q = 0`, i.e. :math:`w = 0`) is decided
before any angle is formed.

Theorem 1's conditions in this geometry, for each pair :math:`(i, q)`:

* (I) phase, :math:`q\in\mathcal Q_1\cup\mathcal Q_3`: :math:`\cos\psi_{i,q} > 0`
  :math:`\Leftrightarrow m > 0` (the disc's centre is to the right of 0);
* (II) magnitude, :math:`q\in\mathcal Q_1`: :math:`e^{2\mathrm{Re}(\lambda_q)h} <
  \csc^2\psi_{i,q}` :math:`\Leftrightarrow b < 1` (the disc meets the real axis);
* (III) non-zero spectral mapping, :math:`q\in\mathcal Q_3`:
  :math:`h \ne 2\kappa\pi/|\mathrm{Im}\lambda_q|` :math:`\Leftrightarrow w \ne 0`;
* (IV) the intervals :math:`(\underline\mu_{i,q},\bar\mu_{i,q})` of the pairs that pass I–III
  have a common point :math:`\mu > 0`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from etswarm.protocol.discretize import phi1
from etswarm.protocol.errors import SpecError
from etswarm.protocol.spectra import Spectra

__all__ = [
    "PairGeometry", "pair_geometry", "q_set", "feasible_mask", "gain_interval",
    "EigenPairReport", "SamplingReport", "analyze_sampling", "continuous_time_gain_limit",
    "sinusoidal_feasible_periods",
]

_EPS = np.finfo(float).eps


def q_set(lam: complex) -> int:
    """The paper's partition (5): 1 Re>0, 2 Re<0, 3 Re=0 & Im≠0, 4 λ=0."""
    if lam.real > 0:
        return 1
    if lam.real < 0:
        return 2
    return 3 if lam.imag != 0 else 4


@dataclass(frozen=True)
class PairGeometry:
    r"""Per eigen-pair quantities, arrays of shape ``h.shape + (P,)``.

    ``a, m, b`` give :math:`|z|^2 = a(\mu-m)^2 + b`; ``prod`` is the product of the roots of
    :math:`|z|^2 = 1`; ``lo, hi`` the roots (NaN where none); ``zero_map`` marks condition III
    violations (:math:`w = 0`).
    """

    h: np.ndarray
    a: np.ndarray
    m: np.ndarray
    b: np.ndarray
    e2: np.ndarray      # |e^{lambda_q h}|^2
    prod: np.ndarray
    disc: np.ndarray    # ((mu_hi - mu_lo)/2)^2 = (1 - b)/a
    lo: np.ndarray
    hi: np.ndarray
    zero_map: np.ndarray
    qset: np.ndarray    # (P,) 1..4

    def phase_ok(self) -> np.ndarray:
        """(I): ``True`` where it holds or does not apply (q in Q2, Q4)."""
        applies = (self.qset == 1) | (self.qset == 3)
        return ~applies | (self.m > 0) | self.zero_map

    def magnitude_ok(self) -> np.ndarray:
        """(II): ``True`` where it holds or does not apply (q not in Q1)."""
        return (self.qset != 1) | (self.disc > 0)

    def nonzero_ok(self) -> np.ndarray:
        """(III)."""
        return ~self.zero_map

    def pair_ok(self) -> np.ndarray:
        """Pair admits some :math:`\\mu > 0` (I–III for this pair)."""
        return self.nonzero_ok() & np.isfinite(self.hi) & (self.hi > np.maximum(self.lo, 0.0))

    def rho2(self, mu: np.ndarray | float) -> np.ndarray:
        """:math:`|z_{i,q}(\\mu)|^2` for every pair; ``mu`` broadcasts against ``h.shape``."""
        mu = np.asarray(mu, dtype=float)[..., None]
        return self.a * (mu - self.m) ** 2 + self.b


def pair_geometry(spectra: Spectra, h: np.ndarray | float) -> PairGeometry:
    r"""Evaluate every eigen-pair at every sampling period ``h`` (any shape), vectorised.

    Parameters
    ----------
    spectra
        The eigenvalues of ``S`` and ``H`` (or ``DH``).
    h
        Sampling periods, finite and > 0, of any shape.

    Returns
    -------
    PairGeometry
        Arrays of shape ``h.shape + (P,)`` for the ``P`` eigen-pairs: the parabolas
        :math:`|z|^2 = a(\mu - m)^2 + b` of eqs. (14)-(16), the roots (13), condition III.
    """
    h = np.asarray(h, dtype=float)
    if np.any(~np.isfinite(h)) or np.any(h <= 0):
        raise SpecError("sampling periods must be finite and > 0", field="h")
    li = spectra.pair_lam_H
    lq = spectra.pair_lam_S
    qset = np.array([q_set(complex(x)) for x in lq], dtype=np.int64)
    hh = h[..., None]
    zq = lq * hh
    e = np.exp(zq)
    c = hh * phi1(zq)
    w = li * c
    a = np.abs(w) ** 2
    # condition III: Im(lambda_q) h = 2 kappa pi (kappa >= 1) on Q3, decided on the exact ratio
    turns = np.abs(lq.imag) * hh / (2 * np.pi)
    kappa = np.rint(turns)
    tol = 8 * _EPS * np.maximum(turns, 1)
    zero_map = (qset == 3) & (kappa >= 1) & (np.abs(turns - kappa) <= tol)
    zero_map = zero_map | (a == 0)
    safe_a = np.where(zero_map, 1.0, a)
    ewc = e * np.conj(w)
    m = np.where(zero_map, np.nan, ewc.real / safe_a)
    b = np.where(zero_map, np.abs(e) ** 2, ewc.imag ** 2 / safe_a)
    e2m1 = np.expm1(2 * lq.real * hh)
    prod = np.where(zero_map, np.nan, e2m1 / safe_a)
    # (1 - b)/a = m^2 - prod: a sum of non-negative terms off Q1 (no cancellation near the
    # phase boundary, where b -> 1); on Q1 the cancellation is the magnitude boundary itself
    disc = np.where(zero_map, -1.0, m * m - prod)
    half = np.sqrt(np.where(disc > 0, disc, np.nan))
    big = np.where(m >= 0, m + half, m - half)
    with np.errstate(divide="ignore", invalid="ignore"):
        small = np.where(big != 0, prod / big, m)
    lo = np.where(m >= 0, small, big)
    hi = np.where(m >= 0, big, small)
    return PairGeometry(h, a, m, b, np.abs(e) ** 2, prod, disc, lo, hi, zero_map, qset)


def gain_interval(geo: PairGeometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r"""``(lo, hi, feasible)`` of the intersection of the pair intervals with :math:`(0,\infty)`.

    ``lo, hi`` are NaN where the intersection is empty (Theorem 1 fails).
    """
    ok = geo.pair_ok()
    lo = np.max(np.where(ok, np.maximum(geo.lo, 0.0), np.inf), axis=-1)
    hi = np.min(np.where(ok, geo.hi, -np.inf), axis=-1)
    feasible = np.all(ok, axis=-1) & (hi > lo)
    return np.where(feasible, lo, np.nan), np.where(feasible, hi, np.nan), feasible


def feasible_mask(spectra: Spectra, h: np.ndarray) -> np.ndarray:
    """Theorem 1 at every ``h``: does some :math:`\\mu > 0` make :math:`F(\\mu)` Schur?"""
    return gain_interval(pair_geometry(spectra, h))[2]


# --------------------------------------------------------------------------- single-h report
@dataclass(frozen=True)
class EigenPairReport:
    """One eigen-pair at one ``h``, in the paper's quantities (eq. (6))."""

    i: int                 # index into Spectra.lam_H
    q: int                 # index into Spectra.lam_S
    lam_H: complex
    lam_S: complex
    q_set: int
    U: float
    V: float
    phi: float             # phi_q(h), by the paper's limits where U = V = 0
    psi: float             # psi_{i,q}(h) = theta_i + phi_q - theta_q
    phase_ok: bool | None  # None: does not apply to this Q set
    magnitude_ok: bool | None
    nonzero_ok: bool | None
    mu_lo: float | None
    mu_hi: float | None


@dataclass(frozen=True)
class SamplingReport:
    """Theorem 1 (or Corollary 3 with ``H`` replaced by ``DH``) at one sampling period."""

    h: float
    spectra: Spectra
    pairs: list[EigenPairReport]
    conditions: dict[str, bool]
    feasible: bool
    mu_interval: tuple[float, float] | None
    reasons: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        iv = "None" if self.mu_interval is None else \
            f"({self.mu_interval[0]:.6g}, {self.mu_interval[1]:.6g})"
        failing = [k for k, ok in self.conditions.items() if not ok]
        tail = f", failing={failing}" if failing else ""
        return (f"SamplingReport(h={self.h:g}, feasible={self.feasible}, mu_interval={iv}, "
                f"pairs={len(self.pairs)}{tail})")


def _fmt(z: complex) -> str:
    z = complex(z)
    if z.imag == 0:
        return f"{z.real:.6g}"
    if z.real == 0:
        return f"{z.imag:.6g}j"
    return f"{z.real:.6g}{z.imag:+.6g}j"


def _paper_angles(lam_i: complex, lam_q: complex, h: float) -> tuple[float, float, float, float]:
    """``U_q, V_q, phi_q, psi_{i,q}`` of (6) with the paper's limits where ``U = V = 0``."""
    x, y = lam_q.real, lam_q.imag
    U = math.expm1(x * h) + 2 * math.sin(0.5 * y * h) ** 2
    V = math.sin(y * h)
    theta_i = math.atan2(lam_i.imag, lam_i.real)
    if lam_q == 0:
        phi = theta_q = 0.0  # Lemma 1(2): phi_q - theta_q -> 0 as lambda_q -> 0
    else:
        theta_q = math.atan2(y, x)
        phi = math.atan2(V, U) if (U != 0 or V != 0) else math.copysign(math.pi / 2, y)
    return U, V, phi, theta_i + phi - theta_q


def analyze_sampling(spectra: Spectra, h: float) -> SamplingReport:
    r"""Theorem 1 at ``h`` with, for a pathological ``h``, which condition fails for which pair.

    Parameters
    ----------
    spectra
        The eigenvalues of ``S`` and ``H`` (or ``DH``, Corollary 3): ``Spectra.of(S, H)``.
    h
        The sampling period, > 0.

    Returns
    -------
    SamplingReport
        ``feasible`` (some :math:`\mu > 0` makes :math:`F(\mu)` Schur), the four
        ``conditions`` I-IV, the gain interval (13), the quantities of eq. (6) per eigen-pair,
        and ``reasons``: one sentence per failing condition naming the eigen-pair.
    """
    geo = pair_geometry(spectra, np.array([h]))
    lo_all, hi_all, feas = gain_interval(geo)
    ph, mg, nz, ok = geo.phase_ok()[0], geo.magnitude_ok()[0], geo.nonzero_ok()[0], geo.pair_ok()[0]
    pairs: list[EigenPairReport] = []
    reasons: list[str] = []
    for p, (i, q) in enumerate(spectra.pairs):
        li, lq = complex(spectra.lam_H[i]), complex(spectra.lam_S[q])
        qs = int(geo.qset[p])
        U, V, phi, psi = _paper_angles(li, lq, h)
        has = bool(ok[p])
        pairs.append(EigenPairReport(
            int(i), int(q), li, lq, qs, U, V, phi, psi,
            bool(ph[p]) if qs in (1, 3) else None,
            bool(mg[p]) if qs == 1 else None,
            bool(nz[p]) if qs == 3 else None,
            float(geo.lo[0, p]) if has else None, float(geo.hi[0, p]) if has else None))
        where = f"lambda_i(H) = {_fmt(li)} and lambda_q(S) = {_fmt(lq)} (Q{qs})"
        if not nz[p]:
            k = round(abs(lq.imag) * h / (2 * math.pi))
            reasons.append(
                f"non-zero spectral mapping (III) fails for {where}: h = {h:.10g} = "
                f"2*{k}*pi/|Im lambda_q|, so e^(lambda_q h) = 1 and the sampled eigenvalue "
                f"(U_q + jV_q)/h is 0 — the eigenvalue 1 of F(mu) does not move for any mu "
                f"(aliasing)")
        elif not ph[p]:
            reasons.append(
                f"phase condition (I) fails for {where}: psi_(i,q)(h) = {psi:.6g} rad is not in "
                f"(-pi/2, pi/2), so every mu > 0 pushes this eigenvalue of F(mu) outward")
        elif not mg[p]:
            reasons.append(
                f"magnitude condition (II) fails for {where}: e^(2 Re(lambda_q) h) "
                f"sin^2(psi) = {float(geo.b[0, p]):.6g} >= 1, so no mu brings this eigenvalue "
                f"of F(mu) inside the unit circle (closest modulus "
                f"{math.sqrt(float(geo.b[0, p])):.6g})")
        elif not has:  # Q2/Q4 pairs always pass; reaching here is a numerical edge
            reasons.append(f"no mu > 0 for {where}")
    # (IV): intersection of the intervals of the pairs that pass I-III
    okp = ok
    iv = True  # vacuous when no pair passes I-III (those conditions then say why)
    if np.any(okp):
        lo_p = np.where(okp, np.maximum(geo.lo[0], 0.0), -np.inf)
        hi_p = np.where(okp, geo.hi[0], np.inf)
        lo_b, hi_b = int(np.argmax(lo_p)), int(np.argmin(hi_p))
        iv = bool(hi_p[hi_b] > lo_p[lo_b])
        if not iv:
            def pr(p: int) -> str:
                i, q = spectra.pairs[p]
                return (f"(lambda_i(H) = {_fmt(spectra.lam_H[i])}, "
                        f"lambda_q(S) = {_fmt(spectra.lam_S[q])})")
            reasons.append(
                f"gain intersection (IV) is empty: pair {pr(lo_b)} needs mu > "
                f"{lo_p[lo_b]:.10g} but pair {pr(hi_b)} needs mu < {hi_p[hi_b]:.10g}")
    conditions = {
        "phase": bool(np.all(ph)),
        "magnitude": bool(np.all(mg)),
        "nonzero_spectral_mapping": bool(np.all(nz)),
        "gain_intersection": iv,
    }
    feasible = bool(feas[0])
    interval = (float(lo_all[0]), float(hi_all[0])) if feasible else None
    return SamplingReport(float(h), spectra, pairs, conditions, feasible, interval, reasons)


# --------------------------------------------------------------------------- corollaries
def continuous_time_gain_limit(spectra: Spectra) -> dict[str, float]:
    r"""Corollary 1, :math:`h\to0`: :math:`\bar\mu_{i,q}\to\infty` and
    :math:`\underline\mu_{i,q}\to\mathrm{Re}(\lambda_q)/\mathrm{Re}(\lambda_i)`.

    Returns the limit of the lower end of the intersection, ``max_{i,q} Re(l_q)/Re(l_i)``, and
    the paper's closed form ``max_q Re(l_q) / min_i Re(l_i)``; they agree iff
    ``max_q Re(l_q) >= 0`` (see docs/errata.md).
    """
    rq = spectra.lam_S.real
    ri = spectra.lam_H.real
    exact = float(np.max(rq[:, None] / ri[None, :]))
    paper = float(rq.max() / ri.min())
    return {"mu_lo_limit": exact, "paper_formula": paper}


def _intersect(a: list[tuple[float, float]], b: list[tuple[float, float]]
               ) -> list[tuple[float, float]]:
    out = []
    i = j = 0
    while i < len(a) and j < len(b):
        lo, hi = max(a[i][0], b[j][0]), min(a[i][1], b[j][1])
        if lo < hi:
            out.append((lo, hi))
        if a[i][1] < b[j][1]:
            i += 1
        else:
            j += 1
    return out


def sinusoidal_feasible_periods(spectra: Spectra, h_max: float) -> list[tuple[float, float]]:
    r"""Corollary 2 (every eigenvalue of ``S`` imaginary, :math:`\mathcal Q = \mathcal Q_3`).

    Condition (22), for each pair and some :math:`\kappa\in\mathbb Z^+`, reduces to
    :math:`|\mathrm{Im}\lambda_q| h \in (2(\kappa-1)\pi,\ (2\kappa-1)\pi - 2|\theta_i|)`
    (the second and third lines of (22) are the two signs of :math:`\theta_i`, and the first
    line's lower end is the binding one since :math:`|\theta_i| < \pi/2`). Condition IV always
    holds here (all :math:`\underline\mu_{i,q} = 0`). Returns the feasible open intervals in
    :math:`(0, h_{max})`.
    """
    if np.any(spectra.lam_S.real != 0) or np.any(spectra.lam_S == 0):
        raise SpecError("Corollary 2 needs every eigenvalue of S imaginary and nonzero",
                        field="system.S")
    theta = float(np.max(np.abs(np.angle(spectra.lam_H))))
    result: list[tuple[float, float]] | None = None
    for w in np.unique(np.abs(spectra.lam_S.imag)):
        ivs = []
        k = 1
        while 2 * (k - 1) * math.pi / w < h_max:
            lo = 2 * (k - 1) * math.pi / w
            hi = min(((2 * k - 1) * math.pi - 2 * theta) / w, h_max)
            if hi > lo:
                ivs.append((lo, hi))
            k += 1
        result = ivs if result is None else _intersect(result, ivs)
    return result or []
