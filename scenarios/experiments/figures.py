r"""The figures of an experiment (``DIR/figures/``), each as PNG + SVG + the CSV of the plotted data
(:func:`~etswarm.scenarios.plots.style.write_figure`, as ``etswarm plot`` writes them).

* ``rate-<field>``: the broadcast rate (events per follower and step) against each varied
  parameter, with the theory drawn in: :math:`1/s^*(h)`, the largest rate Theorem 3's asymptotic
  bound allows (:math:`s^i_l > s(k,h) \to s^*(h)`), and where :math:`\gamma e^{\alpha h} = 1`
  (beyond it, no :math:`s^*`: the Remark after Corollary 4);
* ``tightness-<field>``: the smallest measured :math:`s^i_l / s(k_{l+1},h)` (above 1 by
  Theorem 3);
* ``heatmap``: the rate over the first two varied parameters, the curve
  :math:`\gamma e^{\alpha h} = 1` drawn over it;
* ``seeds-<field>``: box plots of the rate over the seeds (with more than one seed);
* ``pareto``: the error integral against the broadcasts, event triggering against the periodic
  baseline at the same rate, each with its Pareto front.

Rows that were not simulated are left out (the heat map shows them hatched). With more than
:data:`MAX_LINES` combinations of the other parameters, a figure shows their median and the
10-90 % band instead of one line each.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from etswarm.scenarios.experiments.grid import Axis, Grid
from etswarm.scenarios.experiments.table import ExperimentTable
from etswarm.scenarios.plots.style import SINGLE, Table, fmt_num, new_figure, write_figure

__all__ = ["experiment_figures", "MAX_LINES", "pareto_front", "series"]

MAX_LINES = 6
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf")
_FAST = "#f4cccc"


def _num(x: Any) -> float:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) else math.nan


def _ok(table: ExperimentTable) -> list[dict[str, Any]]:
    return [r for r in table.points if r.get("status") == "ok"]


def _label(field: str) -> str:
    return {"trigger.alpha": r"decay rate $\alpha$ (1/s)", "trigger.sigma": r"amplitude $\sigma$",
            "observer.h": "sampling period $h$ (s)", "observer.mu": r"gain $\mu$",
            "graph.p": "edge probability $p$", "graph.followers": "followers $N$"
            }.get(field, field)


def _short(field: str) -> str:
    return field.replace("[", "").replace("]", "").replace(".", "-")


def series(rows: Sequence[dict[str, Any]], axis: Axis, others: Sequence[Axis], column: str,
           how: str = "median") -> tuple[list[tuple[Any, ...]], np.ndarray, np.ndarray]:
    """``column`` against ``axis``: one series per combination of the ``others`` (keys), the
    seeds reduced by ``how`` (median, min or max); returns ``(keys, x, Y)`` with ``Y`` of shape
    (len(keys), len(x)), NaN where there is no row."""
    x = np.array([_num(v) for v in axis.values])
    pos = {v: j for j, v in enumerate(axis.values)}
    groups: dict[tuple[Any, ...], dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in rows:
        key = tuple(r.get(o.field) for o in others)
        j = pos.get(r.get(axis.field))
        if j is not None:
            groups[key][j].append(_num(r.get(column)))
    keys = sorted(groups, key=lambda k: tuple(str(v) for v in k))
    fn = {"median": np.nanmedian, "min": np.nanmin, "max": np.nanmax}[how]
    Y = np.full((len(keys), x.size), np.nan)
    for a, k in enumerate(keys):
        for j, vals in groups[k].items():
            arr = np.array(vals, dtype=float)
            if np.isfinite(arr).any():
                Y[a, j] = fn(arr)
    return keys, x, Y


def _key_label(others: Sequence[Axis], key: tuple[Any, ...]) -> str:
    def value(v: Any) -> str:
        return fmt_num(_num(v), 3) if isinstance(v, float) else str(v)

    return ", ".join(f"{o.field.split('.')[-1]} = {value(v)}"
                     for o, v in zip(others, key, strict=True)) or "all points"


def _crossings(x: np.ndarray, g: np.ndarray) -> list[float]:
    """Where ``g`` (gamma e^(alpha h) along the axis) crosses 1, linearly interpolated."""
    out = []
    for j in range(x.size - 1):
        a, b = g[j] - 1, g[j + 1] - 1
        if np.isfinite(a) and np.isfinite(b) and a < 0 <= b or (a >= 0 > b):
            out.append(float(x[j] + (x[j + 1] - x[j]) * (-a / (b - a) if b != a else 0)))
    return out


def _scale(ax: Any, axis: Axis, which: str = "x") -> None:
    """A log axis for a ``log:`` range, its major ticks at (at most 7 of) the grid's values."""
    if not axis.spec.startswith("log:"):
        return
    from matplotlib.ticker import FixedFormatter, FixedLocator, NullFormatter, NullLocator

    a = ax.xaxis if which == "x" else ax.yaxis
    (ax.set_xscale if which == "x" else ax.set_yscale)("log")
    vals = [_num(v) for v in axis.values]
    step = max(1, math.ceil(len(vals) / 7))
    ticks = vals[::step]
    a.set_major_locator(FixedLocator(ticks))
    a.set_major_formatter(FixedFormatter([fmt_num(t, 3) for t in ticks]))
    a.set_minor_locator(NullLocator())
    a.set_minor_formatter(NullFormatter())


