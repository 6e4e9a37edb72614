"""Every signal at every phase: ``etswarm run`` interrupted at ten moments spread evenly from its
launch to its exit (the imports, the checks, the agents starting, the steps, the collection, the
report being written), SIGINT and SIGTERM in turn.

Each must end with exit code 130 and one line on stderr (``etswarm: interrupted ...``, no
traceback); write the report of what it has when any step was made (``partial`` unless every
agent made every step) or say that there is nothing; and leave no process of the run and no
temporary file. The run's length is measured first (a whole run, same command), so the moments
follow the machine's pace; every wait is bounded.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from swarmkit import ROOT, ended

STEPS = 1000                 # 1 s of steps at h = 1 ms: a fifth of the run, start-up the rest
MOMENTS = 10
CLI = [sys.executable, "-m", "etswarm", "run", "paper-example-3", "--steps", str(STEPS),
       "--json", "--no-dashboard"]


def _launch(out: Path) -> subprocess.Popen[str]:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    return subprocess.Popen([*CLI, "--out", str(out)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env)


def _processes_of(out: Path) -> list[int]:
    """Processes whose command line names the run directory (its agents, its children)."""
    mark = str(out).encode()
    found = []
    for pid in os.listdir("/proc"):
        if pid.isdigit():
            with contextlib.suppress(OSError):
                if mark in Path(f"/proc/{pid}/cmdline").read_bytes():
                    found.append(int(pid))
    return found


def _temporaries(out: Path) -> list[str]:
    if not out.exists():
        return []
    return sorted(str(p) for p in out.rglob(".*") if p.name.endswith(".tmp")
                  or p.name.startswith(".etswarm-probe-"))


def _finish(p: subprocess.Popen[str], timeout: float = 90.0) -> tuple[int, str, str]:
    return ended(p, timeout)


@pytest.fixture(scope="module")
def run_length(tmp_path_factory: pytest.TempPathFactory) -> float:
    """Seconds from launch to exit of the whole run, on this machine now."""
    out = tmp_path_factory.mktemp("whole") / "run"
    t0 = time.monotonic()
    rc, _, err = _finish(_launch(out))
    assert rc in (0, 1), err[-2000:]          # 1: a loaded machine may make it differ
    return time.monotonic() - t0


@pytest.mark.swarm
def test_a_signal_at_any_moment_ends_the_run_with_one_line_and_its_record(
        run_length: float, tmp_path: Path) -> None:
    seen = []
    for k in range(MOMENTS):
        sig = signal.SIGINT if k % 2 == 0 else signal.SIGTERM
        at = run_length * (k + 0.5) / MOMENTS
        out = tmp_path / f"run-{k}"
        p = _launch(out)
        time.sleep(at)
        running = p.poll() is None
        if running:
            p.send_signal(sig)
        rc, _, err = _finish(p)
        lines = err.strip().splitlines()
        report = json.loads((out / "report.json").read_text()) \
            if (out / "report.json").is_file() else None
        seen.append((round(at, 2), sig.name, rc, lines[-1] if lines else "",
                     None if report is None else report["partial"]))
        where = f"moment {k} ({at:.2f} s, {sig.name}): rc {rc}, stderr {err[-1500:]!r}"
        assert "Traceback" not in err, where
        if running and rc in (0, 1):             # it had done its work, and was leaving
            assert "interrupted" not in err and report is not None, where
            assert report["partial"] is None, where
        elif running:
            assert rc == 130, where
            assert len(lines) == 1 and lines[0].startswith("etswarm: interrupted"), where
            assert (sig == signal.SIGINT) or "SIGTERM" in lines[0], where
            if report is None:                   # no step made: it says there is nothing
                assert "nothing" in lines[0], where
            elif report["partial"] is None:      # every agent made every step
                assert all(v == STEPS for v in report["steps_done"].values()), where
                assert "whole" in lines[0], where
            else:
                assert report["partial"].startswith("interrupted"), where
                assert "partial" in lines[0], where
        else:
            assert rc in (0, 1), where           # ended before the signal: a whole run
        deadline = time.monotonic() + 5.0
        while _processes_of(out) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _processes_of(out) == [], where
        assert _temporaries(out) == [], where
    print("\n".join(map(str, seen)))
    # the moments were spread over the phases: some before any step, some with a report
    assert any(s[4] is not None or "whole" in s[3] for s in seen), seen
    assert any("nothing" in s[3] for s in seen), seen
