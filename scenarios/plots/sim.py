r"""Simulation figures: the estimation errors (paper Figs. 4, 7, 9) and the inter-event steps
against Theorem 3's :math:`s(k,h)` (Fig. 10), one panel per scenario.

The data come from the exact simulator
(:func:`~etswarm.protocol.sim.simulator.simulate`, eqs. (25), (3), (4)); a run whose state
overflows (a pathological ``h`` or a gain outside the interval (13), over a long horizon) is
simulated again up to the last finite step and the panel says so. Inter-event steps follow
``docs/conventions.md``: :math:`s^i_l = k_{l+1} - k_l` is compared with
:math:`s(k_{l+1}, h)` (eq. (32)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FixedLocator, MaxNLocator, NullLocator

from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import NonFiniteStateError, SimulationResult
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.protocol.theory.sampling import analyze_sampling
from etswarm.scenarios.plots.style import (
    DOUBLE,
    FEW,
    SINGLE,
    Column,
    Table,
    extremes,
    fmt_num,
    new_figure,
    quantile_bands,
)

__all__ = ["ErrorPanel", "error_panel", "errors_table", "draw_errors", "StepsPanel",
           "steps_panel", "steps_table", "draw_steps", "every_step", "simulate_finite",
           "panel_labels"]

MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "h")
_RASTER_POINTS = 4000    # scatter plots with more points are rasterized inside the SVG


def simulate_finite(problem: Problem, *, record_errors: bool = True
                    ) -> tuple[Problem, SimulationResult, int | None]:
    """Simulate; if the state overflows at step ``k``, simulate again up to ``k - 1``.

    Returns the problem actually simulated, its result and the overflow step (``None`` if the
    whole horizon is finite).
    """
    first: int | None = None
    p = problem
    while True:
        try:
            return p, simulate(p, record_errors=record_errors), first
        except NonFiniteStateError as exc:
            first = exc.step if first is None else first
            if exc.step <= 1:
                raise
            p = p.with_steps(exc.step - 1)


def _grid(n: int, width: float | None) -> tuple[Figure, list]:
    ncols = n if n <= 3 else 2
    if width is not None and width < 5:
        ncols = 1
    nrows = math.ceil(n / ncols)
    width = width or (SINGLE if n == 1 else DOUBLE)
    fig, axes = new_figure(width, 2.35 * nrows + 0.1, nrows, ncols)
    flat = list(axes.flat)
    for ax in flat[n:]:
        ax.set_visible(False)
    return fig, flat[:n]


def panel_labels(names: Sequence[str]) -> list[str]:
    """Unique column prefixes: the scenario names, ``#2``, ``#3`` appended to repeats."""
    seen: dict[str, int] = {}
    out = []
    for n in names:
        seen[n] = seen.get(n, 0) + 1
        out.append(n if seen[n] == 1 else f"{n}#{seen[n]}")
    return out


def _overflow_note(step: int | None, h: float) -> str | None:
    if step is None:
        return None
    return (f"overflow at step {step} (t = {fmt_num(step * h, 3)} s):\n"
            f"plotted up to step {step - 1}")


def _log_limits(ax: Axes, lo: float, hi: float) -> None:
    """A log axis with decade ticks that stay finite up to 1e308 (matplotlib's autoscaling
    and locator step past the largest float and fail on a run that nearly overflows)."""
    a = math.floor(math.log10(lo)) if lo > 0 else -300
    b = min(math.ceil(math.log10(hi)), 307)
    ax.set_ylim(10.0 ** a, 10.0 ** b)   # before the log scale: no autoscaling past 1e308
    ax.set_yscale("log")
    stride = next(s for s in (1, 2, 5, 10, 20, 25, 50, 100) if (b - a) / s <= 8)
    first = math.ceil(a / stride) * stride
    ax.yaxis.set_major_locator(FixedLocator([10.0 ** d for d in range(first, b + 1, stride)]))
    if stride > 1:
        ax.yaxis.set_minor_locator(NullLocator())


