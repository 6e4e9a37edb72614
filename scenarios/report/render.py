"""The printed report of a swarm run: :func:`render_report`, rich tables of the dict that
:func:`etswarm.scenarios.report.build.build_report` makes (the same object as ``--json``)."""

from __future__ import annotations

import math
from typing import Any

__all__ = ["render_report", "ROWS_MAX", "rows_shown"]

#: a printed table lists at most this many rows (per follower, per eigen-pair); --json has all
ROWS_MAX = 40


def rows_shown(rows: list[Any], what: str) -> tuple[list[Any], str | None]:
    """The first :data:`ROWS_MAX` ``rows`` and a note on the rest (``None`` if none is left
    out): printing a thousand rows took seconds and no one reads them."""
    if len(rows) <= ROWS_MAX:
        return rows, None
    return rows[:ROWS_MAX], (f"... and {len(rows) - ROWS_MAX} more {what} (--json lists all "
                             f"{len(rows)})")


def _fmt(x: Any, fmt: str = ".4g") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return format(x, fmt)


def render_report(report: dict[str, Any]) -> Any:
    """A rich renderable (tables) of the report."""
    from rich.console import Group
    from rich.table import Table

    r, f = report, _fmt
    head = Table(title=f"swarm run {r['run']['run_id']} — {r['scenario']}", show_header=False,
                 title_justify="left")
    head.add_column("measure")
    head.add_column("value")
    b = r["broadcasts"]
    lat, tj = r["latency_us"], r["tick_jitter_us"]
    ok = ("[yellow]not checked[/] (followers left out)" if r["matches_reference"] is None
          else "[green]yes[/]" if r["matches_reference"] else "[red]NO[/]")
    where = "" if r["first_difference"] is None else f" — first difference: {r['first_difference']}"
    head.add_row("agents (processes)", str(r["agents"]))
    head.add_row("steps, h, time scale", f"{r['steps']}, {r['h']:g}, "
                 f"{r['run']['time_scale']:g} ({r['run']['period_ms']:.3g} ms per step)")
    head.add_row("matches reference simulator", ok + where)
    if r.get("matches_replay") is not None:
        rep = "[green]yes[/]" if r["matches_replay"] else "[red]NO[/]"
        if r.get("replay_first_difference") is not None:
            rep += f" — first difference: {r['replay_first_difference']}"
        head.add_row("… with the late messages as they came", rep)
    if r.get("forced"):
        head.add_row("[red]forced[/] (--force)", "; ".join(r.get("forced_reasons", [])))
    saving = 100 * b["saving"] if b["saving"] is not None else None
    head.add_row("broadcasts sent / periodic", f"{b['sent']} / {b['periodic']} "
                 f"(saving {f(saving, '.2f')} %; plus {b['initial']} at t0)")
    head.add_row("bytes sent / periodic", f"{b['bytes_sent']} / {b['bytes_periodic']} "
                 f"({b['message_bytes']} B per message)")
    head.add_row("gamma, beta, s*(h)", f"{f(r['gamma'], '.6g')}, {f(r['beta'], '.6g')}, "
                 f"{f(r['s_star'], '.6g')}")
    if r.get("bound_applicable"):
        head.add_row("Theorem 3 bound check", f"{r['bound_checked']} intervals, "
                     f"{r['bound_violations']} violations, min margin "
                     f"{f(r.get('bound_min_margin'))}")
    else:
        head.add_row("Theorem 3 bound check", f"not applicable: {r.get('bound_reason')}")
    head.add_row("deadline misses", f"{r['deadline_misses']} (events "
                 f"{b['deadline_misses_events']}, leader samples {b['deadline_misses_samples']})")
    head.add_row("delivery latency p50 / p99 / max", f"{f(lat['p50'], '.1f')} / "
                 f"{f(lat['p99'], '.1f')} / {f(lat['max'], '.1f')} µs ({lat['count']} messages)")
    head.add_row("tick jitter p50 / p99 / max", f"{f(tj['p50'], '.1f')} / {f(tj['p99'], '.1f')} "
                 f"/ {f(tj['max'], '.1f')} µs")
    head.add_row("final error max_i |eta_i - v|", f(r["final_error"], ".3e"))
    if r.get("partial"):
        head.add_row("[yellow]partial run[/]", f"{r['partial']}: compared over the "
                     f"{r['compared_steps']} steps every agent made")
    for i, why in (r.get("left_out") or {}).items():
        head.add_row("[yellow]left out[/]", f"follower {i}: {why}")
    for inc in r.get("incidents") or ():
        noticed = inc.get("detection_ms")
        head.add_row("[yellow]incident[/]", f"agent {inc['agent']} "
                     f"{'killed as planned' if inc['planned'] else 'died'} near step "
                     f"{inc['step']}: {inc['cause']}"
                     + (f", noticed after {noticed:.0f} ms" if noticed is not None else "")
                     + (" (restarted)" if inc.get("restarted") else ""))
    for fx in r.get("faults") or ():
        eff = ", ".join(f"{k} {f(v) if isinstance(v, float) else v}"
                        for k, v in fx["effect"].items())
        head.add_row("fault", f"{fx['fault']}: {eff}")
    rj = r.get("rejects")
    if rj is not None:
        why = ", ".join(f"{k} {v}" for k, v in rj["by_reason"].items() if v)
        who = ", ".join(f"{i}: {e['total']}" for i, e in rj["per_agent"].items() if e["total"])
        head.add_row("messages refused", f"{rj['total']}" + (f" ({why}; agents {who or '-'}, "
                                                            f"runner {rj['runner']['total']})"
                                                            if rj["total"] else ""))

    per = Table(title="followers: inter-event steps vs Theorem 3", title_justify="left")
    for c in ("id", "events", "s min", "s mean", "s max", "s(k,h) last", "margin min",
              "viol.", "late s min", "s*(h)"):
        per.add_column(c, justify="right")
    for fo in r["per_follower"]:
        per.add_row(str(fo["follower"]), str(fo["events"] - 1), f(fo.get("min_step"), "d"),
                    f(fo.get("mean_step"), ".1f"), f(fo.get("max_step"), "d"),
                    f(fo.get("bound_at_events", {}).get("last"), ".3f"),
                    f(fo.get("min_margin"), ".3f"), f(fo.get("violations"), "d"),
                    f(fo.get("late_min_step"), "d"), f(r["s_star"], ".3f"))

    err = Table(title="error over time", title_justify="left")
    err.add_column("t", justify="right")
    err.add_column("max_i |eta_i - v|", justify="right")
    for t, e in zip(r["error"]["t"], r["error"]["max"], strict=True):
        err.add_row(f"{t:.4g}", f(e, ".3e"))
    return Group(head, per, err)
