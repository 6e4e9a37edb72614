r"""A swarm run's verdict, in one word a script can test and one sentence a person can read.

:func:`judge` reads what the report compared (the swarm against the exact simulator, and
against the replay of the deliveries it saw) and says:

* ``"exact"`` — the swarm equals the exact simulator: the same events at the same steps,
  estimates within the tolerance (late messages, if any, changed nothing);
* ``"exact given its late deliveries"`` — it differs from the ideal run, because messages came
  late, and equals the per-agent reference fed the deliveries as they came: the runtime is
  right, the machine did not keep the pace;
* ``"differs"`` — a difference the late messages do not explain (none came late, the replay
  differs too, or no replay could be made to tell);
* ``"not checked"`` — the comparison could not be made whole: a partial run (only the steps
  every agent made are compared), a follower whose trace is lost (its estimates are unknown),
  no step to compare.

:func:`pace_hint` says what to change when late messages made the difference.
"""

from __future__ import annotations

import math
from typing import Protocol

from etswarm.scenarios.report.parts import (
    Broadcasts,
    Comparison,
    Difference,
    FaultEffect,
    Records,
    RunInfo,
    Timing,
)
from etswarm.scenarios.results.numbers import fmt_number
from etswarm.scenarios.results.summary import EventCounts

__all__ = ["judge", "describe_difference", "pace_hint", "ordinal", "late_words", "VERDICTS",
           "Judged"]

#: the verdicts, best first
VERDICTS = ("exact", "exact given its late deliveries", "differs", "not checked")


class Judged(Protocol):
    """What a verdict reads of a report (:class:`~etswarm.scenarios.report.model.SwarmReport`
    has it)."""

    steps: int
    counts: EventCounts
    timing: Timing
    comparison: Comparison
    broadcasts: Broadcasts
    records: Records
    faults: list[FaultEffect]
    run: RunInfo

    @property
    def late(self) -> int: ...

#: time scales a hint proposes (wall seconds per model second)
_NICE = (1, 2, 3, 5, 10, 20, 30, 50, 100, 200, 300, 500, 1000)


def ordinal(n: int) -> str:
    """``1st``, ``2nd``, ``3rd``, ``4th``, ``11th``, ``21st`` ..."""
    suffix = "th" if 10 <= n % 100 <= 20 else {1: "st", 2: "nd", 3: "rd"}.get(n % 10, "th")
    return f"{n}{suffix}"


def describe_difference(d: Difference, other: str = "the ideal run") -> str:
    """Where the swarm first differs from ``other``, in words."""
    i = d.follower
    if d.what == "events":
        which = (f"follower {i}'s t0 broadcast" if d.event_index == 0 else
                 f"follower {i}'s {ordinal(d.event_index)} event")
        if d.swarm_step is None:
            return f"{which} (at step {d.reference_step} in {other}; the swarm has none)"
        if d.reference_step is None:
            return f"{which} (at step {d.swarm_step} in the swarm; {other} has none)"
        return f"{which} (step {d.swarm_step} in the swarm, {d.reference_step} in {other})"
    if d.what == "estimate":
        return (f"follower {i}'s estimate at step {d.step} (error "
                f"{fmt_number(d.swarm_error)} in the swarm, {fmt_number(d.reference_error)} in "
                f"{other})")
    return f"follower {i}'s final estimate (off by {fmt_number(d.difference, 3)})"


def late_words(r: Judged) -> str:
    """``69 messages came late (60 broadcasts, 9 leader samples)``."""
    b = r.broadcasts
    n, ev, samples = r.late, b.deadline_misses_events, b.deadline_misses_samples
    parts = [f"{ev} broadcast{'s' * (ev != 1)}"] * bool(ev) + \
        [f"{samples} leader sample{'s' * (samples != 1)}"] * bool(samples)
    what = "broadcasts" if not samples else "messages"
    if n == 1:
        return f"1 {what[:-1]} came late" + (f" ({parts[0]})" if samples else "")
    return f"{n} {what} came late" + (f" ({', '.join(parts)})" if samples else "")


