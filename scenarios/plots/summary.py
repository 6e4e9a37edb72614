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

from etswarm.agents.records.atomic import atomic_write  # noqa: E402
from etswarm.protocol.spectra import Spectra  # noqa: E402
from etswarm.scenarios.plots.style import PNG_DPI, SINGLE, paper_style  # noqa: E402
from etswarm.scenarios.plots.theory import draw_map, map_data  # noqa: E402

__all__ = ["feasibility_map", "simulation_figure"]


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
    with paper_style():
        fig = draw_map(data, width=SINGLE)
        fig.savefig(path, dpi=PNG_DPI)
        plt.close(fig)
    return path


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
    a2.set_xlabel("t (s)")
    a2.set_ylabel("inter-event steps (steps of h)")
    a2.legend(fontsize=7, ncol=4)
    fig.suptitle(title)
    return _save(fig, path)


def _save(fig: plt.Figure, path: str | Path) -> Path:
    """The figure drawn into memory, then written whole (:func:`atomic_write`: never half a
    file, no temporary file left when the write fails); the figure is closed either way."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format=path.suffix.lstrip(".") or "png")
        atomic_write(path, buf.getvalue())
    finally:
        plt.close(fig)
    return path
