"""Ctrl-C latency: SIGINT to exit of a computing ``etswarm`` command (goal: within 1 s).

Each command runs in a subprocess and is interrupted once its worker has used a second of CPU:
analyze (Fisher-Fuller D and beta scan, 80 followers: the dense path; from 100 on the
structured one is fast), a sweep of 10^6 periods, simulate over 2e7 steps, plot errors over
5e6 steps. The last two rows interrupt ``analyze`` of a 3000-follower graph inside scipy's
``eig`` with eigenvectors (which holds the GIL for seconds): in a forked worker (what
``etswarm`` does) and in the command's own process (``ETSWARM_NO_FORK=1``, what it
did before), side by side.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run() -> list[dict]:
    sys.path.insert(0, str(ROOT / "tests" / "kits"))
    from interruptkit import HEAVY, interrupt
    from swarmkit import random_scenario_toml

    rows: list[dict] = []
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        (d / "r80.toml").write_text(random_scenario_toml(80, seed=1, steps=1000))
        (d / "r3000.toml").write_text(random_scenario_toml(3000, seed=1, steps=100))
        for name, argv in HEAVY.items():
            argv = [a.replace("{random}", str(d / "r80.toml")).replace("{tmp}", str(d))
                    for a in argv]
            code, _, latency, _ = interrupt(argv, cwd=d)
            rows.append({"name": f"Ctrl-C latency, {name}", "value": latency * 1e3, "unit": "ms",
                         "target": "< 1000 ms, exit 130", "ok": code == 130 and latency < 1.0})
        lapack = ["analyze", str(d / "r3000.toml"), "--no-bound", "--no-scaling", "--json"]
        budget = {"ETSWARM_TIME_BUDGET": "1e7"}
        for label, env in (("forked worker", budget),
                           ("in process (before)", {**budget, "ETSWARM_NO_FORK": "1"})):
            code, _, latency, _ = interrupt(lapack, cwd=d, busy=1.5, env=env, timeout=120)
            rows.append({"name": f"Ctrl-C inside LAPACK eig (3000 followers), {label}",
                         "value": latency * 1e3, "unit": "ms",
                         "ok": (code == 130 and latency < 1.0) if "fork" in label else None})
    return rows
