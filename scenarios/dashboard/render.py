"""The live dashboard's look: :func:`render` is a pure function of a :class:`Snapshot`.

One documented colour scale everywhere: **OK** green, **careful** cyan, **warning** yellow,
**critical** red (a bound violation or a dead agent is critical; a deadline miss, a refused
message or a latency above the step period is a warning; a margin under one step is careful).
``NO_COLOR`` is respected (rich does), and ``ascii=True`` draws with ASCII only (boxes,
sparklines, events). The ``rej`` column counts the messages each follower refused (forged,
malformed, replayed: :mod:`etswarm.protocol.wire.inbound`); the header has the run's total.

For a swarm too large for the screen the rows that matter come first — violations, deadline
misses, dead agents, refused messages, then the most active — and a line counts the rest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from rich import box
from rich.console import Group, RenderableType
from rich.table import Table
from rich.text import Text

from etswarm.protocol.pacing import Pacing
from etswarm.scenarios.dashboard.state import FollowerRow, Snapshot
from etswarm.scenarios.results.numbers import fmt_number

__all__ = ["ViewOptions", "SORT_KEYS", "render", "sparkline", "LEVELS", "HELP", "row_level"]

#: the colour scale, by level
LEVELS = {"ok": "green", "careful": "cyan", "warning": "yellow", "critical": "bold red"}
#: the sort keys, in the order ``,`` and ``.`` walk through them
SORT_KEYS = ("attention", "id", "events", "margin", "error", "misses", "latency", "rejects")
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
refused messages, latency p99 above a step), red critical (bound violation, dead agent)"""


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
    if spec.startswith(".") and spec.endswith("g"):     # the one number formatter
        return fmt_number(x, int(spec[1:-1]), none=none)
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
    if r.misses or r.rejects or (period_us is not None and r.lat_p99_us is not None
                    and r.lat_p99_us > period_us):
        return "warning"
    if r.margin is not None and r.margin < 1.0:
        return "careful"
    return "ok"


def _attention(r: FollowerRow) -> tuple[float, ...]:
    return (-r.violations, -(r.state == "dead"), -r.misses, -r.rejects, -r.events, r.id)


_SORT = {
    "attention": _attention,
    "id": lambda r: (r.id,),
    "events": lambda r: (-r.events, r.id),
    "margin": lambda r: (r.margin if r.margin is not None else math.inf, r.id),
    "error": lambda r: (-(r.error or 0.0), r.id),
    "misses": lambda r: (-r.misses, r.id),
    "latency": lambda r: (-(r.lat_p99_us or 0.0), r.id),
    "rejects": lambda r: (-r.rejects, r.id),
}


def _needs_attention(r: FollowerRow) -> bool:
    return bool(r.violations or r.misses or r.rejects or r.state == "dead")


def _bytes(n: int) -> str:
    for unit, f in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n} B"


def _line(*parts: str | tuple[str, str]) -> Text:
    t = Text.assemble(*parts)
    t.no_wrap, t.overflow = True, "ellipsis"
    return t


def _header(s: Snapshot, v: ViewOptions, width: int) -> list[RenderableType]:
    frac = s.step / s.steps if s.steps else 0.0
    bar_w = max(10, min(40, width - 80))
    full = int(frac * bar_w)
    bar = ("#" if v.ascii else "█") * full + ("." if v.ascii else "░") * (bar_w - full)
    state = "PAUSED" if v.paused else s.phase
    title = _line(("etswarm ", "bold"), (s.scenario, "bold cyan"), f"  run {s.run_id}  ",
                  (f"[{s.source}]", "magenta"), "  ",
                  (state, "bold yellow" if v.paused else "bold"),
                  f"   joined at step {s.joined_at}" if s.joined_at else "")
    line1 = _line(f"t_k = {s.step * s.h:.4g} s   step {s.step} / {s.steps}  [{bar}] "
                  f"{100 * frac:4.1f} %   elapsed {_clock(s.elapsed_s)}   ETA {_clock(s.eta_s)}")
    period = f" ({Pacing(s.h, s.time_scale).period_ms:.3g} ms per step)" if s.time_scale else ""
    saving = s.saving
    refused = f"refused {s.rejects}"
    agents = f"agents {s.ready}/{s.agents} ready, {s.alive} alive   "
    pacing = f"pacing h = {s.h:g} s × {_fmt(s.time_scale)}{period}   "
    if len(pacing) + len(agents) + len(refused) > width:    # narrow: the period goes first
        pacing = f"pacing h = {s.h:g} s × {_fmt(s.time_scale)}   "
    line2 = _line(pacing, agents, (refused, LEVELS["warning" if s.rejects else "ok"]))
    line2b = _line(f"broadcasts {s.broadcasts} vs {s.periodic} periodic: "
                   f"{_fmt(100 * saving if saving is not None else None, '.2f')} % saved "
                   f"({_bytes(s.broadcasts * s.message_bytes)} vs "
                   f"{_bytes(s.periodic * s.message_bytes)})")
    lvl = "critical" if s.violations or s.dead else "warning" if s.misses else "ok"
    line3 = _line(s.bound_note)
    line4 = _line((f"bound violations {s.violations}",
                   LEVELS["critical" if s.violations else "ok"]), "   ",
                  (f"deadline misses {s.misses}", LEVELS["warning" if s.misses else "ok"]),
                  "   ", (f"dead agents {s.dead}", LEVELS["critical" if s.dead else "ok"]),
                  "   ", (f"max |eta - v| {_fmt(s.max_error, '.3e')}", LEVELS[lvl]))
    return [title, line1, line2, line2b, line3, line4]


_COLUMNS = ("id", "state", "events", "ev/s", "last s", "min s", "s(k,h)", "margin",
            "|eta-v|", "f_i(t_k)", "misses", "rej", "p50 µs", "p99 µs")