# ------------------------------------------------------------------------------ errors
@dataclass(frozen=True)
class ErrorPanel:
    r""":math:`\|\eta_i(t_k) - v(t_k)\|` of every follower and Theorem 1's verdict at ``h``."""

    name: str
    h: float
    mu: float
    feasible: bool
    interval: tuple[float, float] | None
    steps: int                 # the horizon asked for
    error: np.ndarray          # (K + 1, N), K <= steps (less after an overflow)
    overflow_step: int | None

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.error.shape[0]) * self.h

    @property
    def verdict(self) -> str:
        """Theorem 1 at ``h`` and whether ``mu`` lies in the interval (13)."""
        if not self.feasible:
            return "h pathological, no μ > 0 (Thm. 1)"
        lo, hi = self.interval or (math.nan, math.nan)
        iv = f"({fmt_num(lo)}, {fmt_num(hi)})"
        if lo < self.mu < hi:
            return f"h feasible, μ ∈ {iv} (Thm. 1)"
        return f"h feasible, μ ∉ {iv} (Thm. 1)"

    @property
    def note(self) -> str | None:
        return _overflow_note(self.overflow_step, self.h)


def error_panel(problem: Problem) -> ErrorPanel:
    """Simulate ``problem`` (up to its last finite step) and judge ``h`` by Theorem 1."""
    rep = analyze_sampling(problem.spectra, problem.h)
    _, res, over = simulate_finite(problem)
    error = np.asarray(res.error if res.error is not None else np.zeros((0, problem.N)))
    return ErrorPanel(problem.name, problem.h, problem.mu, rep.feasible, rep.mu_interval,
                      problem.steps, error, over)


def errors_table(panels: Sequence[ErrorPanel]) -> Table:
    """``step``, then per panel ``<scenario>:t`` and ``<scenario>:e1..eN`` (empty past its
    end)."""
    rows = max(p.error.shape[0] for p in panels)
    head: list[str] = ["step"]
    cols: list[Column] = [np.arange(rows)]
    for lab, p in zip(panel_labels([p.name for p in panels]), panels, strict=True):
        pad = np.full(rows - p.error.shape[0], np.nan)
        head.append(f"{lab}:t")
        cols.append(np.concatenate([p.t, pad]))
        for i in range(p.error.shape[1]):
            head.append(f"{lab}:e{i + 1}")
            cols.append(np.concatenate([p.error[:, i], pad]))
    return Table(tuple(head), tuple(cols))


def _legend_corner(p: ErrorPanel) -> str:
    """Where the curves are not: a growing error leaves the upper left free, a decaying one the
    upper right (an overflow note takes the upper left, so its legend goes lower right)."""
    if p.note:
        return "lower right"
    e = p.error[np.isfinite(p.error).all(axis=1)]
    if e.shape[0] < 2:
        return "best"
    first, last = float(e[0].max()), float(e[-1].max())
    if last > 10 * first:
        return "upper left"
    if last < first / 10:
        return "upper right"
    return "best"


def draw_errors(panels: Sequence[ErrorPanel], *, width: float | None = None) -> Figure:
    r"""One log-scale panel of :math:`\|\eta_i(t_k) - v(t_k)\|` per scenario: a curve and a
    legend entry per follower up to :data:`~.style.FEW` followers; beyond, the followers'
    quantile bands (:func:`~.style.quantile_bands`) and the three largest last errors named."""
    fig, axes = _grid(len(panels), width)
    for ax, p in zip(axes, panels, strict=True):
        t = p.t
        N = p.error.shape[1]
        pos = np.where(np.isfinite(p.error) & (p.error > 0), p.error, np.nan)
        if N <= FEW:
            for i in range(N):
                ax.plot(t, pos[:, i], lw=0.9, ls=("-", "--", "-.", ":")[i % 4],
                        label=f"follower {i + 1}")
        else:    # the swarm as bands, the three largest last errors named
            bands = quantile_bands(ax, t, pos, log=True)
            for b, label in zip(bands, (f"min-max of {N}", "10-90 %", "median"), strict=True):
                b.set_label(label)
            bands[-1].set_color("#08306b")
            bands[-1].set_zorder(3)
            last = pos[-1] if pos.shape[0] else np.zeros(N)
            for j, i in enumerate(extremes(last, 3)):
                ax.plot(t, pos[:, i], lw=0.5, alpha=0.8, color=f"C{j + 1}",
                        label=(f"largest final: {i + 1}", f"2nd: {i + 1}", f"3rd: {i + 1}")[j])
        e = p.error[np.isfinite(p.error) & (p.error > 0)]
        if e.size:
            lo, hi = float(e.min()), float(e.max())
            if N > FEW:      # free decades at the top for the legend over the bands
                hi = min(hi * 10.0 ** (0.3 + 0.15 * math.log10(hi / lo)), 1e300)
            _log_limits(ax, lo, hi)
        else:
            ax.set_yscale("log")
        ax.set_xlim(0, t[-1] if t.size > 1 else p.h)
        ax.set_xlabel("time $t_k = kh$ (s)")
        ax.set_ylabel(r"$\|\eta_i(t_k) - v(t_k)\|$")
        ax.set_title(f"{p.name}\nh = {fmt_num(p.h)} s, μ = {fmt_num(p.mu)}\n{p.verdict}",
                     fontsize=7)
        if N <= FEW:
            ax.legend(ncol=1 if p.note or N < 3 else 2, loc=_legend_corner(p))
        else:
            ax.legend(ncol=3, loc="upper center", fontsize=5.5, columnspacing=0.8,
                      handlelength=1.2, handletextpad=0.4)
        if p.note:  # only a divergent run overflows: its upper left corner is empty
            ax.text(0.03, 0.97, p.note, transform=ax.transAxes, fontsize=6.5, va="top",
                    color="#a00000",
                    bbox={"facecolor": "white", "edgecolor": "#a00000", "lw": 0.5, "pad": 2})
    return fig


