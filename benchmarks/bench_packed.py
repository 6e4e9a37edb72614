"""Packed agent hosts at swarm scale (issue 9): hundreds of followers on two cores.

Rows (``run()``), every swarm in this one run, real Zenoh on loopback, random digraphs of
``tests/kits/swarmkit.py`` (Example 3's parameters, h = 1 ms in the file, paced by the time scale to
the period named: about 1 % of the steps are events). The library's ``random-200`` and
``random-1000`` fire at 30-35 % of their steps (h = 10 and 50 ms: a step is long against the
trigger's time scale); the receptions per second they need in real time, and the deliveries per
second of their busiest packed process (a process receives a publication once: issue 16), are
rows of their own (computed, not run; see docs/swarm.md):

* 200 followers at 10 ms per step, 1000 steps, packed (``auto``): deadline misses <= 0.5 %,
  every agent ready <= 3 s after launch, the report matches the reference simulator when no
  event broadcast was late;
* 1000 followers at 50 ms per step, 400 steps, packed: misses <= 1 %, resident memory of the
  whole process tree (runner + hosts, sampled every 0.25 s during the run) <= 4 GiB, ready <= 5 s;
  and the same at 20 ms per step: misses <= 1 % (issue 16);
* 50 followers at 10 ms per step, packed: misses <= 0.5 %, beside the same swarm unpacked
  (one process per agent);
* the gain a user picks (issue 16): 300 followers on the library's kind of digraph (``random``,
  p = 0.02, the leader heard by followers 1-6, Example 3's leader, h = 10 ms in the model) at
  mu = 0.9 mu* (Property 2), where about a third of the steps fire and reception is everything:
  20 ms per step, 400 steps, packed: misses <= 1 %;
* CPU per follower-step in a packed host: the host processes' CPU time over the steps
  (``cpu_s - cpu_start_s`` of their agents' traces) over followers x steps; targets (issue 16)
  <= 15 us at 200 and 1000 followers, <= 20 us for the 50-follower graph;
* the t0 burst (every follower broadcasts at t0): the latest tick at t0, the step-0 broadcasts
  applied late, and their delivery p99; start-up CPU per process (CPU time before its first
  step: imports, session, declarations, readiness), packed and unpacked.

The figures are noisy when other work runs on the machine; the bench says nothing about which.
Where messages came late, the run is also compared with the replay of its observed deliveries
(``matches_replay`` of the report).
"""

from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
GIB = 1024 ** 3


def _tree_rss(root: int, *, with_root: bool = True) -> int:
    """Resident bytes of ``root`` and all its descendants (from /proc); ``with_root=False``:
    of its descendants alone (the agent hosts of this process's runner)."""
    parent: dict[int, int] = {}
    rss: dict[int, int] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
            parent[int(d)] = int(fields[1])
            rss[int(d)] = int(fields[21]) * os.sysconf("SC_PAGE_SIZE")
        except (OSError, IndexError, ValueError):
            continue
    keep, frontier = {root}, [root]
    while frontier:
        p = frontier.pop()
        kids = [c for c, pp in parent.items() if pp == p and c not in keep]
        keep.update(kids)
        frontier.extend(kids)
    if not with_root:
        keep.discard(root)
    return sum(rss.get(p, 0) for p in keep)


class _RssSampler:
    """The peak of :func:`_tree_rss` of this process (``peak``) and of its descendants alone
    (``peak_children``: what the agent processes hold, without this bench process's own, which
    grows over the runs it makes), sampled on a thread."""

    def __init__(self, period: float = 0.25):
        self.period, self.peak, self.peak_children = period, 0, 0
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._loop, daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.period):
            self.peak = max(self.peak, _tree_rss(os.getpid()))
            self.peak_children = max(self.peak_children,
                                     _tree_rss(os.getpid(), with_root=False))

    def __enter__(self) -> _RssSampler:
        self._t.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._t.join(5)


def _swarm(N: Any, period_ms: float, steps: int, per_process: int | str, seed: int = 11,
           lead: float = 0.5) -> tuple[Any, int]:
    """One real run (a library scenario by name, a random digraph of N followers, or a
    ``Problem``); the run and its :class:`_RssSampler` (peak resident memory)."""
    from etswarm.agents.runner.runner import RunConfig
    from etswarm.agents.runner.swarm import run_swarm
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import parse_scenario

    if isinstance(N, Problem):
        problem = N
    elif isinstance(N, str):
        from etswarm.scenarios.library import open_problem
        problem = open_problem(N, steps=steps)[1]
    else:
        sys.path.insert(0, str(ROOT / "tests" / "kits"))
        from swarmkit import random_scenario_toml
        problem = Problem.from_scenario(parse_scenario(random_scenario_toml(N, seed=seed,
                                                                            steps=steps)))
    with tempfile.TemporaryDirectory() as d, _RssSampler() as rss:
        run = run_swarm(problem, RunConfig(time_scale=period_ms / (problem.h * 1e3),
                                           out=Path(d) / "run", ready_timeout=120,
                                           agents_per_process=per_process, lead=lead))
    return run, rss