def _lines(rows: list[dict[str, Any]], grid: Grid, axis: Axis, column: str, how: str
           ) -> tuple[list[tuple[Any, ...]], np.ndarray, np.ndarray, list[Axis], bool]:
    others = [a for a in grid.varied if a is not axis]
    keys, x, Y = series(rows, axis, others, column, how)
    return keys, x, Y, others, len(keys) > MAX_LINES


def _band(ax: Any, x: np.ndarray, Y: np.ndarray, color: str, label: str) -> None:
    with np.errstate(all="ignore"):
        lo, med, hi = (np.nanpercentile(Y, q, axis=0) for q in (10, 50, 90))
    ax.fill_between(x, lo, hi, color=color, alpha=0.2, lw=0)
    ax.plot(x, med, color=color, marker="o", ms=2.2, label=label)


def _rate_figure(rows: list[dict[str, Any]], grid: Grid, axis: Axis, name: str
                 ) -> tuple[Any, Table]:
    keys, x, R, others, many = _lines(rows, grid, axis, "rate", "median")
    _, _, B = series(rows, axis, others, "rate_bound")
    _, _, G = series(rows, axis, others, "gamma_e_alpha_h")
    _, _, Rmin = series(rows, axis, others, "rate", "min")
    _, _, Rmax = series(rows, axis, others, "rate", "max")
    slow = [r for r in rows if _num(r.get("gamma_e_alpha_h")) < 1]
    fast_rows = [r for r in rows if not _num(r.get("gamma_e_alpha_h")) < 1]

    def draw() -> Figure:
        fig, axs = new_figure(SINGLE, 3.05)
        ax = axs[0, 0]
        handles: list[Any] = []
        cross = _crossings(x, G[0]) if len(keys) == 1 else []
        cross_any = bool(cross)
        if len(keys) == 1 and (G[0] >= 1).any():
            fast = G[0] >= 1
            ax.axvspan(min([x[fast].min(), *cross]), x[fast].max(), color=_FAST, lw=0,
                       zorder=0)
            handles.append(Patch(color=_FAST, label=r"$\gamma e^{\alpha h} \geq 1$ (fast $f_i$)"))
        if many:      # the other parameters' lines, as bands: slow and fast triggers apart
            for part, color, label in ((slow, _COLORS[0], r"$\gamma e^{\alpha h} < 1$"),
                                       (fast_rows, _COLORS[1], r"$\gamma e^{\alpha h} \geq 1$")):
                if not part:
                    continue
                _, _, Rp = series(part, axis, others, "rate", "median")
                _band(ax, x, Rp, color, "")
                handles.append(Line2D([], [], color=color, marker="o", ms=2.2,
                                      label=f"{label}: median, 10-90 % of {Rp.shape[0]}"))
            with np.errstate(all="ignore"):
                ax.plot(x, np.minimum(np.nanmedian(B, axis=0), 1.0), color="black",
                        ls=(0, (4, 2)))
        else:
            for a, k in enumerate(keys):
                c = _COLORS[a % len(_COLORS)]
                ax.plot(x, R[a], color=c, marker="o", ms=2.2)
                if grid.seeds > 1:
                    ax.fill_between(x, Rmin[a], Rmax[a], color=c, alpha=0.18, lw=0)
                ax.plot(x, np.minimum(B[a], 1.0), color=c, ls=(0, (4, 2)), lw=0.9,
                        marker="_", ms=5)
                if len(keys) > 1:
                    for c0 in _crossings(x, G[a]):
                        cross_any = True
                        ax.axvline(c0, color=c, ls=":", lw=0.8)
                handles.append(Line2D([], [], color=c, marker="o", ms=2.2,
                                      label=_key_label(others, k) if others else
                                      "measured" + (" (median, range over seeds)"
                                                    if grid.seeds > 1 else "")))
        for c0 in cross:
            ax.axvline(c0, color="0.2", ls=":", lw=0.9)
        handles.append(Line2D([], [], color="black", ls=(0, (4, 2)), lw=0.9,
                              label=r"$1/s^*(h)$, the bound's largest rate"))
        if cross_any:
            handles.append(Line2D([], [], color="0.2", ls=":", lw=0.9,
                                  label=r"$\gamma e^{\alpha h} = 1$"))
        ax.axhline(1.0, color="0.45", lw=0.7)
        handles.append(Line2D([], [], color="0.45", lw=0.7, label="every step (periodic)"))
        ax.set_yscale("log")
        _scale(ax, axis)
        ax.set_xlabel(_label(axis.field))
        ax.set_ylabel("broadcasts per follower and step")
        ax.set_title(f"{name}: triggering rate vs Theorem 3")
        fig.legend(handles=handles, loc="outside lower center", ncol=1 if many else 2,
                   frameon=False, columnspacing=0.8)
        return fig

    head = [axis.field]
    cols: list[Any] = [x]
    for a, k in enumerate(keys):
        tag = _key_label(others, k)
        head += [f"rate ({tag})", f"rate_min ({tag})", f"rate_max ({tag})",
                 f"rate_bound ({tag})", f"gamma_e_alpha_h ({tag})"]
        cols += [R[a], Rmin[a], Rmax[a], B[a], G[a]]
    return draw, Table(tuple(head), tuple(cols))


