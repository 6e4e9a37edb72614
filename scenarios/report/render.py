"""The printed report of a swarm run: :func:`render_report`, rich tables of the typed report that
:func:`etswarm.scenarios.report.build.build_report` makes (the object ``--json`` prints), read
by attribute; every number through the one formatter
(:func:`~etswarm.scenarios.results.numbers.fmt_number`), every difference in words
(:func:`~etswarm.scenarios.report.verdict.describe_difference`), the verdict last."""

from __future__ import annotations

from rich.console import Group, RenderableType
from rich.markup import escape
from rich.table import Table
from rich.text import Text

from etswarm.scenarios.report.model import SwarmReport
from etswarm.scenarios.report.parts import Incident
from etswarm.scenarios.report.verdict import describe_difference
from etswarm.scenarios.results.console import rows_shown
from etswarm.scenarios.results.numbers import VACUOUS
from etswarm.scenarios.results.numbers import fmt_number as f

__all__ = ["render_report", "verdict_lines"]

def _yes(ok: bool) -> str:
    return "[green]yes[/]" if ok else "[red]NO[/]"


#: how each verdict is shown
_VERDICT_STYLE = {"exact": "bold green", "exact given its late deliveries": "bold yellow",
                  "differs": "bold red", "not checked": "bold yellow"}


def verdict_lines(r: SwarmReport) -> list[str]:
    """The verdict, its reason and (when late messages made a difference) what to change, as
    rich markup lines: what ``etswarm run`` prints last."""
    style = _VERDICT_STYLE.get(r.verdict, "bold")
    out = [f"verdict: [{style}]{escape(r.verdict)}[/] — {escape(r.verdict_reason)}"]
    hint = r.pace_hint()
    if hint:
        out.append(f"[yellow]hint:[/] {escape(hint)}")
    return out


def _comparison_rows(head: Table, r: SwarmReport) -> None:
    c = r.comparison
    head.add_row("verdict", f"[{_VERDICT_STYLE.get(r.verdict, 'bold')}]{escape(r.verdict)}[/]")
    where = "" if c.first_difference is None else \
        f" — first difference: {escape(describe_difference(c.first_difference))}"
    ok = ("[yellow]not checked[/] (followers left out)" if c.matches_reference is None
          else _yes(c.matches_reference))
    head.add_row("matches reference simulator", ok + where)
    if c.matches_replay is not None:
        rep = _yes(c.matches_replay)
        if c.replay_first_difference is not None:
            rep += (" — first difference: "
                    + escape(describe_difference(c.replay_first_difference, "the replay")))
        head.add_row("… with the late messages as they came", rep)
    if r.forcing is not None and r.forcing.forced:
        head.add_row("[red]forced[/] (--force)", escape("; ".join(r.forcing.forced_reasons)))


def _theorem3_rows(head: Table, r: SwarmReport) -> None:
    t3 = r.theorem3
    head.add_row("gamma, beta, s*(h)", f"{f(t3.gamma, 6)}, {f(t3.beta, 6)}, "
                 f"{escape(t3.s_star_text(6))}")
    if t3.bound_applicable:
        vac = f"; {VACUOUS}" if t3.bound_vacuous else ""
        head.add_row("Theorem 3 bound check", f"{t3.bound_checked} intervals, "
                     f"{t3.bound_violations} violations, min margin "
                     f"{f(t3.bound_min_margin)}{vac}")
    else:
        head.add_row("Theorem 3 bound check", f"not applicable: {escape(t3.bound_reason)}")


def _timing_rows(head: Table, r: SwarmReport) -> None:
    b, lat, tj = r.broadcasts, r.timing.latency_us, r.timing.tick_jitter_us
    head.add_row("deadline misses", f"{r.late} (events {b.deadline_misses_events}, leader "
                 f"samples {b.deadline_misses_samples})")
    head.add_row("delivery latency p50 / p99 / max", f"{f(lat.p50)} / {f(lat.p99)} / "
                 f"{f(lat.max)} µs ({lat.count} messages)")
    head.add_row("tick jitter p50 / p99 / max", f"{f(tj.p50)} / {f(tj.p99)} / {f(tj.max)} µs")


def _incident_text(inc: Incident) -> str:
    noticed = inc.detection_ms
    return (f"agent {inc.agent} {'killed as planned' if inc.planned else 'died'} near step "
            f"{inc.step}: {escape(inc.cause)}"
            + (f", noticed after {noticed:.0f} ms" if noticed is not None else "")
            + (" (restarted)" if inc.restarted else ""))