def _not_checked(r: Judged) -> str | None:
    """Why the comparison is not whole (``None``: it is)."""
    c = r.comparison
    lost = sorted(int(i) for i, s in r.records.trace_sources.items()
                  if s == "wire" and int(i) > 0)
    if c.compared_steps <= 0:
        return (f"nothing was compared: {c.partial or 'no step was made by every agent'}")
    if r.records.left_out and not c.partial:
        who = ", ".join(sorted(r.records.left_out, key=int))
        return (f"follower{'s' * (len(r.records.left_out) > 1)} {who} left no usable record: "
                "not compared")
    if c.partial:
        return (f"the run is partial ({c.partial}): only its first {c.compared_steps} of "
                f"{r.steps} steps, those every agent made, were compared")
    if lost:
        who = ", ".join(map(str, lost))
        return (f"follower{'s' * (len(lost) > 1)} {who} left no trace (rebuilt from the wire: "
                "its events only, not its estimates)")
    return None


def _outcome(r: Judged) -> tuple[str, str]:
    """The verdict of a whole comparison."""
    c = r.comparison
    if c.matches_reference:
        late = f"; {late_words(r)} without changing anything" if r.late else ""
        return "exact", (f"equals the exact simulator ({c.reference.simulator}): the same "
                         f"{r.counts.total_events} events after t0 at the same steps, estimates "
                         f"within {c.reference.tolerance:g} (relative){late}")
    where = describe_difference(c.first_difference) if c.first_difference is not None \
        else "its estimates"
    if not r.late:
        return "differs", (f"differs from the exact simulator at {where} although no message "
                           "came late")
    if c.matches_replay:
        return "exact given its late deliveries", (
            f"differs from the ideal run at {where} because {late_words(r)}; equals the replay "
            "of the deliveries it saw")
    if c.matches_replay is None:
        why = ("an agent was killed" if any(f.kind == "kill" for f in r.faults)
               or r.records.incidents else "the run is too large for the per-agent replay")
        return "differs", (f"differs from the ideal run at {where}; {late_words(r)}, but no "
                           f"replay of its deliveries could be made ({why}) to tell whether "
                           "that explains it")
    again = describe_difference(c.replay_first_difference, "the replay") \
        if c.replay_first_difference is not None else "its estimates"
    return "differs", (f"differs from the ideal run at {where} ({late_words(r)}) and from the "
                       f"replay of the deliveries it saw at {again}: the late messages do not "
                       "explain it")


def judge(r: Judged) -> tuple[str, str]:
    """``(verdict, verdict_reason)`` of a report (module docstring)."""
    why_not = _not_checked(r)
    if why_not is None:
        return _outcome(r)
    if r.comparison.compared_steps <= 0 or r.comparison.matches_reference is None:
        return "not checked", why_not
    verdict, reason = _outcome(r)
    return "not checked", f"{why_not}; over those it {verdict_phrase(verdict, reason)}"


def verdict_phrase(verdict: str, reason: str) -> str:
    """``reason`` as the rest of a sentence (``... over those it equals ...``)."""
    return reason if verdict != "exact given its late deliveries" else \
        f"{reason} (exact given its late deliveries)"


def _nice_up(x: float) -> float:
    return next((v for v in _NICE if v >= x * (1 - 1e-9)), math.ceil(x))


def pace_hint(r: Judged) -> str | None:
    """``run slower: --time-scale X`` when late messages made the run differ from the ideal
    one: X at least doubles the step period, or makes it twice the slowest 1 % of deliveries
    and timer wake-ups (``None`` when nothing was late or it made no difference)."""
    if not r.late or r.comparison.matches_reference:
        return None
    period_us = r.run.period_ms * 1e3
    worst = max((x for x in (r.timing.latency_us.p99, r.timing.tick_jitter_us.p99)
                 if x is not None), default=0.0)
    factor = max(2.0, 2.0 * worst / period_us) if period_us > 0 else 2.0
    scale = _nice_up(r.run.time_scale * factor)
    slow = f"; the slowest 1 % of deliveries and wake-ups took {fmt_number(worst, 3)} µs" \
        if worst else ""
    return (f"run slower: --time-scale {scale:g} (this run: {r.run.time_scale:g}, "
            f"{r.run.period_ms:.3g} ms per step{slow})")
