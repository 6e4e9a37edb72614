r"""Theory figures: the :math:`(h, \mu)` feasibility map (paper Figs. 3, 6) and
:math:`\rho(F(\mu))` against :math:`\mu` with the parabolas of eqs. (14)-(16).

Both come from :func:`~etswarm.protocol.theory.sampling.pair_geometry`: every eigenvalue of
:math:`F(\mu)` (Lemma 3, eq. (12)) has :math:`|z_{i,q}(\mu)|^2 = a(\mu - m)^2 + b`, so
:math:`\rho(F(\mu)) = \max_{i,q}|z_{i,q}(\mu)|`; Theorem 1's interval (13) is where every
parabola is below 1, :math:`\mu^*` the minimax (Property 2, erratum 4), Property 1's bound
:math:`\max\sqrt b`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from etswarm.protocol.errors import SpecError
from etswarm.protocol.spectra import Spectra
from etswarm.protocol.theory.gains import optimal_gain, parabolas, property1_bound, rho_at
from etswarm.protocol.theory.sampling import gain_interval, pair_geometry
from etswarm.protocol.theory.sweep import sweep_periods
from etswarm.scenarios.plots.style import SINGLE, Table, fmt_num, fmt_rho, halo, new_figure

__all__ = ["MuScale", "MapData", "map_data", "draw_map", "RhoData", "rho_data", "draw_rho",
           "pair_label"]

MuScale = Literal["auto", "log", "linear"]
_DECADES = 10.0      # "auto" takes a log mu axis when the plotted gains span more than this
LO_COLOR, HI_COLOR, OPT_COLOR = "#0046b8", "#c8102e", "black"
_PAIR_COLORS = ["C0", "C1", "C2", "C8", "C9", "C5", "C6", "#393b79", "#7f7f00", "#17506e"]


def _use_log(scale: MuScale, values: np.ndarray) -> bool:
    v = values[np.isfinite(values) & (values > 0)]
    if scale != "auto":
        return scale == "log"
    return bool(v.size) and float(v.max() / v.min()) > _DECADES


def pair_label(spectra: Spectra, p: int) -> str:
    """``lambda_i(H), lambda_q(S)`` of eigen-pair ``p``, short (``2.42+0.606j, 100j``)."""
    def c(z: complex) -> str:
        z = complex(z)
        if z.imag == 0:
            return f"{z.real:.3g}"
        if z.real == 0:
            return f"{z.imag:.3g}j"
        return f"{z.real:.3g}{z.imag:+.3g}j"
    i, q = spectra.pairs[p]
    return f"{c(spectra.lam_H[i])}, {c(spectra.lam_S[q])}"


# ------------------------------------------------------------------------------ the (h, mu) map
@dataclass(frozen=True)
class MapData:
    r"""Theorem 1 over ``h`` (``n_h`` points): the interval ends, :math:`\mu^*`, the exact
    pathological intervals of ``h`` (:func:`~etswarm.protocol.theory.sweep.sweep_periods`) and
    :math:`\rho(F(\mu))` on the ``mu`` x ``h`` grid."""

    name: str
    h: np.ndarray
    feasible: np.ndarray
    mu_lo: np.ndarray          # NaN where h is pathological
    mu_hi: np.ndarray
    mu_opt: np.ndarray
    rho_opt: np.ndarray
    mu: np.ndarray             # the mu grid of the colour map
    rho: np.ndarray            # (len(mu), len(h))
    bands: list[tuple[float, float]]
    isolated: list[float]
    mark: tuple[float, float] | None
    log_mu: bool

    def table(self) -> Table:
        return Table(("h", "feasible", "mu_lo", "mu_hi", "mu_opt", "rho_opt"),
                     (self.h, self.feasible, self.mu_lo, self.mu_hi, self.mu_opt, self.rho_opt))


def _complement(intervals: list[tuple[float, float]], h0: float, h1: float
                ) -> list[tuple[float, float]]:
    out, at = [], h0
    for a, b in intervals:
        if a > at:
            out.append((at, a))
        at = max(at, b)
    if at < h1:
        out.append((at, h1))
    return out


def map_data(spectra: Spectra, h0: float, h1: float, *, name: str = "",
             mark: tuple[float, float] | None = None, n_h: int = 600, n_mu: int = 400,
             mu_scale: MuScale = "auto", mu_max: float | None = None) -> MapData:
    r"""Theorem 1 at ``n_h`` sampling periods of ``[h0, h1]`` (eq. (13), Property 2)."""
    if not (0 < h0 < h1 and np.isfinite(h1)):
        raise SpecError(f"need 0 < H0 < H1, got H0 = {h0:g}, H1 = {h1:g}", field="--h0")
    hs = np.linspace(h0, h1, n_h)
    geo = pair_geometry(spectra, hs)
    lo, hi, feas = gain_interval(geo)
    og = optimal_gain(geo)
    mu_opt = np.where(feas, og.mu, np.nan)
    rho_opt = np.where(feas, og.rho, np.nan)
    sw = sweep_periods(spectra, h0, h1, n_h)
    fin = hi[feas & np.isfinite(hi)]
    pts = np.concatenate([fin, lo[feas], [mark[1]] if mark else []])
    log = _use_log(mu_scale, pts)
    top = mu_max or (float(fin.max()) if fin.size else 10.0)
    if mark is not None:
        top = max(top, mark[1])
    if log:
        pos = pts[np.isfinite(pts) & (pts > 0)]
        bottom = 0.5 * float(pos.min()) if pos.size else top * 1e-3
        top *= 2.0
        mus = np.geomspace(bottom, top, n_mu)
    else:
        top *= 1.1
        mus = np.linspace(top / n_mu, top, n_mu)
    rho = rho_at(geo, mus[:, None])
    return MapData(name, hs, feas, lo, hi, mu_opt, rho_opt, mus, rho,
                   _complement(sw.intervals, h0, h1), list(sw.isolated_infeasible), mark, log)


def draw_map(d: MapData, *, width: float = SINGLE) -> Figure:
    r"""The map: :math:`\rho(F(\mu)) < 1` coloured, pathological ``h`` hatched, the interval
    ends :math:`\underline\mu(h)`, :math:`\bar\mu(h)` and :math:`\mu^*(h)` drawn over it."""
    fig, ax = new_figure(width, 0.78 * width + 0.35)
    ax = ax[0, 0]
    img = np.where(d.rho < 1, d.rho, np.nan)
    vmin = float(np.nanmin(img)) if np.isfinite(img).any() else 0.0
    mesh = ax.pcolormesh(d.h, d.mu, img, shading="nearest", cmap="viridis", vmin=vmin, vmax=1,
                         rasterized=True, zorder=1)
    fig.colorbar(mesh, ax=ax, label=r"$\rho(F(\mu))$ where $< 1$", pad=0.02, fraction=0.06)
    for a, b in d.bands:
        ax.axvspan(a, b, facecolor="0.82", edgecolor="0.55", hatch="////", lw=0, zorder=0.5)
    for x in d.isolated:
        ax.axvline(x, color="0.45", lw=0.6, zorder=2)
    ax.grid(False)
    lw = 1.3
    ax.plot(d.h, d.mu_hi, color=HI_COLOR, lw=lw, zorder=4, path_effects=halo())
    lo_visible = bool(np.any(d.mu_lo > 0)) or not d.log_mu
    if lo_visible:
        ax.plot(d.h, d.mu_lo, color=LO_COLOR, lw=lw, ls=(0, (4, 1.5)), zorder=4,
                path_effects=halo())
    ax.plot(d.h, d.mu_opt, color=OPT_COLOR, lw=1.0, ls=(0, (1, 1)), zorder=4,
            path_effects=halo())
    handles: list[Artist] = [
        Line2D([], [], color=HI_COLOR, lw=lw, label=r"$\bar{\mu}(h)$, upper end (13)"),
        Line2D([], [], color=LO_COLOR, lw=lw, ls=(0, (4, 1.5)),
               label=r"$\underline{\mu}(h)$, lower end (13)" if lo_visible else
               r"$\underline{\mu}(h) = 0$ (not on a log axis)"),
        Line2D([], [], color=OPT_COLOR, lw=1.0, ls=(0, (1, 1)), label=r"$\mu^*(h)$, optimal gain")]
    if d.bands or d.isolated:
        handles.append(Patch(facecolor="0.82", edgecolor="0.55", hatch="////", lw=0,
                             label="pathological $h$"))
    if d.mark is not None:
        ax.plot([d.mark[0]], [d.mark[1]], marker="*", ms=9, color="white", mec="black",
                mew=0.8, ls="none", zorder=5)
        handles.append(Line2D([], [], marker="*", ms=8, color="white", mec="black", ls="none",
                              label=f"scenario (h, μ) = ({fmt_num(d.mark[0])} s, "
                                    f"{fmt_num(d.mark[1])})"))
    ax.set_xlim(d.h[0], d.h[-1])
    ax.set_yscale("log" if d.log_mu else "linear")
    ax.set_ylim(d.mu[0], d.mu[-1])
    ax.set_xlabel("sampling period $h$ (s)")
    ax.set_ylabel(r"observer gain $\mu$ (dimensionless)")
    ax.set_title(f"{d.name}: feasible gains (Theorem 1)")
    fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False,
               columnspacing=1.0)
    return fig


# ------------------------------------------------------------------------- rho against mu
@dataclass(frozen=True)
class RhoData:
    r""":math:`\rho(F(\mu))` and every :math:`|z_{i,q}(\mu)|` on a ``mu`` grid at one ``h``."""

    name: str
    h: float
    mu: np.ndarray
    rho: np.ndarray
    z: np.ndarray              # (len(mu), P)
    labels: list[str]          # per pair: lambda_i(H), lambda_q(S)
    interval: tuple[float, float] | None
    mu_opt: float
    rho_opt: float
    property1: float
    scenario_mu: float | None
    log_mu: bool

    def table(self) -> Table:
        n = self.mu.size
        lo, hi = self.interval if self.interval else (np.nan, np.nan)

        def const(x: float | None) -> list[float]:
            return [np.nan if x is None else float(x)] * n
        zcols = tuple(self.z[:, p] for p in range(self.z.shape[1]))
        znames = tuple(f"z{p + 1} ({lab})" for p, lab in enumerate(self.labels))
        return Table(("mu", "rho", *znames, "h", "mu_lo", "mu_hi", "mu_opt", "rho_opt",
                      "property1_bound", "scenario_mu"),
                     (self.mu, self.rho, *zcols, const(self.h), const(lo), const(hi),
                      const(self.mu_opt), const(self.rho_opt), const(self.property1),
                      const(self.scenario_mu)))


def rho_data(spectra: Spectra, h: float, *, name: str = "", mu: float | None = None,
             n: int = 801, mu_scale: MuScale = "auto") -> RhoData:
    r""":math:`\rho(F(\mu)) = \max_{i,q}\sqrt{a(\mu-m)^2+b}` (eqs. (14)-(16)) over a range
    of ``mu`` that shows the interval (13), :math:`\mu^*` and the scenario's ``mu``."""
    geo = pair_geometry(spectra, np.array([h]))
    lo, hi, feas = gain_interval(geo)
    og = optimal_gain(geo)
    interval = (float(lo[0]), float(hi[0])) if feas[0] else None
    pts = np.array([x for x in (mu, float(og.mu[0]), *(interval or ())) if x is not None])
    pts = pts[np.isfinite(pts) & (pts > 0)]
    if pts.size == 0:
        pts = np.array([1.0])
    log = _use_log(mu_scale, pts)
    if log:
        grid = np.geomspace(float(pts.min()) / 5, float(pts.max()) * 3, n)
    else:
        grid = np.linspace(0.0, 1.25 * float(pts.max()), n)
    keep = pts[(pts >= grid[0]) & (pts <= grid[-1])]
    grid = np.union1d(grid, keep)
    a, m, b = (x[0] for x in parabolas(geo))
    z = np.sqrt(a * (grid[:, None] - m) ** 2 + b)
    rho = rho_at(geo, grid[:, None])[:, 0]
    labels = [pair_label(spectra, p) for p in range(a.size)]
    return RhoData(name, float(h), grid, rho, z, labels, interval, float(og.mu[0]),
                   float(og.rho[0]), float(property1_bound(geo)[0]), mu, log)


