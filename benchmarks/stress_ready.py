"""Stress: many short swarm runs in a row, plain and lowlatency; none may hang (issue 12).

The cause it watches for: a run that stays "joined but not ready" because a pair of peers lost
its link when both dialled at once (the root cause, fixed by ``autoconnect_strategy``:
:mod:`etswarm.agents.transport.zenoh_config`; the unit-sized reproduction is
``tests/agents/test_zenoh_mesh.py``). Not part of ``make test`` (minutes) nor of ``make bench``
(it measures no speed): run it by hand::

    .venv/bin/python -m benchmarks.stress_ready [RUNS] [--transport plain|lowlatency|both]

Each run is ``etswarm run paper-example-3 --steps 200 --time-scale 5 --json`` in a fresh
directory, in its own process group, ended (by its PID's group) after ``HANG_S``. It prints
one line per run and a summary: runs, hangs, other failures, verdicts, the slowest start.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

#: a run of 200 steps at 5 ms takes about 4 s with its start; beyond this it hangs
HANG_S = 60.0


def one_run(out: Path, lowlatency: bool) -> dict[str, object]:
    """One short run: its outcome (``hang``, ``exit N`` or its verdict) and its timings."""
    argv = [sys.executable, "-m", "etswarm", "run", "paper-example-3", "--steps", "200",
            "--time-scale", "5", "--json", "--out", str(out), *(["--lowlatency"] * lowlatency)]
    t0 = time.monotonic()
    p = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         start_new_session=True)
    try:
        stdout, stderr = p.communicate(timeout=HANG_S)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        return {"outcome": "hang", "s": HANG_S}
    wall = time.monotonic() - t0
    if p.returncode != 0 and not stdout.strip():
        last = (stderr.strip().splitlines() or ["?"])[-1]
        return {"outcome": f"exit {p.returncode}", "s": wall, "why": last[:200]}
    report = json.loads(stdout)
    return {"outcome": report.get("verdict", "?"), "s": wall,
            "ready_s": report.get("run", {}).get("timings_s", {}).get("ready_s")}


def main(argv: list[str]) -> int:
    runs = int(next((a for a in argv if a.isdigit()), "100"))
    which = argv[argv.index("--transport") + 1] if "--transport" in argv else "both"
    modes = {"plain": [False], "lowlatency": [True], "both": [False, True]}[which]
    bad = 0
    with tempfile.TemporaryDirectory() as d:
        for lowlatency in modes:
            name = "lowlatency" if lowlatency else "plain"
            outcomes: Counter[str] = Counter()
            slowest = 0.0
            t0 = time.monotonic()
            for k in range(runs):
                r = one_run(Path(d) / f"{name}-{k}", lowlatency)
                outcomes[str(r["outcome"])] += 1
                slowest = max(slowest, float(r["s"]))
                print(f"{name:<10} {k + 1:>4}/{runs}  {r['outcome']:<32} {float(r['s']):6.1f} s"
                      + (f"  {r['why']}" if r.get("why") else ""), flush=True)
            hangs = outcomes["hang"]
            failed = sum(n for o, n in outcomes.items() if o == "hang" or o.startswith("exit"))
            bad += failed
            print(f"{name}: {runs} runs in {time.monotonic() - t0:.0f} s, {hangs} hung, "
                  f"{failed - hangs} failed otherwise, slowest {slowest:.1f} s; verdicts "
                  + ", ".join(f"{o} {n}" for o, n in outcomes.most_common()), flush=True)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
