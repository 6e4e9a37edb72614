"""Helpers for the security tests: start a swarm, read back what every agent sent and received,
and find messages that no agent of the run sent."""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

from swarmkit import ROOT

from etswarm.agents.records.trace import load_trace

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"

#: a message as its sender recorded it and its receivers did: (sender, step, index, send_ns)
Msg = tuple[int, int, int, int]


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_run(out: Path, *args: str, steps: int, time_scale: float) -> subprocess.Popen[str]:
    """``etswarm run paper-example-3 --json --out OUT ...`` in the background."""
    return subprocess.Popen(
        [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", str(steps),
         "--time-scale", str(time_scale), "--json", "--out", str(out), *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)


def finish(proc: subprocess.Popen[str], timeout: float = 120.0) -> tuple[int, dict | None, str]:
    """Wait for a run (killed after ``timeout``): exit code, report (or None), stderr."""
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
    try:
        report = json.loads(out) if out.strip() else None
    except json.JSONDecodeError:
        report = None
    return proc.returncode, report, err


def wait_for(cond: Callable[[], Any], timeout: float, what: str, poll: float = 0.02) -> Any:
    """Poll ``cond`` until it is truthy (bounded by ``timeout``); its value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        v = cond()
        if v:
            return v
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")


def traces(run_dir: Path) -> dict[int, dict[str, Any]]:
    return {int(p.stem.split("-")[1]): load_trace(p)
            for p in sorted((run_dir / "agents").glob("agent-*.npz"))}


def sent(tr: dict[int, dict[str, Any]]) -> dict[int, Counter[Msg]]:
    """What each agent published, by sender."""
    return {i: Counter((i, int(s), int(x), int(t)) for s, x, t in
                       zip(t_["tx_step"], t_["tx_index"], t_["tx_send_ns"], strict=True))
            for i, t_ in tr.items()}


def received(t_: dict[str, Any]) -> Counter[Msg]:
    """What a follower received (applied or not), as (sender, step, index, send_ns)."""
    if "rx_sender" not in t_:
        return Counter()
    return Counter((int(a), int(b), int(c), int(d)) for a, b, c, d in
                   zip(t_["rx_sender"], t_["rx_step"], t_["rx_index"], t_["rx_send_ns"],
                       strict=True))


def wire_rows(run_dir: Path) -> Counter[Msg]:
    """The runner's ``wire.csv`` as (sender, step, index, send_ns)."""
    with open(run_dir / "wire.csv", newline="") as f:
        return Counter((int(r["sender"]), int(r["step"]), int(r["index"]), int(r["send_ns"]))
                       for r in csv.DictReader(f))


def foreign(run_dir: Path, in_neighbours: dict[int, list[int]]) -> list[str]:
    """Every message in the run directory that is not its own agents': one a follower received
    that its in-neighbours of this run never sent (or more often than they sent it), a row of
    ``wire.csv`` that no follower of this run sent, a message an agent counted as invalid.
    Empty when the run kept to itself. (Messages that arrived too late to be recorded are not
    counted: lateness is not mixing.)"""
    tr = traces(run_dir)
    tx = sent(tr)
    problems = [f"agent {i} counted {t_['meta']['invalid']} invalid messages"
                for i, t_ in tr.items() if t_["meta"].get("invalid")]
    for i, nbrs in in_neighbours.items():
        want: Counter[Msg] = Counter()
        for j in nbrs:
            want += tx[j]
        extra = received(tr[i]) - want
        if extra:
            problems.append(f"follower {i} received {sum(extra.values())} messages its "
                            f"in-neighbours never sent, e.g. {next(iter(extra))}")
    events: Counter[Msg] = Counter()
    for i, c in tx.items():
        if i > 0:
            events += c
    if (run_dir / "wire.csv").is_file():
        extra = wire_rows(run_dir) - events
        if extra:
            problems.append(f"wire.csv: {sum(extra.values())} rows no follower of the run sent, "
                            f"e.g. {next(iter(extra))}")
    return problems