def _tightness_figure(rows: list[dict[str, Any]], grid: Grid, axis: Axis, name: str
                      ) -> tuple[Any, Table]:
    keys, x, T, others, many = _lines(rows, grid, axis, "tightness", "min")
    _, _, G = series(rows, axis, others, "gamma_e_alpha_h")

    def draw() -> Figure:
        fig, axs = new_figure(SINGLE, 2.9)
        ax = axs[0, 0]
        handles: list[Any] = []
        if many:
            _band(ax, x, T, _COLORS[0], "")
            handles.append(Line2D([], [], color=_COLORS[0], marker="o", ms=2.2,
                                  label=f"min over seeds: median of {len(keys)} lines, "
                                        "10-90 % band"))
        else:
            for a, k in enumerate(keys):
                c = _COLORS[a % len(_COLORS)]
                ax.plot(x, T[a], color=c, marker="o", ms=2.2)
                handles.append(Line2D([], [], color=c, marker="o", ms=2.2,
                                      label=_key_label(others, k)))
        with np.errstate(all="ignore"):
            cross = _crossings(x, np.nanmedian(G, axis=0))
        for c0 in cross:
            ax.axvline(c0, color="0.2", ls=":", lw=0.9)
        if cross:
            handles.append(Line2D([], [], color="0.2", ls=":", lw=0.9,
                                  label=r"$\gamma e^{\alpha h} = 1$"))
        ax.axhline(1.0, color="#d62728", lw=0.9, ls=(0, (4, 2)))
        handles.append(Line2D([], [], color="#d62728", lw=0.9, ls=(0, (4, 2)),
                              label="Theorem 3: every ratio > 1"))
        ax.set_yscale("log")
        lo = np.nanmin(T) if np.isfinite(T).any() else 1.0
        ax.set_ylim(min(0.8, lo / 1.5), None)
        _scale(ax, axis)
        ax.set_xlabel(_label(axis.field))
        ax.set_ylabel(r"min $s^i_l \,/\, s(k_{l+1}, h)$")
        ax.set_title(f"{name}: tightness of Theorem 3")
        fig.legend(handles=handles, loc="outside lower center", ncol=1 if many else 2,
                   frameon=False, columnspacing=0.8)
        return fig

    head = [axis.field] + [f"tightness ({_key_label(others, k)})" for k in keys]
    return draw, Table(tuple(head), (x, *T))


