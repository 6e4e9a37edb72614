r"""Swarm figures from a run directory: broadcasts (event-triggered against periodic) and the
delivery latency, deadline misses and tick lateness that the agents' traces recorded.

Read from ``RUN/plan.npz`` and ``RUN/agents/agent-<i>.npz`` (keys in
:mod:`etswarm.agents.records.trace`). The broadcast curves count every follower publication
``tx_step`` with the :math:`t_0` event, against periodic broadcasting, which sends :math:`N`
messages at every :math:`t_k` (eq. (11): the ``periodic`` trigger); the title counts them after
:math:`t_0`, as the report does (:mod:`etswarm.protocol.sim.counts`, ``docs/conventions.md``).
Latency is ``rx_recv_ns - rx_send_ns`` of every message a follower received (as
``report.json``'s ``latency_us``); a deadline miss is a message applied after its step
(``rx_late``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.counts import broadcast_saving, periodic_after_t0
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
from etswarm.scenarios.report.rebuild import open_plan, plan_mismatch, read_traces

__all__ = ["SwarmRecord", "open_run", "BroadcastData", "broadcast_data", "draw_broadcasts",
           "LatencyData", "latency_data", "draw_latency"]


@dataclass(frozen=True)
class SwarmRecord:
    """A run directory's plan and the followers' (and, if present, the leader's) traces."""

    path: Path
    problem: Problem
    traces: dict[int, dict[str, Any]]

    @property
    def followers(self) -> list[dict[str, Any]]:
        return [self.traces[i] for i in range(1, self.problem.N + 1)]


def open_run(path: str | Path) -> SwarmRecord:
    """Load a run directory, or explain in one line why ``path`` is not one: the plan and every
    follower's trace, each checked (:mod:`etswarm.scenarios.report.rebuild`); a figure of the
    whole swarm needs all of them, so a refused one is named with its cause."""
    p = Path(path)
    hint = ("give the directory 'etswarm run' wrote (RUN/plan.npz, "
            "RUN/agents/agent-<i>.npz); scenarios are plotted by 'etswarm plot errors|steps|"
            "map|rho'")
    if not p.exists():
        raise SpecError(f"no such run directory; {hint}", source=str(path))
    if not p.is_dir():
        raise SpecError(f"not a run directory (no plan.npz); {hint}", source=str(path))
    problem = open_plan(p)
    ts = read_traces(p, problem)
    if (wrong_plan := plan_mismatch(ts, problem, p)) is not None:
        raise wrong_plan
    bad = sorted(i for i in ts.rejected if 1 <= i <= problem.N and i not in ts.traces)
    if bad:
        raise SpecError(f"{ts.reason(bad[0])}; the figure needs every follower's trace: give "
                        "a run directory whose traces are whole ('etswarm report' shows the "
                        "rest)", source=str(path))
    missing = [i for i in range(1, problem.N + 1) if i not in ts.traces]
    if missing:
        more = f" (and follower(s) {', '.join(map(str, missing[1:]))})" if missing[1:] else ""
        raise SpecError(f"{ts.reason(missing[0])}{more}: no trace for follower {missing[0]} "
                        "(the run did not finish?); give a finished run's directory",
                        source=str(p))
    return SwarmRecord(p, problem, ts.traces)


# ------------------------------------------------------------------------------ broadcasts
@dataclass(frozen=True)
class BroadcastData:
    """Cumulative broadcasts up to each step ``k = 0..K``, per follower, and periodic ones."""

    name: str
    h: float
    cumulative: np.ndarray      # (K + 1, N), follower i's broadcasts at steps <= k

    @property
    def steps(self) -> np.ndarray:
        return np.arange(self.cumulative.shape[0])

    @property
    def total(self) -> np.ndarray:
        return self.cumulative.sum(axis=1)

    @property
    def periodic(self) -> np.ndarray:
        """:math:`N(k+1)`: every follower at every :math:`t_0..t_k`."""
        return self.cumulative.shape[1] * (self.steps + 1)

    def table(self) -> Table:
        N = self.cumulative.shape[1]
        return Table(("step", "t", "periodic", "event_total", *[f"f{i}" for i in range(1, N + 1)]),
                     (self.steps, self.steps * self.h, self.periodic, self.total,
                      *[self.cumulative[:, i] for i in range(N)]))


def broadcast_data(rec: SwarmRecord) -> BroadcastData:
    """Count each follower's ``tx_step`` up to every step of the plan's horizon."""
    K = rec.problem.steps
    cols = []
    for t in rec.followers:
        tx = np.asarray(t["tx_step"], dtype=np.int64)
        tx = tx[(tx >= 0) & (tx <= K)]
        cols.append(np.cumsum(np.bincount(tx, minlength=K + 1)))
    return BroadcastData(rec.problem.name, rec.problem.h, np.stack(cols, axis=1))


def draw_broadcasts(d: BroadcastData, *, width: float = SINGLE) -> Figure:
    """Cumulative broadcasts over model time, log scale: periodic, all followers, and each
    follower (up to :data:`~.style.FEW`; beyond, their spread as quantile bands with the three
    busiest named), the legend below the axes."""
    N = d.cumulative.shape[1]
    fig, ax = new_figure(width, 0.75 * width + (0.55 if N > FEW else 0.2))
    ax = ax[0, 0]
    t = d.steps * d.h
    ax.plot(t, d.periodic, color="black", ls=(0, (4, 2)), lw=1.1,
            label=f"periodic ({N} per step)")
    ax.plot(t, d.total, color="#c8102e", lw=1.6, drawstyle="steps-post",
            label="event-triggered, all followers")
    if N <= FEW:
        for i in range(N):
            ax.plot(t, d.cumulative[:, i], lw=0.8, drawstyle="steps-post", color=f"C{i % 10}",
                    ls=("-", "--", "-.", ":")[i % 4], label=f"follower {i + 1}")
    else:
        quantile_bands(ax, t, d.cumulative, what="per follower", log=True, step=True)
        for j, i in enumerate(extremes(d.cumulative[-1].astype(float), 3)):
            ax.plot(t, d.cumulative[:, i], lw=0.7, drawstyle="steps-post", color=f"C{j + 1}",
                    label=f"busiest #{j + 1}: follower {i + 1} ({int(d.cumulative[-1, i])})")
    ax.set_yscale("log")
    ax.set_xlim(0, t[-1] if t.size > 1 else d.h)
    ax.set_ylim(0.7, 2 * float(d.periodic[-1]))
    ax.set_xlabel("model time $t_k = kh$ (s)")
    ax.set_ylabel(r"broadcasts sent at $t_0 \ldots t_k$")
    N, K = d.cumulative.shape[1], d.cumulative.shape[0] - 1
    t0 = int(d.total[0])
    sent = int(d.total[-1]) - t0                     # after t0, as the report counts them
    saving = broadcast_saving(sent, N, K)
    ax.set_title(f"{d.name}\n{sent} broadcasts after t0 vs {periodic_after_t0(N, K)} periodic\n"
                 f"({fmt_num(100 * saving if saving is not None else None)} % saved; "
                 f"plus {t0} at t0)", fontsize=7.5)
    fig.legend(loc="outside lower center", ncol=2, frameon=False, columnspacing=1.2,
               handlelength=1.5)
    return fig


# ------------------------------------------------------------------------------ latency
@dataclass(frozen=True)
class LatencyData:
    """Delivery latencies (µs), deadline misses per follower and tick lateness (µs)."""

    name: str
    h: float
    receiver: np.ndarray        # per received message (follower id)
    sender: np.ndarray
    rx_step: np.ndarray
    latency_us: np.ndarray
    late_events: np.ndarray     # (N,) broadcasts of followers applied late, per receiver
    late_samples: np.ndarray    # (N,) leader samples applied late, per receiver
    tick_agent: np.ndarray
    tick_step: np.ndarray
    tick_late_us: np.ndarray
    period_us: float            # wall-clock length of a step (h times the time scale)

    @property
    def p50(self) -> float:
        return float(np.percentile(self.latency_us, 50)) if self.latency_us.size else np.nan

    @property
    def p99(self) -> float:
        return float(np.percentile(self.latency_us, 99)) if self.latency_us.size else np.nan

    def table(self) -> Table:
        """Long format: ``quantity, agent, sender, step, value``."""
        N = self.late_events.size
        ids = np.arange(1, N + 1)
        none = [None] * N
        parts: list[tuple[str, Column, Column, Column, Column]] = [
            ("latency_us", self.receiver, self.sender, self.rx_step, self.latency_us),
            ("late_events", ids, none, none, self.late_events),
            ("late_samples", ids, none, none, self.late_samples),
            ("tick_late_us", self.tick_agent, [None] * self.tick_step.size, self.tick_step,
             self.tick_late_us),
            ("latency_p50_us", [None], [None], [None], [self.p50]),
            ("latency_p99_us", [None], [None], [None], [self.p99]),
        ]
        cols: list[list[Any]] = [[] for _ in range(5)]
        for q, a, s, k, v in parts:
            cols[0] += [q] * len(v)
            for c, x in zip(cols[1:], (a, s, k, v), strict=True):
                c += list(x)
        return Table(("quantity", "agent", "sender", "step", "value"), tuple(cols))


def latency_data(rec: SwarmRecord) -> LatencyData:
    """Every follower's received messages, misses and ticks (the leader's ticks too)."""
    rcv, snd, stp, lat = [], [], [], []
    late_e, late_s = [], []
    for i, t in enumerate(rec.followers, start=1):
        d = (np.asarray(t["rx_recv_ns"], dtype=np.int64)
             - np.asarray(t["rx_send_ns"], dtype=np.int64)) / 1e3
        ok = np.isfinite(d) & (d >= 0)           # clock skew across hosts: as report.json
        rcv.append(np.full(int(ok.sum()), i))
        snd.append(np.asarray(t["rx_sender"])[ok])
        stp.append(np.asarray(t["rx_step"])[ok])
        lat.append(d[ok])
        late = np.asarray(t["rx_late"], dtype=bool)
        sender = np.asarray(t["rx_sender"])
        late_e.append(int(np.sum(late & (sender > 0))))
        late_s.append(int(np.sum(late & (sender == 0))))
    ta, ts, tl = [], [], []
    for a in sorted(rec.traces):
        tick = np.asarray(rec.traces[a]["tick_late_ns"], dtype=np.int64)
        k = np.flatnonzero(tick >= 0)
        ta.append(np.full(k.size, a))
        ts.append(k)
        tl.append(tick[k] / 1e3)
    cat = np.concatenate
    return LatencyData(rec.problem.name, rec.problem.h, cat(rcv), cat(snd), cat(stp), cat(lat),
                       np.array(late_e), np.array(late_s), cat(ta), cat(ts), cat(tl),
                       float(rec.followers[0]["meta"].get("period_ns", np.nan)) / 1e3)


def _log_hist(ax: Axes, x: np.ndarray, color: str, what: str) -> str:
    """Histogram on log axes; the values at 0 (not on them) counted in the returned note."""
    pos = x[x > 0]
    zeros = int(x.size - pos.size)
    ax.set_ylabel(f"{what} (count)")
    if not pos.size:
        ax.set_xticks([])
        ax.set_yticks([])
        ax.text(0.5, 0.5, f"all {x.size} {what} at 0 µs" if x.size else f"no {what}",
                transform=ax.transAxes, ha="center", va="center")
        return ""
    lo, hi = float(pos.min()), float(pos.max())
    bins = np.geomspace(lo / 1.05, hi * 1.05, 41) if hi > lo else \
        np.geomspace(lo / 1.5, lo * 1.5, 3)
    counts, _, _ = ax.hist(pos, bins=list(bins), color=color, alpha=0.8, lw=0)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_ylim(0.7, 20 * float(np.max(counts)))    # the top decade for the legend
    return f"\n{zeros} at 0 µs, not on the log axis" if zeros else ""


#: up to this many receiving followers panel (b) labels each bar with its id; beyond, it
#: names the three with the most misses in the legend's title
BAR_LABELS = 10
#: beyond this many receiving followers panel (b) draws filled steps, not bars
BAR_STAIRS = 100


def draw_latency(d: LatencyData, *, width: float = DOUBLE) -> Figure:
    """Three panels: latency histogram with p50/p99, misses per follower (the three with the
    most named above a large swarm's bars), tick lateness against the length of a step."""
    row = width > 5
    fig, axes = new_figure(width, 2.75 if row else 7.2, 1 if row else 3, 3 if row else 1)
    a1, a2, a3 = axes.flat
    zeros = _log_hist(a1, d.latency_us, "C0", "messages")
    for q, v, ls, c in (("p50", d.p50, "--", "C1"), ("p99", d.p99, "-.", "#c8102e")):
        if np.isfinite(v) and v > 0:
            a1.axvline(v, color=c, ls=ls, lw=1.0, label=f"{q} = {fmt_num(v, 3)} µs")
        elif np.isfinite(v):
            a1.plot([], [], color=c, ls=ls, lw=1.0, label=f"{q} = 0 µs")
    if a1.get_legend_handles_labels()[0]:
        a1.legend(loc="upper left")
    a1.set_xlabel("delivery latency (µs)")
    a1.set_title(f"(a) publish to receive: {d.latency_us.size} messages{zeros}")
    N = d.late_events.size
    ids = np.arange(1, N + 1)
    late = d.late_events + d.late_samples
    if N <= BAR_STAIRS:
        width_bar = 0.8
        a2.bar(ids, d.late_events, width_bar, color="C0", lw=0, label="follower broadcasts")
        a2.bar(ids, d.late_samples, width_bar, bottom=d.late_events, color="C1", lw=0,
               label="leader samples")
    else:                    # a bar of a pixel or less each: filled steps, stacked
        edges = np.arange(N + 1) + 0.5
        a2.stairs(late, edges, fill=True, color="C1", lw=0, label="leader samples")
        a2.stairs(d.late_events, edges, fill=True, color="C0", lw=0,
                  label="follower broadcasts")
    pad = 0.5 + 0.015 * N                    # the first and last bars clear of the axes
    a2.set_xlim(0.5 - pad, N + 0.5 + pad)
    title = None
    if N <= BAR_LABELS:
        a2.set_xticks(ids)
    else:                    # a tick per follower overlapped: automatic ticks, the worst named
        a2.xaxis.set_major_locator(MaxNLocator(nbins=5, integer=True))
        top = [i for i in extremes(late.astype(float), 3) if late[i] > 0]
        if top:
            title = "most: " + ", ".join(f"{i + 1} ({int(late[i])})" for i in top)
    a2.set_xlabel("receiving follower")
    a2.set_ylabel("messages applied late (count)")
    total = int(late.sum())
    a2.set_title(f"(b) deadline misses (rx_late): {total}")
    handles, labels = a2.get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda j: labels[j] != "follower broadcasts")
    a2.legend([handles[j] for j in order], [labels[j] for j in order], loc="upper right",
              title=title, title_fontsize=6.5)
    a2.set_ylim(0, max(1.0, 1.6 * float(late.max(initial=0))))
    a2.grid(axis="x", visible=False)
    zeros = _log_hist(a3, d.tick_late_us, "C2", "ticks")
    if np.isfinite(d.period_us) and d.tick_late_us.size and (d.tick_late_us > 0).any():
        a3.axvline(d.period_us, color="black", ls=":", lw=1.0,
                   label=f"one step = {fmt_num(d.period_us)} µs")
        a3.legend(loc="upper left")
    a3.set_xlabel("tick lateness after $t_k$ (µs)")
    a3.set_title(f"(c) step timer: {d.tick_late_us.size} ticks{zeros}")
    fig.suptitle(f"{d.name}: swarm delivery and timing", fontsize=8.5)
    return fig
