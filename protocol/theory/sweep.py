r"""The feasible set of sampling periods over a range, with boundaries to 1e-10 and their causes.

Theorem 1 is evaluated on a grid (vectorised over all ``h`` at once), densified automatically so
that the fastest rotation :math:`|\mathrm{Im}\lambda_q|` is sampled at least
``POINTS_PER_TURN`` times per turn; every change of feasibility between neighbouring grid points
is then refined by a simultaneous bisection of all brackets on the exact feasibility predicate,
down to ``xtol``. Feasibility is an open condition except at isolated points where the margin
:math:`1 - \min_\mu\rho(F(\mu))^2` touches zero without crossing it: condition III's
:math:`h = 2\kappa\pi/|\mathrm{Im}\lambda_q|` (added analytically) and tangencies of the other
conditions (found as grid-local minima of the margin refined by golden section).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from etswarm.protocol.errors import SpecError
from etswarm.protocol.spectra import Spectra
from etswarm.protocol.theory.gains import optimal_gain
from etswarm.protocol.theory.sampling import analyze_sampling, feasible_mask, pair_geometry

__all__ = ["Boundary", "PeriodSweep", "sweep_periods", "grid_points", "POINTS_PER_TURN"]

POINTS_PER_TURN = 256
_MAX_GRID = 2_000_000


@dataclass(frozen=True)
class Boundary:
    """An end of a feasible interval: ``h``, whether feasibility starts or ends there (going up
    in ``h``), and the condition(s) of Theorem 1 that change, in words."""

    h: float
    enters: bool
    conditions: list[str]
    reason: str


@dataclass(frozen=True)
class PeriodSweep:
    """Theorem 1 over ``[h0, h1]``: the user's grid (``h``, ``feasible``: the ``n`` points
    asked) and the exact feasible set; ``grid_points`` is the size of the internal grid the
    boundaries were found on (at least 4096 points, denser where ``S`` rotates fast: not the
    number of points of ``h``)."""

    h: np.ndarray
    feasible: np.ndarray
    intervals: list[tuple[float, float]]
    boundaries: list[Boundary]
    isolated_infeasible: list[float]
    grid_points: int
    xtol: float
    notes: list[str] = field(default_factory=list)

    def __repr__(self) -> str:
        return (f"PeriodSweep(points={self.h.size}, h=[{self.h[0]:.6g}, {self.h[-1]:.6g}], "
                f"intervals={len(self.intervals)}, boundaries={len(self.boundaries)}, "
                f"grid_points={self.grid_points})")


def _bisect(spectra: Spectra, lo: np.ndarray, hi: np.ndarray, f_lo: np.ndarray, xtol: float
            ) -> np.ndarray:
    """Simultaneous bisection of many brackets on the boolean feasibility predicate."""
    lo, hi = lo.copy(), hi.copy()
    for _ in range(200):
        if lo.size == 0 or np.all(hi - lo <= xtol * np.maximum(1.0, hi)):
            break
        mid = 0.5 * (lo + hi)
        fm = feasible_mask(spectra, mid)
        same = fm == f_lo
        lo = np.where(same, mid, lo)
        hi = np.where(same, hi, mid)
    return 0.5 * (lo + hi)


def _margin(spectra: Spectra, h: np.ndarray) -> np.ndarray:
    return 1.0 - optimal_gain(pair_geometry(spectra, h)).rho ** 2


def _touch_points(spectra: Spectra, grid: np.ndarray, feas: np.ndarray, xtol: float
                  ) -> list[float]:
    """Isolated infeasible points inside feasible runs: local minima of the margin touching 0."""
    marg = _margin(spectra, grid)
    out: list[float] = []
    idx = np.flatnonzero((marg[1:-1] <= marg[:-2]) & (marg[1:-1] <= marg[2:])
                         & feas[1:-1] & feas[:-2] & feas[2:]) + 1
    scale = np.maximum(np.abs(marg).max(), 1e-300)
    idx = idx[marg[idx] < 1e-3 * scale]
    phi = (math.sqrt(5) - 1) / 2
    for j in idx:
        a, b = float(grid[j - 1]), float(grid[j + 1])
        for _ in range(200):
            if b - a <= xtol * max(1.0, b):
                break
            x1, x2 = b - phi * (b - a), a + phi * (b - a)
            m1, m2 = _margin(spectra, np.array([x1, x2]))
            if m1 <= m2:
                b = x2
            else:
                a = x1
        x = 0.5 * (a + b)
        if float(_margin(spectra, np.array([x]))[0]) <= 1e-9:
            out.append(x)
    return out


def _explain(spectra: Spectra, h: float, delta: float) -> tuple[list[str], str]:
    before = analyze_sampling(spectra, max(h - delta, h * 0.5))
    after = analyze_sampling(spectra, h + delta)
    changed = [k for k in before.conditions if before.conditions[k] != after.conditions[k]]
    failing = after if not after.feasible else before
    reason = "; ".join(failing.reasons) if failing.reasons else "margin touches zero"
    return changed, reason


def grid_points(spectra: Spectra, h0: float, h1: float, n: int) -> tuple[int, int]:
    """``(m, need)``: the points of the internal grid of :func:`sweep_periods` over
    ``[h0, h1]`` (``n`` user points; at least 4096, ``POINTS_PER_TURN`` per turn of the fastest
    rotation, at most ``_MAX_GRID``) and the points that rotation alone would need."""
    w = float(np.max(np.abs(spectra.lam_S.imag), initial=0.0))
    need = int(math.ceil(min((h1 - h0) * w / (2 * math.pi) * POINTS_PER_TURN, 1e18))) + 1
    return int(min(max(n, 4096, need), _MAX_GRID)), need


def _aliasing_points(spectra: Spectra, h0: float, h1: float) -> list[float]:
    r"""The periods :math:`h = 2\kappa\pi/\mathrm{Im}\lambda_q` in ``[h0, h1]`` where condition
    III fails (an imaginary :math:`\lambda_q`): isolated points, decided apart from the grid."""
    iii: list[float] = []
    for lam in spectra.lam_S[(spectra.lam_S.real == 0) & (spectra.lam_S.imag > 0)]:
        period = 2 * math.pi / lam.imag
        iii += [k * period for k in range(max(1, math.ceil(h0 / period)),
                                          math.floor(h1 / period) + 1)]
    return iii


def _edges(spectra: Spectra, grid: np.ndarray, feas: np.ndarray, iii: list[float], xtol: float
           ) -> tuple[np.ndarray, np.ndarray]:
    """The bisected ends of the feasible set between grid points, and whether each enters it;
    a single infeasible grid point between feasible neighbours at a condition III point is not
    an end (an isolated point), a genuine end on one is put exactly there."""
    chg = np.flatnonzero(feas[1:] != feas[:-1])
    edges = _bisect(spectra, grid[chg], grid[chg + 1], feas[chg], xtol)
    enters = ~feas[chg]
    keep = np.ones(edges.size, dtype=bool)
    for p in iii:
        near = np.flatnonzero(np.abs(edges - p) <= 4 * xtol * max(1.0, p) + 1e-15)
        if near.size:
            d = 1e-9 * p
            both = feasible_mask(spectra, np.array([p - d, p + d]))
            if both.all():  # feasible on both sides: an isolated point, not an end
                keep[near] = False
            else:           # a genuine end that sits exactly on the III point
                edges[near] = p
    return edges[keep], enters[keep]


def _intervals(edges: np.ndarray, enters: np.ndarray, h0: float, h1: float, first: bool
               ) -> list[tuple[float, float]]:
    """The feasible intervals between the ends (``first``: ``h0`` is feasible)."""
    intervals: list[tuple[float, float]] = []
    start = h0 if first else None
    for e, up in zip(edges, enters, strict=True):
        if up:
            start = float(e)
        elif start is not None:
            intervals.append((start, float(e)))
            start = None
    if start is not None:
        intervals.append((start, h1))
    return intervals


def sweep_periods(spectra: Spectra, h0: float, h1: float, n: int, *, xtol: float = 1e-13
                  ) -> PeriodSweep:
    """Feasibility (Theorem 1) at ``n`` points of ``[h0, h1]`` and the exact feasible set there.

    Parameters
    ----------
    spectra
        The eigenvalues of ``S`` and ``H`` (or ``DH``).
    h0, h1
        The range, ``0 < h0 < h1``.
    n
        Points of the user's grid (>= 2); the internal grid is denser where ``S`` rotates fast.
    xtol
        Relative tolerance of the bisected boundaries.

    Returns
    -------
    PeriodSweep
        The grid and its verdicts, the feasible ``intervals``, every ``boundary`` with the
        condition that changes there and why, and the ``isolated_infeasible`` points.
    """
    if not (math.isfinite(h0) and math.isfinite(h1)) or h0 <= 0 or h1 <= h0:
        raise SpecError(f"need 0 < H0 < H1, got H0={h0!r}, H1={h1!r} (h = 0 is not a sampling "
                        "period); e.g. --sweep 1e-4:0.1:1000", field="--sweep")
    if n < 2:
        raise SpecError(f"need at least 2 points, got {n}", field="--sweep")
    user = np.linspace(h0, h1, n)
    m, need = grid_points(spectra, h0, h1, n)
    notes = []
    if need > _MAX_GRID:
        notes.append(f"grid capped at {_MAX_GRID} points ({need} wanted for "
                     f"{POINTS_PER_TURN} points per turn); features narrower than "
                     f"{(h1 - h0) / _MAX_GRID:.3g} may be missed")
    grid = np.union1d(np.linspace(h0, h1, m), user)
    feas = feasible_mask(spectra, grid)
    iii = _aliasing_points(spectra, h0, h1)
    edges, enters = _edges(spectra, grid, feas, iii, xtol)
    intervals = _intervals(edges, enters, h0, h1, bool(feas[0]))
    spacing = (h1 - h0) / (m - 1)
    boundaries = []
    for e, up in zip(edges, enters, strict=True):
        changed, reason = _explain(spectra, float(e), max(1e3 * xtol * max(1.0, e), 1e-12))
        boundaries.append(Boundary(float(e), bool(up), changed, reason))
    iso = sorted(set(iii) | set(_touch_points(spectra, grid, feas, xtol)))
    iso = [p for p in iso if any(lo < p < hi for lo, hi in intervals)]
    user_feas = feasible_mask(spectra, user)
    notes.append(f"{n} points asked (h, feasible, mu_lo ... at each); the boundaries found on "
                 f"an internal grid of {m} points (spacing {spacing:.3g}) and bisected to "
                 f"{xtol:g} relative")
    return PeriodSweep(user, user_feas, intervals, boundaries, iso, m, xtol, notes)