# ------------------------------------------------------------------------------ inter-event steps
@dataclass(frozen=True)
class StepsPanel:
    r"""Each follower's inter-event steps :math:`s^i_l` at the steps :math:`k_{l+1}` that end
    them, and Theorem 3's :math:`s(k,h)` (eq. (34a)) and :math:`s^*(h)` (eq. (34b))."""

    name: str
    h: float
    mu: float
    steps: int                           # simulated horizon
    event_steps: tuple[np.ndarray, ...]  # per follower, starting with 0
    bound_at_events: tuple[np.ndarray, ...] | None   # s(k_{l+1}, h), per follower
    curve: np.ndarray | None             # s(k, h) for k = 0..steps
    s_star: float | None
    alpha: float | None
    x: float | None                      # gamma e^{alpha h}
    reason: str
    overflow_step: int | None

    @property
    def note(self) -> str | None:
        return _overflow_note(self.overflow_step, self.h)


def steps_panel(problem: Problem, *, beta_max_steps: int | None = None) -> StepsPanel:
    """Simulate (up to the last finite step) and evaluate Theorem 3 for the run."""
    p, res, over = simulate_finite(problem, record_errors=False)
    bound = theorem3_bound(p, beta_max_steps=beta_max_steps)
    ev = tuple(np.asarray(e) for e in res.event_steps)
    if bound is None:
        return StepsPanel(p.name, p.h, p.mu, p.steps, ev, None, None, None, None, None,
                          "periodic trigger: f_i is not positive, Theorem 3 does not apply",
                          over)
    at = tuple(np.asarray(bound.s(e[1:]), dtype=float) for e in ev)
    curve = np.asarray(bound.s(np.arange(p.steps + 1)), dtype=float) if bound.applicable \
        else None
    return StepsPanel(p.name, p.h, p.mu, p.steps, ev, at, curve, bound.s_star, bound.alpha,
                      bound.x, bound.reason, over)


def steps_table(panels: Sequence[StepsPanel]) -> Table:
    """One row per interval: ``scenario, follower, l, step`` (:math:`k_{l+1}`), ``t``,
    ``inter_event_steps`` (:math:`s^i_l`), ``bound_s`` (:math:`s(k_{l+1},h)`), ``s_star``."""
    cols: list[list[object]] = [[] for _ in range(8)]
    for lab, p in zip(panel_labels([p.name for p in panels]), panels, strict=True):
        for i, ev in enumerate(p.event_steps):
            s = np.diff(ev)
            b = p.bound_at_events[i] if p.bound_at_events is not None \
                else np.full(s.size, np.nan)
            for l in range(s.size):
                for c, x in zip(cols, (lab, i + 1, l + 1, int(ev[l + 1]), ev[l + 1] * p.h,
                                       int(s[l]), float(b[l]), p.s_star), strict=True):
                    c.append(x)
    return Table(("scenario", "follower", "l", "step", "t", "inter_event_steps", "bound_s",
                  "s_star"), tuple(cols))


