"""Figures (matplotlib, Agg backend): the (h, mu) feasibility map and simulation plots."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from etswarm.protocol.spectra import Spectra  # noqa: E402
from etswarm.protocol.theory.gains import optimal_gain, rho_at  # noqa: E402
from etswarm.protocol.theory.sampling import gain_interval, pair_geometry  # noqa: E402

__all__ = ["feasibility_map", "simulation_figure"]


def feasibility_map(spectra: Spectra, h0: float, h1: float, path: str | Path, *,
                    mark: tuple[float, float] | None = None, title: str = "",
                    n_h: int = 600, n_mu: int = 400, mu_max: float | None = None) -> Path:
    r"""Colour :math:`\rho(F(\mu))` over the :math:`(h, \mu)` plane where it is < 1 (Theorem 1),
    with the interval ends :math:`\underline\mu(h), \bar\mu(h)` and :math:`\mu^*(h)`."""
    hs = np.linspace(h0, h1, n_h)
    geo = pair_geometry(spectra, hs)
    lo, hi, feas = gain_interval(geo)
    og = optimal_gain(geo)
    finite_hi = hi[feas & np.isfinite(hi)]
    top = mu_max or (float(np.percentile(finite_hi, 95)) * 2 if finite_hi.size else 10.0)
    if mark is not None:
        top = max(top, 2 * mark[1])
    bottom = top * 1e-4
    mus = np.geomspace(bottom, top, n_mu)  # log scale: the interval ends vary over decades
    rho = rho_at(geo, mus[:, None])  # (n_mu, n_h)
    fig, ax = plt.subplots(figsize=(8, 5), dpi=110)
    img = np.where(rho < 1, rho, np.nan)
    vmin = float(np.nanmin(img)) if np.isfinite(img).any() else 0.0
    mesh = ax.pcolormesh(hs, mus, img, shading="auto", cmap="viridis", vmin=vmin, vmax=1)
    fig.colorbar(mesh, ax=ax, label=r"$\rho(F(\mu))$ where $< 1$")
    ax.plot(hs, np.where(feas, lo, np.nan), "w-", lw=1, label=r"$\underline{\mu}(h)$")
    ax.plot(hs, np.where(feas, hi, np.nan), "w--", lw=1, label=r"$\bar{\mu}(h)$")
    ax.plot(hs, np.where(feas, og.mu, np.nan), "r-", lw=1, label=r"$\mu^*(h)$")
    if mark is not None:
        ax.plot([mark[0]], [mark[1]], "k*", ms=12, mec="w", label="scenario (h, mu)")
    ax.set_xlabel("sampling period h")
    ax.set_ylabel(r"gain $\mu$")
    ax.set_yscale("log")
    ax.set_ylim(bottom, top)
    ax.set_title(title or "Feasibility map (Theorem 1)")
    ax.legend(loc="upper right", fontsize=8)
    return _save(fig, path)


def simulation_figure(t: np.ndarray, error: np.ndarray, event_steps: list[np.ndarray],
                      bound: np.ndarray | None, h: float, path: str | Path, *,
                      title: str = "") -> Path:
    """Estimation errors over time and the inter-event steps against Theorem 3's s(k,h)."""
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 7), dpi=110, sharex=True)
    for i in range(error.shape[1]):
        a1.semilogy(t, np.maximum(error[:, i], 1e-300), lw=0.8, label=f"follower {i + 1}")
    a1.set_ylabel(r"$\|\eta_i(t_k) - v(t_k)\|$")
    a1.legend(fontsize=7, ncol=4)
    for i, ev in enumerate(event_steps):
        if len(ev) > 1:
            a2.plot(ev[1:] * h, np.diff(ev), ".", ms=3, label=f"$s^{{{i + 1}}}_l$")
    if bound is not None:
        k = np.arange(len(t))
        a2.plot(k * h, bound, "k-", lw=1, label="s(k,h) (Theorem 3)")
    a2.set_yscale("log")
    a2.set_xlabel("t")
    a2.set_ylabel("inter-event steps")
    a2.legend(fontsize=7, ncol=4)
    fig.suptitle(title)
    return _save(fig, path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path