#: the issue-16 digraph at the gain a user picks (``generated_scenario_toml`` of
#: ``tests/kits/swarmkit.py``: Example 3's leader, h = 10 ms, the library's trigger)
GRAPH_300 = 'generate = "random"\np = 0.02\nleader_links = [1, 2, 3, 4, 5, 6]'


def problem_300() -> Any:
    """300 followers on :data:`GRAPH_300` (seed 1, 400 steps) at mu = 0.9 mu*, mu* the optimal
    gain of Property 2 at its h."""
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import parse_scenario
    from etswarm.scenarios.results.analysis import theorem1_gains

    sys.path.insert(0, str(ROOT / "tests" / "kits"))
    from swarmkit import generated_scenario_toml

    def at(mu: float) -> Any:
        return Problem.from_scenario(parse_scenario(generated_scenario_toml(
            300, graph=GRAPH_300, seed=1, steps=400, mu=mu, name="random-300-mu")))

    p = at(1.0)
    return at(0.9 * theorem1_gains(p.spectra, p.h, p.mu)[1]["mu_optimal"])


def _library_load(name: str) -> list[dict[str, Any]]:
    """The receptions per second a library scenario asks of the machine in real time (from
    the exact simulation: every broadcast and leader sample times its receivers, over the run's
    duration), and what each of its packed processes (``auto`` on 2 cores) receives since a
    process receives a publication once however many of its agents need it (issue 16: the
    busiest process's deliveries per second, a Zenoh sample each). At the ~35-50 us of CPU that
    one received Zenoh sample costs here (docs/swarm.md) the load in cores is about the
    deliveries / 25 000 per process; each local receiver still applies its copy (a few us)."""
    from etswarm.agents.runtime.host import auto_agents_per_process
    from etswarm.protocol.sim.simulator import simulate
    from etswarm.scenarios.library import open_problem

    p = open_problem(name)[1]
    res = simulate(p)
    pubs = {0: p.steps + 1, **{i + 1: len(e) for i, e in enumerate(res.event_steps)}}
    rx = sum(len(p.out_neighbours(j)) * n for j, n in pubs.items())
    k = auto_agents_per_process(p.N + 1, 2)
    listens = {j: set(p.out_neighbours(j)) for j in pubs}
    per_process = [sum(n for j, n in pubs.items() if listens[j] & set(range(a, a + k)))
                   for a in range(0, p.N + 1, k)]
    T = p.steps * p.h
    events = f"events at {100 * res.total_events / (p.N * p.steps):.0f} % of steps"
    return [{"name": f"{name} (library) in real time: receptions per second",
             "value": rx / T, "unit": f"msg/s ({events})"},
            {"name": f"{name} (library) in real time: deliveries per second, busiest of "
                     f"{len(per_process)} processes",
             "value": max(per_process) / T, "unit": "msg/s"}]


def _figures(run: Any) -> dict[str, float]:
    """Misses, t0 burst, CPU per follower-step and start-up CPU of one run."""
    from etswarm.protocol.sim.simulator import simulate
    from etswarm.scenarios.report.build import reference_check, replay_check

    late = rx = late0 = 0
    lat0: list[np.ndarray] = []
    per_pid: dict[int, list[tuple[float, float]]] = {}
    for i, t in run.traces.items():
        m = t["meta"]
        per_pid.setdefault(int(m.get("pid", -1)), []).append(
            (float(m.get("cpu_start_s", np.nan)), float(m.get("cpu_s", np.nan))))
        if i == 0:
            continue
        late += int(np.sum(t["rx_late"]))
        rx += int(t["rx_late"].size)
        step0 = t["rx_step"] == 0
        late0 += int(np.sum(t["rx_late"][step0]))
        lat0.append((t["rx_recv_ns"][step0] - t["rx_send_ns"][step0]) / 1e3)
    tick0 = max(float(t["tick_late_ns"][0]) for t in run.traces.values()) / 1e6
    steps, N = run.problem.steps, run.problem.N
    run_cpu = sum(max(c for _, c in v) - min(s for s, _ in v) for v in per_pid.values())
    start_cpu = [min(s for s, _ in v) for v in per_pid.values()]
    ok = reference_check(run, simulate(run.problem))[0]
    replay = replay_check(run, run.problem.steps)[0] if late else None
    lat0_all = np.concatenate(lat0) if lat0 else np.zeros(0)
    return {"miss_pct": 100.0 * late / max(1, rx), "late": float(late), "rx": float(rx),
            "ready_s": float(run.timings["ready_s"]), "matches": float(ok),
            "replay": np.nan if replay is None else float(replay),
            "cpu_us": 1e6 * run_cpu / max(1, N * steps), "processes": float(len(per_pid)),
            "startup_cpu_s": float(np.mean(start_cpu)), "tick0_ms": tick0,
            "late0": float(late0),
            "lat0_p99_us": float(np.percentile(lat0_all, 99)) if lat0_all.size else np.nan}


