"""The figures of ``analyze --plot``, ``simulate --plot`` and a swarm's ``report.png``.

``etswarm plot`` (:mod:`etswarm.scenarios.commands.plot`) makes the paper's figures with
:mod:`~etswarm.scenarios.plots.theory`, :mod:`~etswarm.scenarios.plots.sim` and
:mod:`~etswarm.scenarios.plots.swarm`; :func:`feasibility_map` is its map as one file.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from etswarm.agents.records.atomic import atomic_write  # noqa: E402
from etswarm.protocol.spectra import Spectra  # noqa: E402
from etswarm.scenarios.plots.style import (  # noqa: E402
    FEW,
    PNG_DPI,
    SINGLE,
    extremes,
    paper_style,
    quantile_bands,
    quietly,
)
from etswarm.scenarios.plots.theory import draw_map, map_data  # noqa: E402

__all__ = ["feasibility_map", "simulation_figure", "draw_simulation"]


def feasibility_map(spectra: Spectra, h0: float, h1: float, path: str | Path, *,
                    mark: tuple[float, float] | None = None, title: str = "",
                    n_h: int = 600, n_mu: int = 400, mu_max: float | None = None) -> Path:
    r"""The :math:`(h, \mu)` map of ``etswarm plot map`` (paper Figs. 3, 6) as one file at
    ``path`` (its suffix picks the format): :math:`\rho(F(\mu)) < 1` coloured (Theorem 1),
    the pathological ``h`` hatched, :math:`\underline\mu(h), \bar\mu(h)` and
    :math:`\mu^*(h)` drawn over it."""
    data = map_data(spectra, h0, h1, name=title or "feasibility map", mark=mark, n_h=n_h,
                    n_mu=n_mu, mu_max=mu_max)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with paper_style(), quietly():
        fig = draw_map(data, width=SINGLE)
        fig.savefig(path, dpi=PNG_DPI)
        plt.close(fig)
    return path


def simulation_figure(t: np.ndarray, error: np.ndarray, event_steps: list[np.ndarray],
                      bound: np.ndarray | None, h: float, path: str | Path, *,
                      title: str = "") -> Path:
    """:func:`draw_simulation` written to ``path`` (its suffix picks the format), matplotlib's
    warnings kept from the user (:func:`~.style.quietly`)."""
    with quietly():
        return _save(draw_simulation(t, error, event_steps, bound, h, title=title), path)


def draw_simulation(t: np.ndarray, error: np.ndarray, event_steps: list[np.ndarray],
                    bound: np.ndarray | None, h: float, *, title: str = "") -> Figure:
    """Estimation errors over time and the inter-event steps against Theorem 3's s(k,h).

    Up to :data:`~.style.FEW` followers: a curve and a legend entry each. Beyond: the errors
    as quantile bands over the followers with the three largest final errors named, and the
    inter-event steps as points coloured by follower (a colour bar, not a legend)."""
    N = error.shape[1]
    fig, axes = plt.subplots(2, 1, figsize=(8, 7), dpi=110, sharex=True, layout="constrained")
    a1, a2 = axes
    _errors(a1, t, error)
    _steps(fig, a2, event_steps, bound, h, N)
    a2.set_xlabel("t (s)")
    fig.suptitle(title)
    return fig


#: legends beside the panels, never over the curves
_OUTSIDE = {"loc": "upper left", "bbox_to_anchor": (1.01, 1.0), "borderaxespad": 0.0}


def _errors(ax: Axes, t: np.ndarray, error: np.ndarray) -> None:
    N = error.shape[1]
    e = np.maximum(error, 1e-300)
    ax.set_yscale("log")
    if N <= FEW:
        for i in range(N):
            ax.plot(t, e[:, i], lw=0.8, ls=("-", "--", "-.", ":")[i % 4],
                    label=f"follower {i + 1}")
        ax.legend(fontsize=7, **_OUTSIDE)
    else:
        handles = quantile_bands(ax, t, e, what=f"{N} followers", log=True)
        handles[-1].set_zorder(3)                      # the median over the named followers
        handles[-1].set_color("#08306b")
        last = error[-1] if error.shape[0] else np.zeros(N)
        for j, i in enumerate(extremes(last, 3)):
            (line,) = ax.plot(t, e[:, i], lw=0.5, alpha=0.8, color=f"C{j + 1}",
                              label=f"follower {i + 1}\n(largest final error #{j + 1})")
            handles.append(line)
        ax.legend(handles=handles, fontsize=7, **_OUTSIDE)
    ax.set_ylabel(r"$\|\eta_i(t_k) - v(t_k)\|$")


def _steps(fig: Figure, ax: Axes, event_steps: list[np.ndarray], bound: np.ndarray | None,
           h: float, N: int) -> None:
    K = max((int(ev[-1]) for ev in event_steps if len(ev)), default=0)
    if K > 0 and all(len(ev) == K + 1 for ev in event_steps):   # the periodic trigger
        ax.text(0.5, 0.5, f"every step is an event: all {N} followers broadcast\nat each of "
                f"the {K} steps (every inter-event step is 1)"
                + ("" if bound is not None else "\n\nTheorem 3 does not apply"),
                transform=ax.transAxes, ha="center", va="center", fontsize=9)
        ax.set_yticks([])
        ax.set_ylabel("inter-event steps (steps of h)")
        return
    if N <= FEW:
        for i, ev in enumerate(event_steps):
            if len(ev) > 1:
                ax.plot(ev[1:] * h, np.diff(ev), ".", ms=3, label=f"$s^{{{i + 1}}}_l$")
    else:
        who = np.concatenate([np.full(max(len(ev) - 1, 0), i + 1)
                              for i, ev in enumerate(event_steps)])
        at = np.concatenate([np.asarray(ev[1:]) * h for ev in event_steps])
        s = np.concatenate([np.diff(ev) for ev in event_steps])
        if s.size:
            order = np.random.default_rng(0).permutation(s.size)   # no follower on top
            pts = ax.scatter(at[order], s[order], c=who[order], s=2, cmap="viridis", vmin=1,
                             vmax=N, lw=0, rasterized=True)
            cb = fig.colorbar(pts, ax=ax, label="follower", location="bottom", pad=0.03,
                              fraction=0.05, aspect=50)
            cb.locator = MaxNLocator(nbins=10, integer=True)
            cb.update_ticks()
    if bound is not None:
        k = np.arange(len(bound))
        ax.plot(k * h, np.where(bound > 0, bound, np.nan), "k-", lw=1,
                label="s(k,h) (Theorem 3)")
    ax.set_yscale("log")
    ax.set_ylabel("inter-event steps (steps of h)")
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(fontsize=7, **_OUTSIDE)


def _save(fig: Figure, path: str | Path) -> Path:
    """The figure drawn into memory, then written whole (:func:`atomic_write`: never half a
    file, no temporary file left when the write fails); the figure is closed either way (its
    layout is matplotlib's constrained one)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        buf = io.BytesIO()
        fig.savefig(buf, format=path.suffix.lstrip(".") or "png")
        atomic_write(path, buf.getvalue())
    finally:
        plt.close(fig)
    return path