def _records_rows(head: Table, r: SwarmReport) -> None:
    c = r.comparison
    if c.partial:
        head.add_row("[yellow]partial run[/]", f"{escape(c.partial)}: compared over the "
                     f"{c.compared_steps} steps every agent made")
    for i, why in r.records.left_out.items():
        head.add_row("[yellow]left out[/]", f"follower {i}: {escape(why)}")
    for inc in r.records.incidents:
        head.add_row("[yellow]incident[/]", _incident_text(inc))
    for fx in r.faults:
        eff = ", ".join(f"{k.replace('_', ' ')} {f(v) if isinstance(v, float) else v}"
                        for k, v in fx.effect.to_json().items())
        head.add_row("fault", f"{escape(fx.fault)}: {eff}")
    rj = r.security.rejects
    why = ", ".join(f"{k} {v}" for k, v in rj.by_reason.items() if v)
    who = ", ".join(f"{i}: {e.total}" for i, e in rj.per_agent.items() if e.total)
    head.add_row("messages refused", f"{rj.total}" + (f" ({why}; agents {who or '-'}, runner "
                                                      f"{rj.runner.total})" if rj.total else ""))


def _agents_row(r: SwarmReport) -> tuple[str, str]:
    """How many agents, and how they ran (processes, or tasks of one process)."""
    if r.run.mode == "in-process":
        return "agents (in process)", (f"{r.agents}, tasks of one process over the in-memory "
                                       "network")
    if r.run.mode is None:
        return "agents", str(r.agents)
    return "agents (processes)", str(r.agents)


def _head(r: SwarmReport) -> Table:
    head = Table(title=f"swarm run {escape(r.run.run_id)} — {escape(r.scenario)}",
                 show_header=False, title_justify="left")
    head.add_column("measure")
    head.add_column("value")
    b = r.broadcasts
    head.add_row(*_agents_row(r))
    head.add_row("steps, h, time scale", f"{r.steps}, {r.h:g}, {r.run.time_scale:g} "
                 f"({r.run.pacing_text})")
    _comparison_rows(head, r)
    saving = 100 * b.saving if b.saving is not None else None
    head.add_row("broadcasts sent / periodic", f"{b.sent} / {b.periodic} after t0 "
                 f"(saving {f(saving, 4)} %; plus {b.initial} at t0)")
    head.add_row("bytes sent / periodic", f"{b.bytes_sent} / {b.bytes_periodic} "
                 f"({b.message_bytes} B per message)")
    _theorem3_rows(head, r)
    _timing_rows(head, r)
    head.add_row("final error max_i |eta_i - v|", f(r.final_error))
    _records_rows(head, r)
    return head


def _followers(r: SwarmReport) -> tuple[Table, str | None]:
    per = Table(title="followers: inter-event steps vs Theorem 3 (events after t0)",
                title_justify="left")
    for c in ("id", "events", "s min", "s mean", "s max", "s(k,h) last", "margin min",
              "viol.", "late s min", "s*(h)"):
        per.add_column(c, justify="right")
    s_star = f(r.theorem3.s_star)
    rows, more = rows_shown(r.per_follower, "followers")
    for fo in rows:
        chk = fo.check
        per.add_row(str(fo.follower), str(fo.events), f(fo.min_step), f(fo.mean_step),
                    f(fo.max_step),
                    f(fo.bound_at_events.last if fo.bound_at_events is not None else None),
                    f(chk.min_margin if chk else None), f(chk.violations if chk else None),
                    f(chk.late_min_step if chk else None), s_star)
    return per, more


def _error_table(r: SwarmReport) -> Table:
    err = Table(title="error over time", title_justify="left")
    err.add_column("t", justify="right")
    err.add_column("max_i |eta_i - v|", justify="right")
    for t, e in zip(r.error.t, r.error.max, strict=True):
        err.add_row(f(t), f(e))
    return err


def render_report(report: SwarmReport) -> RenderableType:
    """A rich renderable (tables) of the report, its verdict last."""
    per, more = _followers(report)
    parts: list[RenderableType] = [_head(report), per]
    if more:
        parts.append(Text(more, style="dim"))
    parts.append(_error_table(report))
    parts += [Text.from_markup(line) for line in verdict_lines(report)]
    return Group(*parts)