def _rows(tag: str, f: dict[str, float], *, miss: float | None, ready: float | None,
          cpu: float | None = None) -> list[dict[str, Any]]:
    rows = [{"name": f"{tag}: deadline misses", "value": f["miss_pct"], "unit": "%"}
            if miss is None else
            {"name": f"{tag}: deadline misses", "value": f["miss_pct"], "unit": "%",
             "target": f"<= {miss:g} %", "ok": bool(f["miss_pct"] <= miss)},
            {"name": f"{tag}: late messages", "value": f["late"], "unit": f"of {f['rx']:.0f}"},
            {"name": f"{tag}: agent processes", "value": f["processes"], "unit": "procs"}]
    if ready is not None:
        rows.append({"name": f"{tag}: all ready after launch", "value": f["ready_s"],
                     "unit": "s", "target": f"<= {ready:g} s", "ok": bool(f["ready_s"] <= ready)})
    rows.append({"name": f"{tag}: matches reference (if no late broadcast)",
                 "value": f["matches"], "unit": "bool", "target": "1 when 0 late",
                 "ok": bool(f["matches"] or f["late"] > 0)})
    if f["late"] > 0:
        rows.append({"name": f"{tag}: matches the replay of its late messages",
                     "value": f["replay"], "unit": "bool", "target": "1",
                     "ok": bool(f["replay"] == 1.0)})
    if cpu is not None:
        rows.append({"name": f"{tag}: CPU per follower-step (host processes)",
                     "value": f["cpu_us"], "unit": "us", "target": f"<= {cpu:g} us",
                     "ok": bool(f["cpu_us"] <= cpu)})
    rows += [{"name": f"{tag}: t0 burst, latest tick at t0", "value": f["tick0_ms"],
              "unit": "ms"},
             {"name": f"{tag}: t0 burst, step-0 broadcasts applied late", "value": f["late0"],
              "unit": "msgs"},
             {"name": f"{tag}: t0 burst, step-0 delivery p99", "value": f["lat0_p99_us"],
              "unit": "us"},
             {"name": f"{tag}: start-up CPU per process", "value": f["startup_cpu_s"],
              "unit": "s"}]
    return rows


def run() -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    out += [*_library_load("random-200"), *_library_load("random-1000")]
    r200, _ = _swarm(200, 10.0, 1000, "auto", lead=1.0)
    out += _rows("200 followers, 10 ms, 1000 steps, packed", _figures(r200), miss=0.5,
                 ready=3.0, cpu=15.0)
    del r200
    r1000, rss = _swarm(1000, 50.0, 400, "auto", lead=2.0)
    out += _rows("1000 followers, 50 ms, 400 steps, packed", _figures(r1000), miss=1.0,
                 ready=5.0, cpu=15.0)
    out.append({"name": "1000 followers: resident memory of all processes (peak)",
                "value": rss.peak / GIB, "unit": "GiB", "target": "<= 4 GiB",
                "ok": bool(rss.peak <= 4 * GIB)})
    del r1000
    r1000, _ = _swarm(1000, 20.0, 400, "auto", lead=2.0)
    out += _rows("1000 followers, 20 ms, 400 steps, packed", _figures(r1000), miss=1.0,
                 ready=5.0, cpu=15.0)
    del r1000
    p300 = problem_300()
    r300, _ = _swarm(p300, 20.0, 400, "auto", lead=1.0)
    f300 = _figures(r300)
    out += _rows(f"300 followers at 0.9 mu* (mu = {p300.mu:.3g}), 20 ms, 400 steps, packed",
                 f300, miss=1.0, ready=None)
    events = sum(len(t["tx_step"]) - 1 for i, t in r300.traces.items() if i > 0)
    out.append({"name": "300 followers at 0.9 mu*: events, share of follower-steps",
                "value": 100.0 * events / (p300.N * p300.steps), "unit": "% of steps"})
    out.append({"name": "300 followers at 0.9 mu*: CPU per follower-step (host processes)",
                "value": f300["cpu_us"], "unit": "us"})
    del r300
    r50p, _ = _swarm(50, 10.0, 500, "auto")
    out += _rows("50 followers, 10 ms, 500 steps, packed", _figures(r50p), miss=0.5,
                 ready=None, cpu=20.0)
    r50u, _ = _swarm(50, 10.0, 500, 1)
    out += _rows("50 followers, 10 ms, 500 steps, unpacked (beside)", _figures(r50u), miss=None,
                 ready=None)
    return out


if __name__ == "__main__":
    t = time.perf_counter()
    for r in run():
        print(f"{r['name']:<64} {r['value']:>10.4g} {r['unit']}  {r.get('target', '')}")
    print(f"took {time.perf_counter() - t:.1f} s")
