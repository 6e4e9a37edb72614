"""What a 2-core machine can run (issue 16): the capacity table, the figure a user reads before
choosing h and N.

For 50, 200, 500 and 1000 followers on random digraphs (``tests/kits/swarmkit.py``: a spanning
tree from the leader plus N random edges, seed 11) with Example 3's parameters (S a rotation,
h = 1 ms in the model, exponential trigger sigma 0.2, alpha 0.25), a packed swarm (``auto``
agents per process) runs 400 steps at each wall period of the ladder 1, 2, 5, 10, 20, 50 ms
(the time scale paces the model's step to it), from the shortest up, until one keeps its
deadlines: at most 0.5 % of the receptions late. That period is the table's entry, with the CPU
per follower-step (host processes' CPU over the steps, over followers x steps) and the peak
resident memory of the agent processes there (the bench process that runs the runner is left
out: it grows over the runs it makes). Two columns: the scenario's gain mu = 1.5 (about 1 %
of the steps fire) and the optimal gain mu* of Property 2 at that h (a third or more of the
steps fire: then reception is everything).

A larger swarm needs at least the period of a smaller one, so each N starts its ladder at the
entry of the one before (fewer runs; the rows say where a run was not made). "> 50 ms" means no
rung kept its deadlines. One run per rung: the figures move by a rung now and then between runs
of the bench (docs/scale.md gives two).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
LADDER_MS = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0)
SIZES = (50, 200, 500, 1000)
STEPS = 400
MISS_PCT = 0.5
MIB = 1024 ** 2


def problem_of(N: int, gain: str) -> Any:
    """The random digraph of N followers, at the file's mu (``"file"``) or at mu* (``"mu*"``)."""
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import parse_scenario
    from etswarm.scenarios.results.analysis import theorem1_gains

    sys.path.insert(0, str(ROOT / "tests" / "kits"))
    from swarmkit import random_scenario_toml

    sc = parse_scenario(random_scenario_toml(N, seed=11, steps=STEPS))
    p = Problem.from_scenario(sc)
    if gain == "mu*":
        p = Problem.from_scenario(sc, mu=theorem1_gains(p.spectra, p.h, p.mu)[1]["mu_optimal"])
    return p


def rung(problem: Any, period_ms: float) -> dict[str, float]:
    """One packed run of ``problem`` at ``period_ms`` per step: its misses, CPU, memory."""
    from benchmarks.bench_packed import _figures, _swarm

    run, rss = _swarm(problem, period_ms, STEPS, "auto", lead=max(1.0, problem.N / 500))
    f = _figures(run)
    events = sum(len(t["tx_step"]) - 1 for i, t in run.traces.items() if i > 0)
    return {**f, "rss_mib": rss.peak_children / MIB,
            "events_pct": 100.0 * events / max(1, problem.N * problem.steps)}


def column(gain: str) -> list[dict[str, Any]]:
    """The table's column at one gain: one row per N (and its runs' figures)."""
    rows: list[dict[str, Any]] = []
    start = 0
    for N in SIZES:
        problem = problem_of(N, gain)
        tried: list[str] = []
        found: tuple[float, dict[str, float]] | None = None
        for k in range(start, len(LADDER_MS)):
            try:
                f = rung(problem, LADDER_MS[k])
            except Exception as exc:        # e.g. never ready: that rung failed, try the next
                tried.append(f"{LADDER_MS[k]:g} ms failed: {str(exc)[:80]}")
                continue
            tried.append(f"{LADDER_MS[k]:g} ms {f['miss_pct']:.2f} %")
            if f["miss_pct"] <= MISS_PCT:
                found, start = (LADDER_MS[k], f), k
                break
        tag = f"capacity, {N} followers, mu = {problem.mu:.3g} ({gain})"
        if found is None:
            why = f"tried {', '.join(tried)}" if tried else \
                "not run: a smaller swarm kept no rung"
            rows.append({"name": f"{tag}: shortest step, <= {MISS_PCT:g} % late", "value": None,
                         "unit": f"> {LADDER_MS[-1]:g} ms ({why})", "ok": None})
            start = len(LADDER_MS)
            continue
        period, f = found
        rows += [{"name": f"{tag}: shortest step, <= {MISS_PCT:g} % late", "value": period,
                  "unit": f"ms (tried {', '.join(tried)})"},
                 {"name": f"{tag}: events there", "value": f["events_pct"], "unit": "% of steps"},
                 {"name": f"{tag}: CPU per follower-step there", "value": f["cpu_us"],
                  "unit": "us"},
                 {"name": f"{tag}: resident memory there (peak, agent processes)",
                  "value": f["rss_mib"], "unit": "MiB"},
                 {"name": f"{tag}: agent processes", "value": f["processes"], "unit": "procs"},
                 {"name": f"{tag}: all ready after launch", "value": f["ready_s"], "unit": "s"}]
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of docs/scale.md from the rows."""
    def get(N: int, gain: str, what: str) -> str:
        for r in rows:
            if r["name"].startswith(f"capacity, {N} followers,") and f"({gain}): {what}" in \
                    r["name"]:
                v = r["value"]
                return r["unit"].split(" (")[0] if v is None else f"{v:.3g}"
        return "-"

    out = ["| followers | step (mu = 1.5) | events | CPU/follower-step | memory "
           "| step (mu*) | events | CPU/follower-step | memory |",
           "|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for N in SIZES:
        cells = [str(N)]
        for gain in ("file", "mu*"):
            cells += [get(N, gain, "shortest step") + " ms", get(N, gain, "events there") + " %",
                      get(N, gain, "CPU per follower-step there") + " µs",
                      get(N, gain, "resident memory there") + " MiB"]
        out.append("| " + " | ".join(c.replace("> 50 ms ms", "> 50 ms") for c in cells) + " |")
    return "\n".join(out)


def run() -> list[dict[str, Any]]:
    rows = column("file") + column("mu*")
    print(table(rows), file=sys.stderr, flush=True)     # stdout may be the bench's --json
    return rows


if __name__ == "__main__":
    t = time.perf_counter()
    for r in run():
        v = "-" if r["value"] is None or (isinstance(r["value"], float)
                                          and math.isnan(r["value"])) else f"{r['value']:.4g}"
        print(f"{r['name']:<72} {v:>10} {r['unit']}")
    print(f"took {time.perf_counter() - t:.1f} s")