def _edges(v: np.ndarray, log: bool) -> np.ndarray:
    w = np.log(v) if log else v
    if w.size == 1:
        e = np.array([w[0] - 0.5, w[0] + 0.5])
    else:
        mid = (w[1:] + w[:-1]) / 2
        e = np.concatenate([[w[0] - (mid[0] - w[0])], mid, [w[-1] + (w[-1] - mid[-1])]])
    return np.exp(e) if log else e


def _heatmap(table: ExperimentTable, grid: Grid, ax1: Axis, ax2: Axis, name: str
             ) -> tuple[Any, Table]:
    from matplotlib.colors import LogNorm

    x = np.array([_num(v) for v in ax1.values])
    y = np.array([_num(v) for v in ax2.values])
    px, py = {v: j for j, v in enumerate(ax1.values)}, {v: j for j, v in enumerate(ax2.values)}
    acc: dict[tuple[int, int], list[float]] = defaultdict(list)
    gx: dict[tuple[int, int], list[float]] = defaultdict(list)
    skipped = np.zeros((y.size, x.size), dtype=bool)
    for r in table.points:
        j, i = px.get(r.get(ax1.field)), py.get(r.get(ax2.field))
        if j is None or i is None:
            continue
        if r.get("status") != "ok":
            skipped[i, j] = True
            continue
        acc[(i, j)].append(_num(r.get("rate")))
        gx[(i, j)].append(_num(r.get("gamma_e_alpha_h")))
    Z = np.full((y.size, x.size), np.nan)
    X1 = np.full((y.size, x.size), np.nan)
    for (i, j), vals in acc.items():
        Z[i, j] = np.nanmedian(vals)
        X1[i, j] = np.nanmedian(gx[(i, j)]) if np.isfinite(gx[(i, j)]).any() else np.nan
    logx, logy = ax1.spec.startswith("log:"), ax2.spec.startswith("log:")

    def draw() -> Figure:
        fig, axs = new_figure(SINGLE, 3.0)
        ax = axs[0, 0]
        pos = Z[np.isfinite(Z) & (Z > 0)]
        norm = LogNorm(vmin=pos.min(), vmax=max(pos.max(), pos.min() * 1.0001)) \
            if pos.size else None
        mesh = ax.pcolormesh(_edges(x, logx), _edges(y, logy), np.ma.masked_invalid(Z),
                             norm=norm, cmap="viridis", shading="flat")
        if skipped.any():
            S = np.where(skipped & ~np.isfinite(Z), 1.0, np.nan)
            ax.pcolor(_edges(x, logx), _edges(y, logy), np.ma.masked_invalid(S),
                      hatch="////", alpha=0.0, shading="flat")
        handles: list[Any] = []
        if np.isfinite(X1).any() and np.nanmin(X1) < 1 <= np.nanmax(X1) and \
                x.size > 1 and y.size > 1:
            ax.contour(x, y, X1, levels=[1.0], colors="white", linewidths=1.4,
                       linestyles="dashed")
            handles.append(Line2D([], [], color="0.3", ls="--", lw=1.2,
                                  label=r"$\gamma e^{\alpha h} = 1$ (right/above: fast $f_i$)"))
        if skipped.any():
            handles.append(Patch(facecolor="white", edgecolor="0.4", hatch="////",
                                 label="not simulated (Theorem 1)"))
        cb = fig.colorbar(mesh, ax=ax)
        cb.set_label("broadcasts per follower and step")
        _scale(ax, ax1, "x")
        _scale(ax, ax2, "y")
        ax.set_xlabel(_label(ax1.field))
        ax.set_ylabel(_label(ax2.field))
        ax.set_title(f"{name}: triggering rate (median over seeds)")
        if handles:
            fig.legend(handles=handles, loc="outside lower center", ncol=1, frameon=False)
        return fig

    XX, YY = np.meshgrid(x, y)
    return draw, Table((ax1.field, ax2.field, "rate", "gamma_e_alpha_h", "not_simulated"),
                       (XX.ravel(), YY.ravel(), Z.ravel(), X1.ravel(), skipped.ravel()))


