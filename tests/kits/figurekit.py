"""Figures at scale, without a swarm: the data of every figure at 4, 20, 200 and 1000 followers
from the exact simulator (swarm traces made up from its events: latencies, misses and tick
lateness drawn from a seeded generator), and the checks a drawn figure must pass — no warning,
a bounded legend, every artist inside the figure.

Used by ``tests/scenarios/test_plots_at_scale.py``; ``python tests/kits/figurekit.py DIR``
writes every figure at every size into ``DIR`` to look at them.
"""

from __future__ import annotations

import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure
from matplotlib.legend import Legend

from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.result import SimulationResult
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.scenarios.library import open_problem
from etswarm.scenarios.plots.swarm import SwarmRecord

ROOT = Path(__file__).resolve().parents[2]
#: followers -> a scenario with that many (the 20 of the dashboard capture, the library's
#: generated swarms); steps kept short: the figures' layout, not the dynamics, is checked
SCENARIOS = {4: ("paper-example-3", 3000), 20: (str(ROOT / "docs/figures/random-20.toml"), 3000),
             200: ("random-200", 1000), 1000: ("random-1000", 400)}
#: a legend never has more entries than this
LEGEND_MAX = 12


def problem(N: int, steps: int | None = None) -> Problem:
    name, k = SCENARIOS[N]
    return open_problem(name, steps=steps or k)[1]


def simulated(N: int, steps: int | None = None) -> tuple[Problem, SimulationResult]:
    p = problem(N, steps)
    return p, simulate(p)


def simulation_args(p: Problem, res: SimulationResult) -> dict[str, Any]:
    """The arguments of :func:`~etswarm.scenarios.plots.summary.draw_simulation`, as
    ``simulate --plot`` and ``report.png`` give them."""
    b = theorem3_bound(p)
    curve = b.s(np.arange(res.steps + 1)) if b is not None and b.applicable else None
    return {"t": np.arange(res.steps + 1) * res.h, "error": res.error,
            "event_steps": list(res.event_steps), "bound": curve, "h": res.h, "title": p.name}


def swarm_record(p: Problem, res: SimulationResult, seed: int = 0) -> SwarmRecord:
    """Follower traces with the simulator's events as broadcasts and made-up receptions: about
    three per broadcast, log-normal latency with a heavy tail, a few late messages (more at the
    followers that hear the leader), tick lateness of a loaded machine."""
    rng = np.random.default_rng(seed)
    K, N = res.steps, p.N
    period_ns = p.h * 5e9
    traces: dict[int, dict[str, Any]] = {}
    for i in range(1, N + 1):
        tx = np.asarray(res.event_steps[i - 1], dtype=np.int64)
        m = 3 * tx.size + (K if i <= 3 else 0)
        sender = np.where(np.arange(m) < (K if i <= 3 else 0), 0, rng.integers(1, N + 1, m))
        send = rng.integers(0, 10**9, m).astype(np.int64) + 1_700_000_000 * 10**9
        lat = (rng.lognormal(6.2, 0.6, m) + (rng.random(m) < 0.01) * 2e4) * 1e3
        late = rng.random(m) < (0.01 if i <= 3 else 0.002)
        traces[i] = {"tx_step": tx, "rx_sender": sender, "rx_step": rng.integers(0, K + 1, m),
                     "rx_send_ns": send, "rx_recv_ns": send + lat.astype(np.int64),
                     "rx_late": late,
                     "tick_late_ns": (rng.lognormal(12.5, 0.5, K + 1)).astype(np.int64),
                     "meta": {"period_ns": period_ns}}
    return SwarmRecord(Path("synthetic"), p, traces)


