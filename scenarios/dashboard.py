"""The live dashboard's look: :func:`render` is a pure function of a :class:`Snapshot`.

One documented colour scale everywhere: **OK** green, **careful** cyan, **warning** yellow,
**critical** red (a bound violation or a dead agent is critical; a deadline miss or a latency
above the step period is a warning; a margin under one step is careful). ``NO_COLOR`` is
respected (rich does), and ``ascii=True`` draws with ASCII only (boxes, sparklines, events).

For a swarm too large for the screen the rows that matter come first — violations, deadline
misses, dead agents, then the most active — and a line counts the rest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from rich import box
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from .dashboard_state import FollowerRow, Snapshot

__all__ = ["ViewOptions", "SORT_KEYS", "render", "sparkline", "LEVELS", "HELP", "row_level"]

#: the colour scale, by level
LEVELS = {"ok": "green", "careful": "cyan", "warning": "yellow", "critical": "bold red"}
#: the sort keys, in the order ``,`` and ``.`` walk through them
SORT_KEYS = ("attention", "id", "events", "margin", "error", "misses", "latency")
_SPARK = "▁▂▃▄▅▆▇█"
_SPARK_ASCII = "_.-~=+*#"

HELP = """\
q        quit (in 'etswarm run' the run goes on to its report; Ctrl-C stops it)
p space  pause / resume the view (the swarm keeps running)
s        save this frame as text and SVG (dashboard-<time>.txt/.svg)
, .      previous / next sort column      r  reverse the order
f        only followers that need attention (violation, miss, dead)
x        clear the alerts                 h ?  this help
colours: green ok, cyan careful (margin < 1 step), yellow warning (deadline miss,
latency p99 above a step), red critical (bound violation, dead agent)"""


@dataclass(frozen=True)
class ViewOptions:
    """How to show a snapshot (the keys change these, never the snapshot)."""

    sort: str = "attention"
    reverse: bool = False
    problems_only: bool = False
    paused: bool = False
    help: bool = False
    ascii: bool = False
    message: str = ""


def _fmt(x: float | None, spec: str = ".3g", none: str = "—") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return none
    return format(x, spec)


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "—"
    m, s = divmod(max(0.0, seconds), 60.0)
    return f"{int(m)}:{s:04.1f}"


def sparkline(values: tuple[float, ...] | list[float], width: int, *, log: bool = False,
              ascii: bool = False) -> str:
    """The last ``width`` values as a one-line bar chart (log scale for data over decades)."""
    chars = _SPARK_ASCII if ascii else _SPARK
    vals = [v for v in values[-width:] if v is not None and math.isfinite(v)]
    if log:
        vals = [math.log10(v) for v in vals if v > 0]
    if not vals:
        return ""
    lo, hi = min(vals), max(vals)
    span = hi - lo or 1.0
    return "".join(chars[min(len(chars) - 1, int((v - lo) / span * (len(chars) - 1) + 0.5))]
                   for v in vals)


def row_level(r: FollowerRow, period_us: float | None) -> str:
    """The colour level of one follower's row."""
    if r.violations or r.state == "dead":
        return "critical"
    if r.misses or (period_us is not None and r.lat_p99_us is not None
                    and r.lat_p99_us > period_us):
        return "warning"
    if r.margin is not None and r.margin < 1.0:
        return "careful"
    return "ok"


def _attention(r: FollowerRow) -> tuple[float, ...]:
    return (-r.violations, -(r.state == "dead"), -r.misses, -r.events, r.id)


_SORT = {
    "attention": _attention,
    "id": lambda r: (r.id,),
    "events": lambda r: (-r.events, r.id),
    "margin": lambda r: (r.margin if r.margin is not None else math.inf, r.id),
    "error": lambda r: (-(r.error or 0.0), r.id),
    "misses": lambda r: (-r.misses, r.id),
    "latency": lambda r: (-(r.lat_p99_us or 0.0), r.id),
}


def _needs_attention(r: FollowerRow) -> bool:
    return bool(r.violations or r.misses or r.state == "dead")


def _header(s: Snapshot, v: ViewOptions, width: int) -> list[RenderableType]:
    frac = s.step / s.steps if s.steps else 0.0
    bar_w = max(8, min(30, width - 90))
    full = int(frac * bar_w)
    bar = ("#" if v.ascii else "█") * full + ("." if v.ascii else "░") * (bar_w - full)
    state = "PAUSED" if v.paused else s.phase
    title = Text.assemble(("etswarm ", "bold"), (s.scenario, "bold cyan"),
                          f"  run {s.run_id}  ", (f"[{s.source}]", "magenta"), "  ",
                          (state, "bold yellow" if v.paused else "bold"))
    period = f"{s.h * (s.time_scale or 0) * 1e3:.3g} ms/step" if s.time_scale else "—"
    line1 = Text(f"t_k = {s.step * s.h:.4g} s   step {s.step} / {s.steps}  [{bar}] "
                 f"{100 * frac:4.1f} %   elapsed {_clock(s.elapsed_s)}  ETA "
                 f"{_clock(s.eta_s)}   h = {s.h:g} s × {_fmt(s.time_scale)} ({period})")
    saving = s.saving
    line2 = Text(f"agents {s.ready}/{s.agents} ready, {s.alive} alive   broadcasts "
                 f"{s.broadcasts} vs {s.periodic} periodic: "
                 f"{_fmt(100 * saving if saving is not None else None, '.2f')} % saved "
                 f"({s.broadcasts * s.message_bytes} B vs {s.periodic * s.message_bytes} B)"
                 + (f"   joined at step {s.joined_at}" if s.joined_at else ""))
    lvl = "critical" if s.violations or s.dead else "warning" if s.misses else "ok"
    line3 = Text.assemble(s.bound_note, "   ",
                          (f"violations {s.violations}", LEVELS["critical" if s.violations
                                                                else "ok"]), "   ",
                          (f"misses {s.misses}", LEVELS["warning" if s.misses else "ok"]),
                          "   ", (f"dead {s.dead}", LEVELS["critical" if s.dead else "ok"]),
                          "   ", (f"max |eta - v| {_fmt(s.max_error, '.3e')}", LEVELS[lvl]))
    return [title, line1, line2, line3]