def every_step(p: StepsPanel) -> bool:
    """Every follower fired at every step (the periodic trigger): each s is 1."""
    return all(e.size == p.steps + 1 for e in p.event_steps) and p.steps > 0


def draw_steps(panels: Sequence[StepsPanel], *, width: float | None = None) -> Figure:
    r"""Scatter of :math:`s^i_l` at :math:`t = k_{l+1}h` with :math:`s(k,h)` and
    :math:`s^*(h)` over it, log scale; one legend for all panels, in the first.

    Up to :data:`~.style.FEW` followers, a marker and a legend entry each; beyond, the points
    are coloured by follower with one colour bar. A panel whose followers fired at every step
    (the periodic trigger) says so in words instead of a line of ones."""
    fig, axes = _grid(len(panels), width)
    fig.set_figheight(fig.get_figheight() + 0.45)   # the two-line titles and the axis labels
    rng = np.random.default_rng(0)                  # the drawing order of a coloured swarm
    coloured: list[tuple[Axes, Any, int]] = []      # (panel, points, followers)
    for ax, p in zip(axes, panels, strict=True):
        top, points = _steps_points(ax, p, rng)
        if points is not None:
            coloured.append((ax, points, len(p.event_steps)))
        top, low = _steps_bound(ax, p, top, 0.5)
        _steps_frame(ax, p, top, low)
    _steps_keys(fig, axes, panels, coloured)
    return fig


def _steps_points(ax: Axes, p: StepsPanel, rng: np.random.Generator) -> tuple[float, Any]:
    """One panel's :math:`s^i_l` (or the words of a periodic trigger); the highest s drawn (at
    least 1) and the scatter of a coloured swarm (``None`` up to :data:`~.style.FEW`)."""
    total = sum(max(e.size - 1, 0) for e in p.event_steps)
    top = 1.0
    if every_step(p):
        ax.text(0.5, 0.5, f"every step is an event:\nall {len(p.event_steps)} followers "
                f"broadcast at each of\nthe {p.steps} steps ($s^i_l = 1$)"
                + ("" if p.curve is not None else "\n\nTheorem 3 does not apply\n"
                   "(f_i is not positive: no envelope (30))"),
                transform=ax.transAxes, ha="center", va="center", fontsize=7)
        return top, None
    N = len(p.event_steps)
    if N > FEW:
        who = np.concatenate([np.full(max(e.size - 1, 0), i + 1)
                              for i, e in enumerate(p.event_steps)])
        at = np.concatenate([e[1:] * p.h for e in p.event_steps])
        s = np.concatenate([np.diff(e) for e in p.event_steps])
        if not s.size:
            return top, None
        order = rng.permutation(s.size)     # no follower drawn over all the others
        return max(top, float(s.max())), ax.scatter(
            at[order], s[order], c=who[order], s=1.5, cmap="viridis", vmin=1, vmax=N, lw=0,
            rasterized=s.size > _RASTER_POINTS)
    for i, ev in enumerate(p.event_steps):
        s = np.diff(ev)
        if s.size:
            top = max(top, float(s.max()))
        ax.plot(ev[1:] * p.h, s, ls="none", marker=MARKERS[i % len(MARKERS)],
                ms=3.2 if total < 500 else 1.6, mfc="none", mew=0.7, alpha=0.85,
                color=f"C{i % 10}", rasterized=total > _RASTER_POINTS)
    return top, None


def _steps_bound(ax: Axes, p: StepsPanel, top: float, low: float) -> tuple[float, float]:
    """Theorem 3's :math:`s(k,h)` (34a) and :math:`s^*(h)` (34b) over the points; the y range
    they need."""
    if p.curve is not None:
        k = np.arange(p.curve.size)
        pos = p.curve[p.curve > 0]
        ax.plot(k * p.h, np.where(p.curve > 0, p.curve, np.nan), color="black", lw=1.2,
                zorder=4)
        if pos.size:
            top = max(top, float(pos.max()))
            low = min(low, 0.5 * float(pos.min()))
    if p.s_star is not None:
        if 0 < p.s_star < 1:     # a vacuous bound: room for its label below it
            low = min(low, p.s_star / 30)
        ax.axhline(p.s_star, color="0.3", lw=0.9, ls=(0, (4, 2)), zorder=3)
        ax.annotate(f"$s^*(h)$ = {fmt_num(p.s_star)}", (1.0, p.s_star),
                    xycoords=("axes fraction", "data"), xytext=(-3, -3),
                    textcoords="offset points", ha="right", va="top", fontsize=6.5,
                    annotation_clip=True)
    return top, low


