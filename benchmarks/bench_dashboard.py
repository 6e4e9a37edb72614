"""What the live dashboard costs: per frame, and to a real swarm run, side by side.

* one frame (the model's snapshot + rendering at 120x40) for 4, 200 and 1000 followers
  (Example 3, ``random-200``, ``random-1000``);
* Example 3 as a real swarm at 1 ms per step, with the dashboard (exactly as ``etswarm run`` on
  a terminal: a watcher process at nice 19 / SCHED_IDLE rendering 4 frames a second into a
  pseudo-terminal) and without, interleaved: the runner's CPU time, the dashboard process's
  CPU time and the run's deadline misses. The dashboard reads only the telemetry and
  broadcasts the agents send anyway, so the agents' side does not change.
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _frame_rows() -> list[dict[str, Any]]:
    """One frame as the live view makes it 4 times a second: the model's snapshot of N
    followers (their telemetry and broadcasts, ``tests/kits/dashkit.py``) and its rendering at
    120x40 into a terminal console."""
    from rich.console import Console

    sys.path.insert(0, str(ROOT / "tests" / "kits"))
    from dashkit import fed_model, library_problem

    from etswarm.scenarios.dashboard.render import render

    rows = []
    for N in (4, 200, 1000):
        problem = library_problem(N)
        step = min(900, problem.steps)
        model = fed_model(problem, step=step, misses={i: i % 3 for i in range(N + 1)})
        now = 10**18 + step * 10**7
        model.snapshot(now)                     # the first takes in every broadcast so far
        c = Console(file=io.StringIO(), width=120, height=40, force_terminal=True)
        reps = 20
        t0 = time.perf_counter()
        for _ in range(reps):
            c.print(render(model.snapshot(now), width=120, height=40))
        dt = (time.perf_counter() - t0) / reps
        rows.append({"name": f"dashboard frame, {N} followers (snapshot + render at 120x40)",
                     "value": dt * 1e3, "unit": "ms",
                     "target": "<= 25 ms (10 % of a core at 4 Hz)", "ok": bool(dt <= 0.025)})
    return rows


def _pty() -> tuple[int, int]:
    """A pseudo-terminal of 120x40 whose output is read and thrown away."""
    import fcntl
    import os
    import pty
    import struct
    import termios
    import threading

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))

    def drain() -> None:
        with contextlib.suppress(OSError):
            while os.read(master, 65536):
                pass

    threading.Thread(target=drain, daemon=True).start()
    return master, slave


def _swarm(dashboard: bool, steps: int) -> tuple[float, float, float]:
    """(runner CPU s, dashboard process CPU s, deadline misses %) of one real run."""
    import os

    from etswarm.agents.runner.runner import RunConfig
    from etswarm.agents.runner.swarm import run_swarm
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import load_scenario
    from etswarm.scenarios.commands.run import spawn_dashboard

    sc = load_scenario(ROOT / "scenarios" / "library" / "paper-example-3.toml")
    problem = Problem.from_scenario(sc, steps=steps)
    children = []
    master, slave = _pty() if dashboard else (-1, -1)

    async def view(monitor: Any) -> None:   # exactly what 'etswarm run' does on a terminal
        children.append(spawn_dashboard(monitor.run_id, monitor.endpoint,
                                        listen="tcp/127.0.0.1:0", stdout=slave))

    with tempfile.TemporaryDirectory() as d:
        run = run_swarm(problem, RunConfig(time_scale=1.0, out=Path(d) / "run"),
                        view=view if dashboard else None)
    dash_cpu = 0.0
    for p in children:
        _, _, ru = os.wait4(p.pid, 0)
        p.returncode = 0
        dash_cpu += ru.ru_utime + ru.ru_stime
    if dashboard:
        os.close(slave)
        os.close(master)
    late = rx = 0
    for i, t in run.traces.items():
        if i:
            late += int(np.sum(t["rx_late"]))
            rx += int(t["rx_late"].size)
    return float(run.timings["runner_cpu_s"]), dash_cpu, 100.0 * late / max(1, rx)


def _swarm_rows(steps: int = 5000) -> list[dict[str, Any]]:
    cpu: dict[bool, list[float]] = {True: [], False: []}
    dash_cpu: list[float] = []
    miss: dict[bool, list[float]] = {True: [], False: []}
    for dash in (False, True, False, True):
        c, dc, m = _swarm(dash, steps)
        cpu[dash].append(c)
        miss[dash].append(m)
        if dash:
            dash_cpu.append(dc)
    out = []
    for dash in (False, True):
        tag = "with the dashboard" if dash else "without a dashboard"
        out.append({"name": f"Example 3 real time ({steps} steps), runner CPU, {tag}",
                    "value": float(np.mean(cpu[dash])), "unit": "s"})
        out.append({"name": f"Example 3 real time, deadline misses, {tag}",
                    "value": float(np.mean(miss[dash])), "unit": "%"})
    extra = float(np.mean(cpu[True]) - np.mean(cpu[False]))
    seconds = steps * 1e-3
    out.append({"name": "dashboard: extra runner CPU per second of run",
                "value": 100 * extra / seconds, "unit": "% of a core",
                "target": "<= 2 % (the runner only counts)", "ok": bool(extra / seconds <= 0.02)})
    out.append({"name": "dashboard process (nice 19, SCHED_IDLE): CPU per second of run",
                "value": 100 * float(np.mean(dash_cpu)) / seconds, "unit": "% of a core"})
    out.append({"name": "deadline misses with minus without the dashboard",
                "value": float(np.mean(miss[True]) - np.mean(miss[False])), "unit": "points"})
    return out


def run() -> list[dict[str, Any]]:
    return [*_frame_rows(), *_swarm_rows()]


if __name__ == "__main__":
    for r in run():
        print(r)