def draw_rho(d: RhoData, *, width: float = SINGLE) -> Figure:
    """The parabola picture: every :math:`|z_{i,q}(\\mu)|`, their maximum :math:`\\rho`, the
    interval (13) shaded, :math:`\\mu^*`, Property 1's bound and :math:`\\rho = 1`."""
    P = d.z.shape[1]
    fig, ax = new_figure(width, 0.72 * width + 0.22 * (1 + (P + 6) // 2))
    ax = ax[0, 0]
    handles: list[Artist] = []
    if d.interval is not None:
        lo, hi = d.interval
        ax.axvspan(max(lo, d.mu[0]), hi, color="#2ca02c", alpha=0.18, lw=0, zorder=0)
        handles.append(Patch(color="#2ca02c", alpha=0.3, lw=0,
                             label=f"feasible μ ∈ ({fmt_num(lo)}, {fmt_num(hi)})"))
    colors = [_PAIR_COLORS[p % len(_PAIR_COLORS)] for p in range(P)]
    for p in range(P):
        ax.plot(d.mu, d.z[:, p], color=colors[p], lw=0.8, alpha=0.9, zorder=2)
    ax.plot(d.mu, d.rho, color="black", lw=3.2, alpha=0.35, zorder=1.5)  # under the maximum
    ax.axhline(1.0, color="0.25", lw=0.7, ls=(0, (4, 2)), zorder=1)
    ax.axhline(d.property1, color="#9467bd", lw=0.9, ls=(0, (2, 1.2)), zorder=1)
    ax.plot([d.mu_opt], [d.rho_opt], marker="o", ms=4, color="black", mfc="white", zorder=4)
    ax.axvline(d.mu_opt, color="black", lw=0.6, ls=":", zorder=1)
    handles += [Line2D([], [], color="black", lw=3.2, alpha=0.35,
                       label=r"$\rho(F(\mu)) = \max|z_{i,q}|$"),
                Line2D([], [], color="0.25", lw=0.7, ls=(0, (4, 2)), label=r"$\rho = 1$"),
                Line2D([], [], color="#9467bd", lw=0.9, ls=(0, (2, 1.2)),
                       label=f"Property 1 bound {fmt_rho(d.property1)}"),
                Line2D([], [], marker="o", ms=4, color="black", mfc="white", ls=":", lw=0.6,
                       label=f"μ* = {fmt_num(d.mu_opt)}, ρ* = {fmt_rho(d.rho_opt)}")]
    if d.scenario_mu is not None:
        ax.axvline(d.scenario_mu, color="#d62728", lw=0.9, ls="-.", zorder=1)
        handles.append(Line2D([], [], color="#d62728", lw=0.9, ls="-.",
                              label=f"scenario μ = {fmt_num(d.scenario_mu)}"))
    handles += [Line2D([], [], color=colors[p], lw=0.8,
                       label=rf"$(\lambda_i, \lambda_q)$ = ({d.labels[p]})") for p in range(P)]
    ax.set_xscale("log" if d.log_mu else "linear")
    ax.set_xlim(d.mu[0], d.mu[-1])
    top = max(1.5, 1.25 * d.rho_opt, 1.1 * float(d.rho[0]))
    ax.set_ylim(0.0, min(top, 3.0) if d.rho_opt < 3 else 1.25 * d.rho_opt)
    ax.set_xlabel(r"observer gain $\mu$ (dimensionless)")
    ax.set_ylabel(r"$|z_{i,q}(\mu)|$, $\rho(F(\mu))$")
    verdict = "feasible" if d.interval is not None else "pathological"
    ax.set_title(f"{d.name}\nh = {fmt_num(d.h)} s: {verdict} (Theorem 1)")
    fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False,
               columnspacing=1.0)
    return fig