# ------------------------------------------------------------------------------ checks
def draw_strictly(fig: Figure) -> None:
    """Lay out and draw ``fig`` with every warning an error (matplotlib's "constrained_layout
    not applied" and "Tight layout not applied" among them)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        fig.canvas.draw()


def legends(fig: Figure) -> list[Legend]:
    out = list(fig.legends)
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out.append(ax.get_legend())
    return out


def outside(fig: Figure, tol: float = 1.0) -> list[str]:
    """The visible artists (texts, legends, axes with their labels, colour bars) whose extent
    is not inside the figure, by more than ``tol`` pixels: drawn first."""
    r = fig.canvas.get_renderer()
    W, H = fig.bbox.width, fig.bbox.height
    bad = []
    parts: list[Any] = [*fig.texts, *legends(fig)]
    for ax in fig.axes:
        if ax.get_visible():
            parts += [ax, ax.title, ax._left_title, ax._right_title, ax.xaxis.label,
                      ax.yaxis.label, *ax.texts]
    for a in parts:
        if not a.get_visible() or (hasattr(a, "get_text") and not a.get_text()):
            continue
        bb = a.get_tightbbox(r) if hasattr(a, "get_tightbbox") else a.get_window_extent(r)
        if bb is None or not np.isfinite(bb.bounds).all():
            continue
        if bb.x0 < -tol or bb.y0 < -tol or bb.x1 > W + tol or bb.y1 > H + tol:
            bad.append(f"{type(a).__name__} {getattr(a, 'get_text', lambda: '')()!r} at "
                       f"{tuple(round(v) for v in bb.extents)} outside (0, 0, {W:.0f}, {H:.0f})")
    return bad


def overlapping_texts(fig: Figure) -> list[str]:
    """Pairs of figure-level texts, titles and legends that overlap (tick labels are
    matplotlib's business)."""
    r = fig.canvas.get_renderer()
    parts: list[Any] = [*fig.texts, *legends(fig)]
    for ax in fig.axes:
        if ax.get_visible():
            parts += [ax.title, ax.xaxis.label, ax.yaxis.label]
    boxes = [(a, a.get_window_extent(r)) for a in parts
             if a.get_visible() and (not hasattr(a, "get_text") or a.get_text())]
    bad = []
    for j, (a, ba) in enumerate(boxes):
        for b, bb in boxes[j + 1:]:
            if ba.overlaps(bb) and ba.intersection(ba, bb) is not None:
                ib = ba.intersection(ba, bb)
                if ib.width > 1 and ib.height > 1:
                    bad.append(f"{a!r} overlaps {b!r}")
    return bad


def crowded_ticks(fig: Figure) -> list[str]:
    """Tick labels of one axis that overlap each other (a label per follower at 20 of them)."""
    r = fig.canvas.get_renderer()
    bad = []
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        for axis in (ax.xaxis, ax.yaxis):
            boxes = [t.get_window_extent(r) for t in axis.get_ticklabels()
                     if t.get_visible() and t.get_text()]
            lo, hi = axis.get_view_interval()
            for a, b in zip(boxes, boxes[1:], strict=False):
                ib = a.intersection(a, b)
                if ib is not None and ib.width > 0.5 and ib.height > 0.5:
                    bad.append(f"tick labels overlap on {ax.get_title()[:30]!r} "
                               f"({axis.axis_name}, view {lo:g}..{hi:g})")
                    break
    return bad


def check_figure(fig: Figure) -> None:
    """Draw ``fig`` strictly; legends of at most :data:`LEGEND_MAX` entries; nothing outside
    the figure; no title, label or legend over another, no tick label over its neighbour."""
    draw_strictly(fig)
    for lg in legends(fig):
        n = len(lg.get_texts())
        assert n <= LEGEND_MAX, f"a legend of {n} entries"
    bad = outside(fig) + overlapping_texts(fig) + crowded_ticks(fig)
    assert not bad, "; ".join(bad)


# ------------------------------------------------------------------------------ to look at
def write_all(out: Path, sizes: tuple[int, ...] = (4, 20, 200, 1000)) -> list[Path]:
    """Every figure at every size as ``OUT/<figure>-<N>.png``, and ``steps`` and ``errors`` of
    two swarms of different sizes side by side (``OUT/<figure>-mixed.png``)."""
    import matplotlib.pyplot as plt

    from etswarm.scenarios.plots.sim import draw_errors, draw_steps, error_panel, steps_panel
    from etswarm.scenarios.plots.style import PNG_DPI, paper_style
    from etswarm.scenarios.plots.summary import draw_simulation
    from etswarm.scenarios.plots.swarm import (
        broadcast_data,
        draw_broadcasts,
        draw_latency,
        latency_data,
    )

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for N in sizes:
        p, res = simulated(N)
        rec = swarm_record(p, res)
        with paper_style():
            figs = {"report": lambda p=p, res=res: draw_simulation(**simulation_args(p, res)),
                    "broadcasts": lambda rec=rec: draw_broadcasts(broadcast_data(rec)),
                    "latency": lambda rec=rec: draw_latency(latency_data(rec)),
                    "steps": lambda p=p: draw_steps([steps_panel(p)]),
                    "errors": lambda p=p: draw_errors([error_panel(p)])}
            for name, make in figs.items():
                fig = make()
                problems = []
                try:
                    check_figure(fig)
                except AssertionError as exc:
                    problems.append(str(exc) or repr(exc))
                except Warning as exc:
                    problems.append(f"warning: {exc}")
                path = out / f"{name}-{N}.png"
                fig.savefig(path, dpi=PNG_DPI // 2)
                plt.close(fig)
                print(path, "; ".join(problems) or "ok")
                written.append(path)
    mixed = [problem(N) for N in sizes[-2:]]
    with paper_style():
        for name, fig in (("steps", draw_steps([steps_panel(p) for p in mixed])),
                          ("errors", draw_errors([error_panel(p) for p in mixed]))):
            path = out / f"{name}-mixed.png"
            try:
                check_figure(fig)
                verdict = "ok"
            except (AssertionError, Warning) as exc:
                verdict = str(exc) or repr(exc)
            fig.savefig(path, dpi=PNG_DPI // 2)
            plt.close(fig)
            print(path, verdict)
            written.append(path)
    return written


if __name__ == "__main__":
    write_all(Path(sys.argv[1]), tuple(int(x) for x in sys.argv[2:]) or (4, 20, 200, 1000))