def _table(s: Snapshot, rows: list[FollowerRow], hidden: int, v: ViewOptions) -> Table:
    period_us = s.h * s.time_scale * 1e6 if s.time_scale else None
    t = Table(box=box.ASCII if v.ascii else box.SIMPLE_HEAD, expand=True, pad_edge=False,
              title=f"followers — sorted by {v.sort}{' (reversed)' if v.reverse else ''}"
                    f"{', needing attention only' if v.problems_only else ''}",
              title_justify="left", title_style="bold")
    for col in ("id", "state", "events", "ev/s", "last s", "min s", "s(k,h)", "margin",
                "|eta-v|", "f_i(t_k)", "misses", "p50 µs", "p99 µs"):
        t.add_column(col, justify="left" if col == "state" else "right", no_wrap=True)
    for r in rows:
        style = LEVELS[row_level(r, period_us)]
        t.add_row(str(r.id), r.state, str(r.events), _fmt(r.rate, ".3g"),
                  _fmt(r.last_step, "d"), _fmt(r.min_step, "d"), _fmt(r.bound, ".4g"),
                  _fmt(r.margin, ".4g"), _fmt(r.error, ".2e"), _fmt(r.threshold, ".2e"),
                  str(r.misses), _fmt(r.lat_p50_us, ".0f"), _fmt(r.lat_p99_us, ".0f"),
                  style=style)
    if hidden:
        t.caption = f"… and {hidden} more followers not shown (no problem among them)" \
            if not any(_needs_attention(r) for r in rows[-1:]) or v.problems_only \
            else f"… and {hidden} more followers not shown"
    return t


def _strip(s: Snapshot, rows: list[FollowerRow], width: int, v: ViewOptions) -> list[Text]:
    """The last events of each shown follower on one shared time axis."""
    cols = max(10, width - 12)
    inter = sorted(r.last_step for r in rows if r.last_step)
    typical = inter[len(inter) // 2] if inter else 50
    span = max(cols, min(s.step, 8 * typical))
    lo = max(0, s.step - span)
    per = max(1.0, span / cols)
    mark, dot = ("*", ".") if v.ascii else ("●", "·")
    out = [Text(f"events, steps {lo}..{s.step} ({per:.3g} steps per column)", style="bold")]
    for r in rows:
        line = [dot] * cols
        for k in r.recent:
            c = int((k - lo) / per)
            if 0 <= c < cols:
                line[c] = mark
        out.append(Text(f"{r.id:>5} |", style="dim") + Text("".join(line),
                                                             style=LEVELS["ok"]))
    return out


def render(s: Snapshot, *, width: int = 120, height: int = 40,
           view: ViewOptions | None = None) -> RenderableType:
    """One frame of the dashboard for a ``width`` × ``height`` terminal."""
    v = view or ViewOptions()
    if v.help:
        return Group(*_header(s, v, width), Text(""), Text(HELP))
    rows = list(s.rows)
    if v.problems_only:
        rows = [r for r in rows if _needs_attention(r)]
    rows.sort(key=_SORT.get(v.sort, _attention), reverse=v.reverse)
    strip_rows = max(0, min(6, (height - 24) // 3))
    alerts = list(s.alerts[:3 if height >= 30 else 1])
    fixed = 4 + 5 + 2 + (strip_rows + 1 if strip_rows else 0) + len(alerts) + 2
    fit = max(1, height - fixed)
    shown, hidden = rows[:fit], max(0, len(rows) - fit)
    parts: list[RenderableType] = [*_header(s, v, width), _table(s, shown, hidden, v)]
    spark_w = max(10, width - 40)
    err = s.error_trend
    e_txt = f"  {_fmt(err[0] if err else None, '.2e')} → {_fmt(err[-1] if err else None, '.2e')}" \
            f" (min {_fmt(min(err) if err else None, '.2e')}, max " \
            f"{_fmt(max(err) if err else None, '.2e')})"
    parts.append(Text.assemble(("max |eta-v| ", "bold"),
                               (sparkline(err, spark_w, log=True, ascii=v.ascii), "cyan"),
                               e_txt))
    bc = s.broadcast_trend
    parts.append(Text.assemble(("broadcasts  ", "bold"),
                               (sparkline(list(map(float, bc)), spark_w, ascii=v.ascii),
                                "cyan"), f"  {bc[-1] if bc else 0} so far"))
    if strip_rows:
        parts += _strip(s, shown[:strip_rows], width, v)
    now = s.wall
    for a in alerts:
        ago = max(0.0, now - a.wall)
        parts.append(Text(f"{time.strftime('%H:%M:%S', time.localtime(a.wall))} "
                          f"({ago:.0f} s ago) {a.text}", style=LEVELS[a.level]))
    keys = "q quit  p pause  s save  , . sort  r reverse  f problems  x clear  h help"
    parts.append(Text(v.message or keys, style="dim"))
    return Group(*parts)