def _seed_boxes(rows: list[dict[str, Any]], grid: Grid, axis: Axis, name: str
                ) -> tuple[Any, Table]:
    pos = {v: j for j, v in enumerate(axis.values)}
    groups: list[list[float]] = [[] for _ in axis.values]
    for r in rows:
        j = pos.get(r.get(axis.field))
        if j is not None and math.isfinite(_num(r.get("rate"))):
            groups[j].append(_num(r.get("rate")))
    x = np.array([_num(v) for v in axis.values])

    def draw() -> Figure:
        fig, axs = new_figure(SINGLE, 2.7)
        ax = axs[0, 0]
        keep = [j for j, g in enumerate(groups) if g]
        ax.boxplot([groups[j] for j in keep], positions=list(range(len(keep))), widths=0.6,
                   flierprops={"markersize": 2}, medianprops={"color": _COLORS[1]})
        step = max(1, math.ceil(len(keep) / 8))
        ax.set_xticks(list(range(0, len(keep), step)),
                      [fmt_num(x[keep[j]], 3) for j in range(0, len(keep), step)])
        ax.set_yscale("log")
        ax.set_xlabel(_label(axis.field))
        ax.set_ylabel("broadcasts per follower and step")
        ax.set_title(f"{name}: rate over {grid.seeds} seeds"
                     + (" and the other parameters" if len(grid.varied) > 1 else ""))
        return fig

    head, cols = [axis.field, "seed_rows", "rate_min", "rate_q1", "rate_median", "rate_q3",
                  "rate_max"], []
    stats = [np.percentile(g, [0, 25, 50, 75, 100]) if g else [np.nan] * 5 for g in groups]
    cols = [x, [len(g) for g in groups], *(np.array([s[q] for s in stats]) for q in range(5))]
    return draw, Table(tuple(head), tuple(cols))


def pareto_front(cost: np.ndarray, err: np.ndarray) -> np.ndarray:
    """Indices of the points no other point beats in both ``cost`` and ``err`` (smaller is
    better), sorted by cost."""
    ok = np.flatnonzero(np.isfinite(cost) & np.isfinite(err))
    order = ok[np.lexsort((err[ok], cost[ok]))]
    front, best = [], math.inf
    for i in order:
        if err[i] < best:
            front.append(i)
            best = err[i]
    return np.array(front, dtype=int)


