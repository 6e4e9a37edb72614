"""Starting an ``etswarm`` command in a subprocess, sending it SIGINT while it computes, and
timing how long it takes to end (``tests/scenarios/test_interrupt.py``,
``benchmarks/bench_interrupt.py``)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

#: heavy commands, each computing for tens of seconds within the default budget
HEAVY: dict[str, list[str]] = {
    "analyze": ["analyze", "{random}", "--json"],     # 80 followers: Fisher-Fuller D, beta scan
    "sweep": ["analyze", "paper-example-1", "--sweep", "0.001:0.5:1000000", "--json"],
    "simulate": ["simulate", "paper-example-3", "--steps", "20000000", "--json"],
    "plot": ["plot", "errors", "paper-example-3", "--steps", "5000000", "--out", "{tmp}/err"],
}


def _children(pid: int) -> list[int]:
    try:
        text = Path(f"/proc/{pid}/task/{pid}/children").read_text()
    except OSError:
        return []
    return [int(x) for x in text.split()]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of ``pid`` so far (0 if it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def interrupt(argv: list[str], *, cwd: Path, timeout: float = 60.0, busy: float = 1.0,
              env: dict[str, str] | None = None) -> tuple[int, str, float, list[int]]:
    """Start ``python -m etswarm ARGV``, wait (bounded) until its worker child exists and has
    used ``busy`` seconds of CPU, send SIGINT to the command, and return ``(exit code, stderr,
    seconds from SIGINT to exit, worker pids)``. Every process is ended by PID in the end."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", **(env or {})}
    p = subprocess.Popen([sys.executable, "-m", "etswarm", *argv], cwd=cwd, env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + timeout
        while not workers and p.poll() is None and time.monotonic() < deadline:
            workers = _children(p.pid)
            if not workers and env.get("ETSWARM_NO_FORK") and cpu_seconds(p.pid) > 0.5:
                workers = [p.pid]             # no worker: the command computes itself
            time.sleep(0.05)
        if not workers:
            raise AssertionError(f"no worker appeared: exit {p.poll()}, "
                                 f"{p.stderr.read() if p.stderr and p.poll() is not None else ''}")
        # the worker is the child that computes: a short-lived helper child (an import may run
        # one, such as ldconfig) must not be mistaken for it, so the children are read again
        # on every poll and the busiest one counts
        while p.poll() is None and time.monotonic() < deadline:
            if workers != [p.pid]:
                workers = list(dict.fromkeys([*workers, *_children(p.pid)]))
            if max(cpu_seconds(w) for w in workers) >= busy:
                break
            time.sleep(0.05)
        if p.poll() is not None:
            raise AssertionError(f"the command ended (exit {p.returncode}) before it was "
                                 f"interrupted: {p.stderr.read() if p.stderr else ''}")
        t0 = time.monotonic()
        p.send_signal(signal.SIGINT)
        code = p.wait(timeout=10)
        latency = time.monotonic() - t0
        err = p.stderr.read() if p.stderr else ""
        return code, err, latency, workers
    finally:
        for pid in dict.fromkeys([p.pid, *workers]):
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        p.wait(timeout=10)
        if p.stderr:
            p.stderr.close()


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs (a zombie does not count)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"