def _steps_frame(ax: Axes, p: StepsPanel, top: float, low: float) -> None:
    """One panel's scale, limits (a decade free at the top for the legend), labels and title."""
    ax.set_yscale("log")
    ax.set_ylim(low, top * (150 if len(p.event_steps) > FEW else 40))
    if every_step(p):    # no point on the axis: no scale either
        ax.yaxis.set_major_locator(NullLocator())
        ax.yaxis.set_minor_locator(NullLocator())
    ax.set_xlim(0, p.steps * p.h)
    ax.set_xlabel(r"event time $t = k_{l+1}h$ (s)")
    ax.set_ylabel(r"inter-event steps $s^i_l$ (steps of $h$)")
    if p.x is not None:
        rel = "<" if p.x < 1 else r"\geq"
        sub = (f"α = {fmt_num(p.alpha or 0.0)}, $\\gamma e^{{\\alpha h}}$ = {p.x:.6f} "
               f"${rel}$ 1" + ("" if p.s_star is not None else ": $s(k,h) \\to 0$"))
        if p.s_star is not None and p.s_star < 1:
            sub += "\n$s^*(h) < 1$: the bound guarantees no step beyond one"
    else:
        sub = "Theorem 3 does not apply (f_i has no envelope (30))"
    ax.set_title(f"{p.name} (h = {fmt_num(p.h)} s, μ = {fmt_num(p.mu)})\n{sub}",
                 fontsize=7.5)
    if p.note:
        ax.text(0.02, 0.03, p.note, transform=ax.transAxes, fontsize=6.5, va="bottom",
                color="#a00000")


def _steps_keys(fig: Figure, axes: Sequence[Axes], panels: Sequence[StepsPanel],
                coloured: list[tuple[Axes, Any, int]]) -> None:
    """The legend (a marker per follower up to :data:`~.style.FEW`, the two bounds) inside the
    first drawn panel, and a colour bar under the coloured swarms."""
    n = max((len(p.event_steps) for p in panels if len(p.event_steps) <= FEW), default=0)
    handles = [
        Line2D([], [], ls="none", marker=MARKERS[i % len(MARKERS)], ms=4, mfc="none",
               mew=0.8, color=f"C{i % 10}", label=f"$s^{{{i + 1}}}_l$ (follower {i + 1})")
        for i in range(n)]
    if any(p.curve is not None for p in panels):
        handles.append(Line2D([], [], color="black", lw=1.2,
                              label="$s(k,h)$ (Theorem 3, eq. (34a))"))
    if any(p.s_star is not None for p in panels):
        handles.append(Line2D([], [], color="0.3", lw=0.9, ls=(0, (4, 2)),
                              label="$s^*(h)$ (eq. (34b))"))
    # a colour bar for the followers under the panels, one under each when their swarms differ
    sizes = {N for _, _, N in coloured}
    bars = [(axes, coloured[0][1], coloured[0][2])] if len(sizes) == 1 else \
        [(ax, pts, N) for ax, pts, N in coloured]
    for under, pts, N in bars:
        cb = fig.colorbar(pts, ax=under, location="bottom", fraction=0.05, pad=0.02,
                          aspect=40 if len(bars) == 1 else 25)
        cb.set_label(f"follower (1..{N}), colour of its $s^i_l$", fontsize=7)
        cb.ax.tick_params(labelsize=6.5)
        cb.locator = MaxNLocator(nbins=8 if len(bars) == 1 else 5, integer=True)
        cb.update_ticks()
    # inside the first panel, above the points (the y range leaves a decade free at the top):
    # a legend outside the panels overlapped the x axis and was clipped at single width
    drawn = [ax for ax, p in zip(axes, panels, strict=True) if not every_step(p)]
    if handles and drawn:
        drawn[0].legend(handles=handles, loc="upper right", ncol=min(len(handles), 2),
                       fontsize=5.5, framealpha=0.85, columnspacing=1.0, handletextpad=0.4)