def _pareto(rows: list[dict[str, Any]], name: str) -> tuple[Any, Table]:
    ev = np.array([_num(r.get("total_events")) for r in rows])
    ei = np.array([_num(r.get("error_integral")) for r in rows])
    bb = np.array([_num(r.get("baseline_broadcasts")) for r in rows])
    bi = np.array([_num(r.get("baseline_error_integral")) for r in rows])
    fe, fb = pareto_front(ev, ei), pareto_front(bb, bi)
    diverged = ~np.isfinite(bi) & np.isfinite(bb)

    def draw() -> Figure:
        fig, axs = new_figure(SINGLE, 3.0)
        ax = axs[0, 0]
        ax.scatter(ev, ei, s=5, color=_COLORS[0], alpha=0.5, lw=0)
        fin = np.isfinite(bi)
        ax.scatter(bb[fin], bi[fin], s=5, color=_COLORS[1], alpha=0.5, lw=0, marker="s")
        for f, c, x0, y0 in ((fe, _COLORS[0], ev, ei), (fb, _COLORS[1], bb, bi)):
            if f.size:
                ax.step(x0[f], y0[f], where="post", color=c, lw=1.2)
        top = np.nanmax(np.concatenate([ei[np.isfinite(ei)], bi[fin], [1.0]]))
        if diverged.any():
            ax.scatter(bb[diverged], np.full(diverged.sum(), top * 3), marker="^", s=10,
                       color=_COLORS[1], clip_on=False)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("broadcasts after $t_0$ (all followers)")
        ax.set_ylabel(r"$\int_0^{Kh} \max_i\|\eta_i - v\|\,dt$")
        ax.set_title(f"{name}: error against communication")
        handles = [Line2D([], [], color=_COLORS[0], marker="o", ms=3, lw=1.2,
                          label="event-triggered (front)"),
                   Line2D([], [], color=_COLORS[1], marker="s", ms=3, lw=1.2,
                          label="periodic at the same rate (front)")]
        if diverged.any():
            handles.append(Line2D([], [], color=_COLORS[1], marker="^", ls="none", ms=3,
                                  label=f"periodic diverged ({int(diverged.sum())})"))
        fig.legend(handles=handles, loc="outside lower center", ncol=2, frameon=False,
                   columnspacing=0.8)
        return fig

    on_e = np.zeros(len(rows), dtype=bool)
    on_e[fe] = True
    on_b = np.zeros(len(rows), dtype=bool)
    on_b[fb] = True
    return draw, Table(("point", "seed", "events", "error_integral", "event_front",
                        "baseline_broadcasts", "baseline_error_integral", "baseline_front"),
                       ([r["point"] for r in rows], [r["seed"] for r in rows], ev, ei, on_e,
                        bb, bi, on_b))


def experiment_figures(table: ExperimentTable, out: Path) -> dict[str, dict[str, str]]:
    """Every figure of :mod:`this module <.figures>` that the grid allows, into ``out``; the
    files of each by name."""
    grid = Grid.from_dict(table.manifest["grid"])
    name = table.manifest["scenario"]["name"]
    rows = _ok(table)
    made: dict[str, dict[str, str]] = {}
    if not rows:
        return made
    numeric = [a for a in grid.varied if a.numeric]
    jobs: list[tuple[str, Any]] = []
    for a in numeric:
        jobs.append((f"rate-{_short(a.field)}", _rate_figure(rows, grid, a, name)))
        if any(r.get("tightness") is not None for r in rows):
            jobs.append((f"tightness-{_short(a.field)}", _tightness_figure(rows, grid, a, name)))
        if grid.seeds > 1:
            jobs.append((f"seeds-{_short(a.field)}", _seed_boxes(rows, grid, a, name)))
    if len(numeric) >= 2:
        jobs.append(("heatmap", _heatmap(table, grid, numeric[0], numeric[1], name)))
    if any(r.get("baseline_broadcasts") is not None for r in rows):
        jobs.append(("pareto", _pareto(rows, name)))
    for fname, (draw, tab) in jobs:
        made[fname] = write_figure(out / fname, draw, tab).as_dict()
    return made
