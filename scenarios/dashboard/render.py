"""The live dashboard's look: :func:`render` is a pure function of a :class:`Snapshot`.

One documented colour scale everywhere: **OK** green, **careful** cyan, **warning** yellow,
**critical** red (a bound violation or a dead agent is critical; a deadline miss, a refused
message or a latency above the step period is a warning; a margin under one step is careful).
``NO_COLOR`` is respected (rich does), and ``ascii=True`` draws with ASCII only (boxes,
sparklines, events). The ``rej`` column counts the messages each follower refused (forged,
malformed, replayed: :mod:`etswarm.protocol.wire.inbound`); the header has the run's total;
``z`` is how far the follower is from the swarm's normal (:mod:`.outliers`).

Nothing is cut: the header's lines wrap between their parts, and on a narrow terminal whole
columns are left out, least important first (:data:`COLUMNS`), with a note of how many and the
width that shows them all. For a swarm too large for the screen the rows that matter come
first — violations, dead agents, then the followers furthest from normal — and a line counts
the rest. Only the rows shown are formatted, and the table is laid out here as plain lines of
text (a ``rich`` table measured and wrapped every cell of every frame: most of a frame's cost).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

from rich.console import Group, RenderableType
from rich.text import Text

from etswarm.protocol.pacing import Pacing
from etswarm.scenarios.dashboard.state import FollowerRow, Snapshot
from etswarm.scenarios.results.numbers import fmt_number

__all__ = ["ViewOptions", "SORT_KEYS", "COLUMNS", "Column", "render", "sparkline", "LEVELS",
           "HELP", "row_level", "layout_columns", "verdict_level"]

#: the colour scale, by level
LEVELS = {"ok": "green", "careful": "cyan", "warning": "yellow", "critical": "bold red"}
#: the sort keys, in the order ``,`` and ``.`` walk through them
SORT_KEYS = ("attention", "id", "events", "margin", "error", "misses", "latency", "rejects")
_SPARK = "▁▂▃▄▅▆▇█"
_SPARK_ASCII = "_.-~=+*#"

HELP = """\
q        quit (in 'etswarm run' the run goes on to its report; Ctrl-C stops it)
p space  pause / resume the view (the swarm keeps running)
s        save this frame as text and SVG (dashboard-<time>.txt/.svg, run directory)
, .      previous / next sort column      r  reverse the order
f        only followers that need attention (violation, dead, or unusual)
x        clear the alerts                 h ?  this help
replay:  + - speed, left/right arrow seek 5 %
z        how far a follower is from the swarm's normal: the largest robust z-score
         of its misses, p99 latency, refusals and event rate (>= 3.5: unusual)
colours: green ok, cyan careful (margin < 1 step), yellow warning (deadline
miss, refused messages, latency p99 above a step), red critical (bound
violation, dead agent)"""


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
    replay: bool = False           # the footer lists the replay's keys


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


def verdict_level(verdict: str) -> str:
    """The colour level of a report's verdict."""
    return {"exact": "ok", "differs": "critical"}.get(verdict, "warning")


def _attention(r: FollowerRow) -> tuple[float, ...]:
    return (-r.violations, -(r.state == "dead"), -r.deviation, -r.misses, -r.rejects,
            -r.events, r.id)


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


def _bytes(n: int) -> str:
    for unit, f in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= f:
            return f"{n / f:.3g} {unit}"
    return f"{n} B"


_ASCII = str.maketrans({"×": "x", "—": "-", "…": "...", "→": "->", "µ": "u", "−": "-",
                        "·": ".", "●": "*", "█": "#", "░": ".", "─": "-", "←": "<-"})

Part = str | tuple[str, str]


class _Lines:
    """Lines of at most ``width`` characters, made of styled parts (ASCII-only if asked)."""

    def __init__(self, width: int, ascii: bool):
        self.width, self.ascii = width, ascii
        self.lines: list[Text] = []

    def text(self, s: str) -> str:
        return s.translate(_ASCII) if self.ascii else s

    def add(self, *parts: Part) -> None:
        """One line; cut with an ellipsis only if it is longer than the screen is wide."""
        t = Text.assemble(*((self.text(p), "") if isinstance(p, str) else
                            (self.text(p[0]), p[1]) for p in parts))
        t.no_wrap, t.overflow = True, "ellipsis"
        t.truncate(self.width, overflow="ellipsis")
        self.lines.append(t)

    def wrap(self, parts: list[Part], sep: str = "   ", indent: str = "  ") -> None:
        """Parts joined by ``sep``, starting a new (indented) line where the next would not
        fit: a header's parts are never cut. A line that fits with one space less between its
        parts (never fewer than two) is kept whole."""
        def size(p: Part) -> int:
            return len(self.text(p if isinstance(p, str) else p[0]))

        total = sum(map(size, parts))
        if len(sep) > 2 and total + len(sep) * (len(parts) - 1) > self.width \
                and total + (len(sep) - 1) * (len(parts) - 1) <= self.width:
            sep = sep[:-1]
        line: list[Part] = []
        used = 0
        for p in parts:
            n = size(p)
            if line and used + len(sep) + n > self.width:
                self.add(*line)
                line, used = [indent], len(indent)
            elif line:
                line.append(sep)
                used += len(sep)
            line.append(p)
            used += n
        if line:
            self.add(*line)