#: the columns left out on narrower terminals, least important first
_DROP = ("p50 µs", "ev/s", "f_i(t_k)", "last s", "min s")
_STATE = {"running": "run", "waiting": "wait"}


def _columns(width: int) -> tuple[str, ...]:
    cols = list(_COLUMNS)
    need = 124
    for c in _DROP:
        if width >= need:
            break
        cols.remove(c)
        need -= 11
    return tuple(cols)


def _cells(r: FollowerRow, none: str) -> dict[str, str]:
    def f(x: float | None, spec: str) -> str:
        return _fmt(x, spec, none)

    return {"id": str(r.id), "state": _STATE.get(r.state, r.state), "events": str(r.events),
            "ev/s": f(r.rate, ".3g"), "last s": f(r.last_step, "d"),
            "min s": f(r.min_step, "d"), "s(k,h)": f(r.bound, ".4g"),
            "margin": f(r.margin, ".4g"), "|eta-v|": f(r.error, ".2e"),
            "f_i(t_k)": f(r.threshold, ".2e"), "misses": str(r.misses), "rej": str(r.rejects),
            "p50 µs": f(r.lat_p50_us, ".0f"), "p99 µs": f(r.lat_p99_us, ".0f")}


def _table(s: Snapshot, rows: list[FollowerRow], hidden: list[FollowerRow], v: ViewOptions,
           width: int) -> Table:
    period_us = Pacing(s.h, s.time_scale).period_us if s.time_scale else None
    t = Table(box=box.ASCII if v.ascii else box.SIMPLE_HEAD, expand=True, pad_edge=False,
              show_edge=False,
              title=f"followers — sorted by {v.sort}{' (reversed)' if v.reverse else ''}"
                    f"{', needing attention only' if v.problems_only else ''}",
              title_justify="left", title_style="bold")
    cols = _columns(width)
    for col in cols:
        name = col.replace("µ", "u") if v.ascii else col
        t.add_column(name, justify="left" if col == "state" else "right", no_wrap=True)
    for r in rows:
        cells = _cells(r, "-" if v.ascii else "—")
        t.add_row(*(cells[c] for c in cols), style=LEVELS[row_level(r, period_us)])
    if hidden:
        bad = sum(1 for r in hidden if _needs_attention(r))
        t.caption = f"… and {len(hidden)} more followers not shown" + (
            f" ({bad} need attention: press f)" if bad else " (no problem among them)")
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
        out.append(_line((f"{r.id:>5} |", "dim"), ("".join(line), LEVELS["ok"])))
    return out


_ASCII = str.maketrans({"×": "x", "—": "-", "…": "...", "→": "->", "µ": "u", "−": "-"})


def _ascii(parts: list[RenderableType]) -> list[RenderableType]:
    for p in parts:
        if isinstance(p, Text):
            p.plain = p.plain.translate(_ASCII)
        elif isinstance(p, Table):
            if isinstance(p.title, str):
                p.title = p.title.translate(_ASCII)
            if isinstance(p.caption, str):
                p.caption = p.caption.translate(_ASCII)
    return parts


def render(s: Snapshot, *, width: int = 120, height: int = 40,
           view: ViewOptions | None = None) -> RenderableType:
    """One frame of the dashboard for a ``width`` × ``height`` terminal (``view.ascii``: ASCII
    characters only)."""
    v = view or ViewOptions()
    if v.ascii:
        return Group(*_ascii(list(_render(s, width, height, v).renderables)))
    return _render(s, width, height, v)


def _render(s: Snapshot, width: int, height: int, v: ViewOptions) -> Group:
    if v.help:
        return Group(*_header(s, v, width), Text(""), Text(HELP))
    rows = list(s.rows)
    if v.problems_only:
        rows = [r for r in rows if _needs_attention(r)]
    rows.sort(key=_SORT.get(v.sort, _attention), reverse=v.reverse)
    strip_rows = max(0, min(6, (height - 24) // 3))
    alerts = list(s.alerts[:3 if height >= 30 else 1])
    fixed = 6 + 3 + 2 + (strip_rows + 1 if strip_rows else 0) + len(alerts) + 2
    fit = max(1, height - fixed)
    shown, hidden = rows[:fit], rows[fit:]
    parts: list[RenderableType] = [*_header(s, v, width), _table(s, shown, hidden, v, width)]
    spark_w = max(10, width - 40)
    err = s.error_trend
    e_txt = f"  {_fmt(err[0] if err else None, '.2e')} → {_fmt(err[-1] if err else None, '.2e')}" \
            f" (min {_fmt(min(err) if err else None, '.2e')}, max " \
            f"{_fmt(max(err) if err else None, '.2e')})"
    parts.append(_line(("max |eta-v| ", "bold"),
                       (sparkline(err, spark_w, log=True, ascii=v.ascii), "cyan"), e_txt))
    bc = s.broadcast_trend
    parts.append(_line(("broadcasts  ", "bold"),
                       (sparkline(list(map(float, bc)), spark_w, ascii=v.ascii), "cyan"),
                       f"  {bc[-1] if bc else 0} so far"))
    if strip_rows:
        parts += _strip(s, shown[:strip_rows], width, v)
    now = s.wall
    for a in alerts:
        ago = max(0.0, now - a.wall)
        parts.append(_line((f"{time.strftime('%H:%M:%S', time.localtime(a.wall))} "
                            f"({ago:.0f} s ago) {a.text}", LEVELS[a.level])))
    keys = "q quit  p pause  s save  , . sort  r reverse  f problems  x clear  h help"
    parts.append(Text(v.message or keys, style="dim"))
    return Group(*parts)
