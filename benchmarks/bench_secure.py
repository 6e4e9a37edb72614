"""What ``--secure`` costs: Example 3, plain and secured, side by side.

Rows (``run()``), in real time (h = 1 ms per step) and at time scale 4 (4 ms per step, where a
shared 2-core machine keeps up), for each mode — plain mesh, ``--secure mtls`` (mesh over TLS,
access rules on every node), plain star, ``--secure usrpwd`` (a star: the runner is the router
that holds the passwords and enforces the rules) — the delivery latency of every message the
followers received (publish to the receiver's Zenoh callback, p50 / p99), the deadline misses
(% of the messages), the time from launch until every agent is ready, and in how many rounds
the run matched the exact simulator. The modes run interleaved (``ROUNDS`` rounds of all four,
each round in a rotated order), so a machine shared with other work loads them alike; each value
is the median over the rounds. Then each secured mode against its plain twin (the topology is
the same), and the time to generate a run's credentials.

First, the per-message cost alone: one-way latency of 3000 event broadcasts paced at 1 ms
between two processes over the agents' own transport (:class:`ZenohTransport`, the realtime
publisher, the subscribe path), plain, over mutual TLS with the run's access rules on both
nodes, and user/password from a client to its router (which enforces the rules).
``python -m benchmarks.bench_secure recv|send ...`` are the helper processes.
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from .bench_swarm import _misses, _paced_send

ROOT = Path(__file__).resolve().parent.parent
#: time scale -> steps (4 s and 8 s of wall time)
PACES = {1.0: 4000, 4.0: 2000}
ROUNDS = 3
#: mode -> (RunConfig overrides)
MODES: dict[str, dict[str, Any]] = {
    "plain mesh": {"topology": "mesh"},
    "mtls mesh": {"topology": "mesh", "secure": "mtls"},
    "plain star": {"topology": "star"},
    "usrpwd star": {"secure": "usrpwd"},
}


def _one(mode: str, time_scale: float) -> dict[str, float]:
    from etswarm.agents.runner.runner import RunConfig
    from etswarm.agents.runner.swarm import run_swarm
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.sim.simulator import simulate
    from etswarm.protocol.spec.scenario import load_scenario
    from etswarm.scenarios.report.build import reference_check

    sc = load_scenario(ROOT / "scenarios" / "library" / "paper-example-3.toml")
    with tempfile.TemporaryDirectory() as d:
        run = run_swarm(Problem.from_scenario(sc, steps=PACES[time_scale]),
                        RunConfig(time_scale=time_scale, out=Path(d) / "run", **MODES[mode]))
    late, rx, lat, _ = _misses(run)
    ok, _, _ = reference_check(run, simulate(run.problem))
    return {"p50": float(np.median(lat)), "p99": float(np.percentile(lat, 99)),
            "misses": 100.0 * late / max(1, rx), "ready": run.timings["ready_s"],
            "match": float(ok)}


MESSAGES = 3000
RUN = "bench-secure"
#: mode -> (receiver identity and Zenoh mode, sender identity and mode)
PAIRS = {"plain": (("agent-2", "peer"), ("agent-1", "peer")),
         "mtls": (("agent-2", "peer"), ("agent-1", "peer")),
         "usrpwd": (("runner", "router"), ("agent-1", "client"))}


def _transport(kind: str, side: int, endpoint: str, secure_dir: str) -> Any:
    from etswarm.agents.transport.credentials import load
    from etswarm.agents.transport.zenoh_config import make_config
    from etswarm.agents.transport.zenoh_session import ZenohTransport

    who, mode = PAIRS[kind][side]
    cred = load(Path(secure_dir) / kind, who) if kind != "plain" else None
    listen = [] if mode == "client" else [endpoint if side == 0 else "tcp/127.0.0.1:0"]
    connect = [endpoint] if side == 1 else []
    return ZenohTransport.open(make_config(listen=listen, connect=connect, mode=mode,
                                           credentials=cred))


def _recv(kind: str, endpoint: str, secure_dir: str) -> None:
    from etswarm.agents.runtime.agent import Inbox
    from etswarm.protocol.wire.keys import key

    inbox = Inbox()
    t = _transport(kind, 0, endpoint, secure_dir)
    try:
        t.subscribe(key(RUN, "eta", 1), inbox.put)
        t.token(key(RUN, "alive", "runner" if kind == "usrpwd" else 2))
        print("ready", flush=True)
        deadline = time.monotonic() + 60
        got: list[tuple[bytes, int, int]] = []
        while len(got) < MESSAGES and time.monotonic() < deadline:
            time.sleep(0.05)
            got += inbox.drain()
    finally:
        t.close()
    print(json.dumps([(r - s) / 1e3 for _, s, r in got]), flush=True)


def _send(kind: str, endpoint: str, secure_dir: str) -> None:
    from etswarm.agents.runtime.bridge import LoopBridge
    from etswarm.protocol.wire.keys import key
    from etswarm.protocol.wire.messages import encode_send_time

    t = _transport(kind, 1, endpoint, secure_dir)

    async def main() -> None:
        ready = asyncio.Event()
        bridge = LoopBridge(asyncio.get_running_loop())
        t.watch_presence(key(RUN, "alive", "*"), bridge.sink(lambda k, alive: ready.set()))
        pub = t.publisher(key(RUN, "eta", 1), realtime=True)
        async with asyncio.timeout(20):
            await ready.wait()
        pub.warm()
        await _paced_send(lambda p, ts: pub.put(p, encode_send_time(ts)), MESSAGES)

    try:
        asyncio.run(main())
    finally:
        t.close()


def _latency(kind: str, secure_dir: str) -> np.ndarray:
    from etswarm.agents.runner.swarm import free_tcp_port
    from etswarm.agents.transport.zenoh_config import secure_endpoint

    ep = secure_endpoint(f"tcp/127.0.0.1:{free_tcp_port()}", kind)
    me = [sys.executable, "-m", "benchmarks.bench_secure"]
    recv = subprocess.Popen([*me, "recv", kind, ep, secure_dir], stdout=subprocess.PIPE,
                            text=True, cwd=ROOT)
    send = None
    try:
        assert recv.stdout is not None
        if recv.stdout.readline().strip() != "ready":
            raise RuntimeError(f"the {kind} receiver did not start")
        send = subprocess.Popen([*me, "send", kind, ep, secure_dir], cwd=ROOT)
        out, _ = recv.communicate(timeout=90)
        send.wait(timeout=30)
        return np.array(json.loads(out.strip().splitlines()[-1]))
    finally:
        for p in (recv, send):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


def _message_rows() -> list[dict[str, Any]]:
    from etswarm.agents.transport.credentials import generate

    with tempfile.TemporaryDirectory() as d:
        for kind in ("mtls", "usrpwd"):
            generate(Path(d) / kind, RUN, 2, kind)
        lat = {kind: _latency(kind, d) for kind in PAIRS}
    rows: list[dict[str, Any]] = []
    for kind, x in lat.items():
        p50, p99 = np.percentile(x, [50, 99]) if x.size else (float("nan"),) * 2
        rows += [{"name": f"one-way latency {kind}: p50", "value": float(p50), "unit": "us"},
                 {"name": f"one-way latency {kind}: p99", "value": float(p99), "unit": "us"},
                 {"name": f"one-way latency {kind}: delivered", "value": float(x.size),
                  "unit": f"of {MESSAGES}", "target": f"= {MESSAGES}",
                  "ok": bool(x.size == MESSAGES)}]
    for kind in ("mtls", "usrpwd"):
        rows.append({"name": f"one-way latency p50 {kind} / plain",
                     "value": float(np.median(lat[kind]) / np.median(lat["plain"])),
                     "unit": "x"})
    return rows


def _credential_rows() -> list[dict[str, Any]]:
    from etswarm.agents.transport.credentials import generate

    rows = []
    for kind in ("mtls", "usrpwd"):
        for N in (4, 50):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                generate(Path(d) / "secure", "bench", N, kind)
                dt = time.perf_counter() - t0
            rows.append({"name": f"generate {kind} credentials, {N} followers",
                         "value": dt * 1e3, "unit": "ms"})
    return rows


def _pace_rows(time_scale: float) -> list[dict[str, Any]]:
    got: dict[str, list[dict[str, float]]] = {m: [] for m in MODES}
    order = list(MODES)
    for r in range(ROUNDS):
        for mode in order[r % len(order):] + order[:r % len(order)]:
            got[mode].append(_one(mode, time_scale))
    med = {m: {k: float(np.median([r[k] for r in rs])) for k in rs[0]} for m, rs in got.items()}
    pace = "real time" if time_scale == 1 else f"x{time_scale:g}"
    rows: list[dict[str, Any]] = []
    for mode, v in med.items():
        tag = f"Example 3 {pace} {mode}"
        rows += [
            {"name": f"{tag}: latency p50", "value": v["p50"], "unit": "us"},
            {"name": f"{tag}: latency p99", "value": v["p99"], "unit": "us"},
            {"name": f"{tag}: deadline misses", "value": v["misses"], "unit": "%"},
            {"name": f"{tag}: all ready after launch", "value": v["ready"], "unit": "s"},
            {"name": f"{tag}: matches reference (rounds)",
             "value": float(sum(r["match"] for r in got[mode])), "unit": f"of {ROUNDS}"},
        ]
    for secure, plain in (("mtls mesh", "plain mesh"), ("usrpwd star", "plain star")):
        rows.append({"name": f"{pace}: latency p50 {secure} / {plain}",
                     "value": med[secure]["p50"] / med[plain]["p50"], "unit": "x"})
        rows.append({"name": f"{pace}: latency p99 {secure} / {plain}",
                     "value": med[secure]["p99"] / med[plain]["p99"], "unit": "x"})
        rows.append({"name": f"{pace}: ready time {secure} - {plain}",
                     "value": med[secure]["ready"] - med[plain]["ready"], "unit": "s"})
    return rows


def run() -> list[dict[str, Any]]:
    return [*_message_rows(), *(r for ts in PACES for r in _pace_rows(ts)),
            *_credential_rows()]


if __name__ == "__main__":
    role, kind, endpoint, secure_dir = sys.argv[1:5]
    if role == "recv":
        _recv(kind, endpoint, secure_dir)
    elif role == "send":
        _send(kind, endpoint, secure_dir)
    else:
        raise SystemExit(f"unknown role {role!r}")
