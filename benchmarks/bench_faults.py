"""What surviving faults costs, and how fast a death is noticed (``docs/faults.md``).

* the fate rule (per received message, when a scenario has link faults) and a checkpoint of a
  20 000-step trace (built on the agent's loop between steps, written by a worker thread);
* a real swarm (Example 3, 1 ms steps): follower 3 killed with SIGKILL and follower 4 frozen
  with SIGSTOP after their first checkpoint; the time from the signal to the runner's record
  (target: within 1 s; the run's Zenoh lease is 0.8 s);
* 20 % loss on every link, real swarm, the full Example 3 with and without a keepalive of 200
  steps, side by side: final error, broadcasts, and whether it matches the per-agent reference.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"


def _micro() -> list[dict[str, Any]]:
    from etswarm.agents.records.trace import TraceRecorder, npz_bytes
    from etswarm.protocol.faults import FaultPlan, LinkFault

    plan = FaultPlan(links=(LinkFault(drop=0.2, delay=(0, 2)),), seed=1)
    n = 20_000
    t0 = time.perf_counter()
    for k in range(n):
        plan.fate(1, 2, k)
    fate_us = (time.perf_counter() - t0) / n * 1e6
    rec = TraceRecorder(2, steps=20_000, n=2)
    rec.states[:] = 1.0
    for k in range(0, 20_000, 300):
        rec.record_tx(k, k // 300, k)
    for k in range(20_000):
        rec.record_rx(0, k, k, k, k, k)
    reps = 10
    t0 = time.perf_counter()
    for _ in range(reps):
        arrays = rec.arrays()
    ckpt_ms = (time.perf_counter() - t0) / reps * 1e3
    t0 = time.perf_counter()
    for _ in range(reps):
        npz_bytes(arrays)
    write_ms = (time.perf_counter() - t0) / reps * 1e3
    return [
        {"name": "fate of one message (drop + delay rule)", "value": fate_us, "unit": "µs",
         "target": "<= 10 µs (a few % of a 1 ms step per neighbour)", "ok": fate_us <= 10},
        {"name": "checkpoint of a 20000-step follower trace: copy on the loop",
         "value": ckpt_ms, "unit": "ms", "target": "<= 1 ms, once every 2 s",
         "ok": ckpt_ms <= 1},
        {"name": "checkpoint of a 20000-step follower trace: npz in the worker thread",
         "value": write_ms, "unit": "ms"},
    ]


def _run(out: Path, *extra: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-c", CLI, "run", "paper-example-3", "--json",
                             "--out", str(out), *extra], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=ROOT)


def _pid_of(out: Path, i: int, timeout: float = 60.0) -> int:
    from etswarm.agents.records.journal import read_journal

    path = out / "agents" / f"agent-{i}.npz.journal"
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file():
            try:
                return int(read_journal(path)["meta"]["pid"])
            except (OSError, ValueError, KeyError):
                pass
        time.sleep(0.05)
    raise RuntimeError(f"no checkpoint of agent {i}")


def _detection() -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        p = _run(out, "--steps", "8000")
        frozen = None
        try:
            killed, frozen = _pid_of(out, 3), _pid_of(out, 4)
            t_kill = time.time_ns()
            os.kill(killed, signal.SIGKILL)
            t_stop = time.time_ns()
            os.kill(frozen, signal.SIGSTOP)
            stdout, _ = p.communicate(timeout=120)
        finally:
            if frozen is not None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(frozen, signal.SIGKILL)
            if p.poll() is None:
                p.kill()
                p.communicate()
    seen = {x["agent"]: x["detected_unix_ns"] for x in json.loads(stdout)["incidents"]}
    k_ms, s_ms = (seen[3] - t_kill) / 1e6, (seen[4] - t_stop) / 1e6
    return [
        {"name": "death noticed: follower killed (SIGKILL)", "value": k_ms, "unit": "ms",
         "target": "<= 1000 ms", "ok": bool(k_ms <= 1000)},
        {"name": "death noticed: follower frozen (SIGSTOP, lease 0.8 s)", "value": s_ms,
         "unit": "ms", "target": "<= 1000 ms", "ok": bool(s_ms <= 1000)},
    ]


def _loss() -> list[dict[str, Any]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (("20 % loss", ()), ("20 % loss, keepalive 200",
                                                  ("--keepalive", "200"))):
            out = Path(tmp) / label.replace(" ", "_").replace("%", "pc").replace(",", "")
            p = _run(out, "--drop", "0.2", "--fault-seed", "1", *extra)
            stdout, _ = p.communicate(timeout=300)
            r = json.loads(stdout)
            rows += [
                {"name": f"Example 3 swarm, {label}: final error", "value": r["final_error"],
                 "unit": ""},
                {"name": f"Example 3 swarm, {label}: broadcasts after t0",
                 "value": r["total_events"], "unit": ""},
                {"name": f"Example 3 swarm, {label}: matches the reference (1 = yes)",
                 "value": float(bool(r["matches_reference"])), "unit": "",
                 "target": f"yes unless a message was late ({r['deadline_misses']} were)",
                 "ok": bool(r["matches_reference"] or r["deadline_misses"])},
            ]
    return rows


def run() -> list[dict[str, Any]]:
    rows = _micro()
    rows += _detection()
    rows += _loss()
    errs = [r["value"] for r in rows if r["name"].endswith("final error")]
    if len(errs) == 2 and errs[1] > 0:
        rows.append({"name": "20 % loss: final error without / with keepalive",
                     "value": float(errs[0] / errs[1]), "unit": "x",
                     "target": "> 1 (the keepalive bounds the damage)",
                     "ok": bool(errs[0] > errs[1])})
    return rows


if __name__ == "__main__":
    for row in run():
        print(row)