def _header(s: Snapshot, v: ViewOptions, out: _Lines) -> None:
    width = out.width
    state = "PAUSED" if v.paused else s.phase
    out.wrap([(f"etswarm {s.scenario}", "bold cyan"), f"run {s.run_id}",
              (f"[{s.source}]", "magenta"), (state, "bold yellow" if v.paused else "bold"),
              *([f"joined at step {s.joined_at}"] if s.joined_at else [])], sep="  ")
    frac = s.step / s.steps if s.steps else 0.0
    ahead = s.fastest is not None and s.fastest - s.step > max(1, s.steps // 100)
    rest = [f"t_k = {s.step * s.h:.4g} s", f"step {s.step} / {s.steps}"
            + (f" (the fastest agent at {s.fastest})" if ahead else ""),
            f"elapsed {_clock(s.elapsed_s)}", f"ETA {_clock(s.eta_s)}"]
    pct = f"{100 * frac:.1f} %"
    bar_w = min(40, width - sum(map(len, rest)) - len(pct) - 4 * 3 - 3)
    if bar_w >= 10:
        full = int(frac * bar_w)
        pct = f"[{'█' * full}{'░' * (bar_w - full)}] {pct:>6}"
    out.wrap([*rest[:2], pct, *rest[2:]])
    period = f"({Pacing(s.h, s.time_scale).period_ms:.3g} ms per step)" if s.time_scale else ""
    out.wrap([f"pacing h = {s.h:g} s × {_fmt(s.time_scale)}" + (f" {period}" if period else ""),
              f"agents {s.ready}/{s.agents} ready, {s.alive} alive",
              (f"refused {s.rejects}", LEVELS["warning" if s.rejects else "ok"])])
    saving = s.saving
    out.wrap([f"broadcasts {s.broadcasts} vs {s.periodic} periodic:",
              f"{_fmt(100 * saving if saving is not None else None, '.2f')} % saved",
              f"({_bytes(s.broadcasts * s.message_bytes)} vs "
              f"{_bytes(s.periodic * s.message_bytes)})"], sep=" ")
    note = s.bound_note.split(", ")
    out.wrap([p + ("," if k < len(note) - 1 else "") for k, p in enumerate(note)], sep=" ")
    lvl = "critical" if s.violations or s.dead else "warning" if s.misses else "ok"
    out.wrap([(f"bound violations {s.violations}", LEVELS["critical" if s.violations else "ok"]),
              (f"deadline misses {s.misses}", LEVELS["warning" if s.misses else "ok"]),
              (f"dead agents {s.dead}", LEVELS["critical" if s.dead else "ok"]),
              (f"max |eta - v| {_fmt(s.max_error, '.3e')}", LEVELS[lvl])])
    if s.verdict:
        style = LEVELS[verdict_level(s.verdict)]
        words = (s.verdict_reason or "").split()
        out.wrap([(f"verdict: {s.verdict}" + (" —" if words else ""), f"bold {style}"),
                  *[(w, style) for w in words]], sep=" ")


@dataclass(frozen=True)
class Column:
    """A column of the followers' table: its title, how long it is kept as the terminal
    narrows (higher: longer), the width its values usually take, and how a row fills it."""

    name: str
    keep: int
    width: int
    cell: Callable[[FollowerRow, str], str]
    left: bool = False


def _f(x: float | None, spec: str, none: str) -> str:
    return _fmt(x, spec, none)


_STATE = {"running": "run", "waiting": "wait"}

#: the followers' table, in display order; the narrower the terminal the more of the columns
#: with the lowest ``keep`` are left out (p50, ev/s, f_i, last s, min s first)
COLUMNS = (
    Column("id", 100, 4, lambda r, n: str(r.id)),
    Column("state", 99, 5, lambda r, n: _STATE.get(r.state, r.state), left=True),
    Column("events", 95, 6, lambda r, n: str(r.events)),
    Column("ev/s", 20, 5, lambda r, n: _f(r.rate, ".3g", n)),
    Column("last s", 40, 6, lambda r, n: _f(r.last_step, "d", n)),
    Column("min s", 50, 5, lambda r, n: _f(r.min_step, "d", n)),
    Column("s(k,h)", 70, 6, lambda r, n: _f(r.bound, ".4g", n)),
    Column("margin", 90, 6, lambda r, n: _f(r.margin, ".4g", n)),
    Column("|eta-v|", 75, 8, lambda r, n: _f(r.error, ".2e", n)),
    Column("f_i(t_k)", 30, 8, lambda r, n: _f(r.threshold, ".2e", n)),
    Column("misses", 85, 6, lambda r, n: str(r.misses)),
    Column("rej", 60, 3, lambda r, n: str(r.rejects)),
    Column("z", 80, 4, lambda r, n: f"{r.deviation:.1f}" if r.deviation < 1e3 else ">999"),
    Column("p50 µs", 10, 6, lambda r, n: _f(r.lat_p50_us, ".0f", n)),
    Column("p99 µs", 55, 6, lambda r, n: _f(r.lat_p99_us, ".0f", n)),
)
_GAP = 2


def layout_columns(cells: list[dict[str, str]], width: int
                   ) -> tuple[list[tuple[Column, int]], list[Column], int]:
    """The columns that fit ``width`` whole, with their widths (their title's, their widest
    value's and their usual width, whichever is largest), the columns left out, and the width
    that would show every column."""
    widths = {c.name: max(c.width, len(c.name), *(len(x[c.name]) for x in cells))
              for c in COLUMNS}

    def total(cols: list[Column]) -> int:
        return sum(widths[c.name] for c in cols) + _GAP * (len(cols) - 1)

    kept = list(COLUMNS)
    full = total(kept)
    for c in sorted(COLUMNS, key=lambda c: c.keep):
        if total(kept) <= width or len(kept) <= 2:
            break
        kept.remove(c)
    left_out = [c for c in COLUMNS if c not in kept]
    return [(c, widths[c.name]) for c in kept], left_out, full


def _table(s: Snapshot, rows: list[FollowerRow], hidden: list[FollowerRow], v: ViewOptions,
           out: _Lines) -> None:
    period_us = Pacing(s.h, s.time_scale).period_us if s.time_scale else None
    none = "-" if v.ascii else "—"
    cells = [{c.name: c.cell(r, none) for c in COLUMNS} for r in rows]
    cols, left_out, full = layout_columns(cells, out.width)
    spare = out.width - (sum(w for _, w in cols) + _GAP * (len(cols) - 1))
    gap = _GAP + min(2, spare // max(1, len(cols) - 1))
    title = [("followers — sorted by " + v.sort + (" (reversed)" if v.reverse else "")
              + (", needing attention only" if v.problems_only else ""), "bold")]
    if left_out:
        title.append((f"({len(left_out)} column{'s' if len(left_out) > 1 else ''} left out: "
                      f"{full} wide shows all)", "dim"))
    out.wrap(title, sep="  ")

    def line(values: list[str]) -> str:
        return (" " * gap).join(x.ljust(w) if c.left else x.rjust(w)
                                for (c, w), x in zip(cols, values, strict=True))

    names = [out.text(c.name) for c, _ in cols]
    head = line(names)
    out.add((head, "bold"))
    out.add(("-" if v.ascii else "─") * len(head))
    for r, cell in zip(rows, cells, strict=True):
        out.add((line([cell[c.name] for c, _ in cols]), LEVELS[row_level(r, period_us)]))
    if v.problems_only and not rows and not hidden:
        out.add(("no follower needs attention (f: show them all)", "dim"))
    elif hidden:
        if v.problems_only:
            out.add((f"… and {len(hidden)} more needing attention not shown "
                     "(a taller terminal shows more)", "dim"))
        else:
            bad = sum(1 for r in hidden if r.unusual)
            out.add((f"… and {len(hidden)} more followers not shown "
                     + (f"({bad} need attention: press f)" if bad else
                        "(no problem among them)"), "dim"))


def _trends(s: Snapshot, v: ViewOptions, out: _Lines) -> None:
    err = s.error_trend
    first_last = f"  {_fmt(err[0] if err else None, '.2e')} → " \
                 f"{_fmt(err[-1] if err else None, '.2e')}"
    extremes = f" (min {_fmt(min(err) if err else None, '.2e')}, max " \
               f"{_fmt(max(err) if err else None, '.2e')})"
    label = "max |eta-v| "
    spark_w = out.width - len(label) - len(first_last) - len(extremes)
    if spark_w < 10:                        # narrow: the extremes go first
        extremes = ""
        spark_w = max(1, out.width - len(label) - len(first_last))
    out.add((label, "bold"), (sparkline(err, min(spark_w, 200), log=True, ascii=v.ascii),
                              "cyan"), first_last + extremes)
    bc = s.broadcast_trend
    so_far = f"  {bc[-1] if bc else 0} so far"
    spark_w = max(1, min(200, out.width - len(label) - len(so_far), spark_w))
    out.add(("broadcasts  ", "bold"),
            (sparkline(list(map(float, bc)), spark_w, ascii=v.ascii), "cyan"), so_far)


def _strip(s: Snapshot, rows: list[FollowerRow], v: ViewOptions, out: _Lines) -> None:
    """The last events of each shown follower on one shared time axis."""
    cols = max(10, out.width - 12)
    inter = sorted(r.last_step for r in rows if r.last_step)
    typical = inter[len(inter) // 2] if inter else 50
    end = max(s.step, s.fastest or 0)
    span = max(cols, min(end, 8 * typical))
    lo = max(0, end - span)
    per = max(1.0, span / cols)
    mark, dot = ("*", ".") if v.ascii else ("●", "·")
    out.add((f"events, steps {lo}..{end} ({per:.3g} steps per column)", "bold"))
    for r in rows:
        line = [dot] * cols
        for k in r.recent:
            c = int((k - lo) / per)
            if 0 <= c < cols:
                line[c] = mark
        out.add((f"{r.id:>5} |", "dim"), ("".join(line), LEVELS["ok"]))


def _footer(s: Snapshot, v: ViewOptions, out: _Lines) -> None:
    """The message of the moment (wrapped), or the keys that fit (``h help`` always)."""
    if v.message:
        out.wrap([(w, "dim") for w in v.message.split()], sep=" ", indent="")
        return
    keys = ["q quit", "p resume" if v.paused else "p pause", "s save",
            *(["+ - speed", "← → seek"] if v.replay else []), ", . sort",
            "f all" if v.problems_only else "f problems", "r reverse", "x clear"]
    while keys and len("  ".join([*keys, "h help"])) > out.width:
        keys.pop()
    out.add(("  ".join([*keys, "h help"]), "dim"))


def render(s: Snapshot, *, width: int = 120, height: int = 40,
           view: ViewOptions | None = None) -> RenderableType:
    """One frame of the dashboard for a ``width`` × ``height`` terminal (``view.ascii``: ASCII
    characters only): at most ``height`` lines of at most ``width`` characters."""
    v = view or ViewOptions()
    head = _Lines(width, v.ascii)
    _header(s, v, head)
    if v.help:
        for line in HELP.splitlines():
            head.add(line)
        return Group(*head.lines[:height])
    foot = _Lines(width, v.ascii)
    alerts = list(s.alerts[:3 if height >= 30 else 1])
    now = s.wall
    for a in alerts:
        ago = max(0.0, now - a.wall)
        foot.add((f"{time.strftime('%H:%M:%S', time.localtime(a.wall))} "
                  f"({ago:.0f} s ago) {a.text}", LEVELS[a.level]))
    _footer(s, v, foot)
    rows = [r for r in s.rows if r.unusual] if v.problems_only else list(s.rows)
    rows.sort(key=_SORT.get(v.sort, _attention), reverse=v.reverse)
    strip_rows = max(0, min(6, (height - 24) // 3))
    # title, column names, rule, the "and more" line, two trends, the strip
    fixed = len(head.lines) + 1 + 2 + 1 + 2 + (strip_rows + 1 if strip_rows else 0) \
        + len(foot.lines)
    fit = max(1, height - fixed)
    while True:
        shown, hidden = rows[:fit], rows[fit:]
        body = _Lines(width, v.ascii)
        _table(s, shown, hidden, v, body)
        _trends(s, v, body)
        if strip_rows:
            _strip(s, shown[:strip_rows], v, body)
        over = len(head.lines) + len(body.lines) + len(foot.lines) - height
        if over <= 0 or fit == 1:
            break
        fit = max(1, fit - over)          # a title that wrapped, a last line that came
    return Group(*(head.lines + body.lines + foot.lines)[:height])
