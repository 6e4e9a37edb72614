"""Swarm runtime benchmarks: delivery latency vs raw UDP, real-time Example 3, 50 followers.

Rows (``run()``), each measured in this one run so ratios compare like with like:

* one-way delivery latency of an event broadcast over Zenoh — the agents' own publisher
  settings (express, REAL_TIME, BLOCK) and receive path (the Zenoh callback timestamps and
  appends to the inbox) — vs a raw asyncio UDP datagram, both between two processes on
  loopback, paced at 1 ms by the agents' timerfd clock; goal: p50 ratio <= 1.5;
* Example 3 in real time (h = 1 ms, time scale 1): deadline misses <= 0.1 % of the messages,
  with the default and with the lowlatency transport (and under ``SCHED_FIFO`` when root);
* 50 followers (random digraph) at 10 ms per step: misses <= 1 %, all ready <= 5 s after launch;
* with each run, the CPU time per step of its agent processes (``cpu_s - cpu_start_s`` of each
  trace's meta: the whole process, Zenoh's threads included), followers' mean and leader.

The latency rows run the agents' own :class:`~etswarm.agents.transport.zenoh_session.ZenohTransport`
(its publisher and subscriber), not a copy of their settings.

``python -m benchmarks.bench_swarm zrecv|zsend|urecv|usend ...`` are the helper processes.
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

ROOT = Path(__file__).resolve().parent.parent
MESSAGES = 3000
PERIOD_NS = 1_000_000


# -- helper processes --------------------------------------------------------------------------
async def _paced_send(send: Any, count: int) -> None:
    from etswarm.agents.runtime.clock import real_clock
    from etswarm.protocol.wire.messages import Kind, VectorMessage

    clock = real_clock(steady=False)
    t0 = clock.now_ns() + 200_000_000
    try:
        for k in range(count):
            await clock.wait_until(t0 + k * PERIOD_NS)
            msg = VectorMessage(Kind.ETA, 1, k, k, (0.5, -0.25)).encode()
            send(msg, time.time_ns())
    finally:
        clock.close()


def _zenoh_recv(endpoint: str, count: int, timeout: float, lowlatency: bool = False) -> None:
    import threading

    from etswarm.agents.runtime.agent import Inbox
    from etswarm.agents.transport.zenoh_config import make_config
    from etswarm.agents.transport.zenoh_session import ZenohTransport

    inbox = Inbox()
    done = threading.Event()
    got = [0]
    sink = inbox.sink_for(1)

    def counted(payload: bytes, attachment: bytes | None, recv_ns: int) -> None:
        sink(payload, attachment, recv_ns)
        got[0] += 1
        if got[0] >= count:
            done.set()

    # exactly the agents' receive path: ZenohTransport.subscribe -> the inbox's sink
    t = ZenohTransport.open(make_config(listen=[endpoint], lowlatency=lowlatency))
    try:
        t.subscribe("bench/eta", counted)
        t.token("bench/ready")
        print("ready", flush=True)
        done.wait(timeout)
        lat = [(r - s) / 1e3 for _, s, r in inbox.drain()]
    finally:
        t.close()
    print(json.dumps(lat), flush=True)


def _zenoh_send(endpoint: str, count: int, lowlatency: bool = False) -> None:
    from etswarm.agents.transport.zenoh_config import make_config
    from etswarm.agents.transport.zenoh_session import ZenohTransport
    from etswarm.protocol.wire.messages import encode_send_time

    t = ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"], connect=[endpoint],
                                        lowlatency=lowlatency))
    try:
        pub = t.publisher("bench/eta", realtime=True)    # the agents' data publisher

        async def main() -> None:
            loop = asyncio.get_running_loop()
            ready = asyncio.Event()
            t.watch_presence("bench/ready",
                             lambda k, alive: alive and loop.call_soon_threadsafe(ready.set))
            async with asyncio.timeout(20):
                await ready.wait()
            await _paced_send(lambda p, s: pub.put(p, encode_send_time(s)), count)

        asyncio.run(main())
    finally:
        t.close()


def _udp_recv(port: int, count: int, timeout: float) -> None:
    lat: list[float] = []

    class Proto(asyncio.DatagramProtocol):
        def __init__(self, done: asyncio.Event):
            self.done = done

        def datagram_received(self, data: bytes, addr: Any) -> None:
            lat.append((time.time_ns() - int.from_bytes(data[-8:], "little")) / 1e3)
            if len(lat) >= count:
                self.done.set()

    async def main() -> None:
        done = asyncio.Event()
        loop = asyncio.get_running_loop()
        tr, _ = await loop.create_datagram_endpoint(lambda: Proto(done),
                                                    local_addr=("127.0.0.1", port))
        print("ready", flush=True)
        try:
            async with asyncio.timeout(timeout):
                await done.wait()
        except TimeoutError:
            pass
        tr.close()

    asyncio.run(main())
    print(json.dumps(lat), flush=True)


def _udp_send(port: int, count: int) -> None:
    async def main() -> None:
        loop = asyncio.get_running_loop()
        tr, _ = await loop.create_datagram_endpoint(asyncio.DatagramProtocol,
                                                    remote_addr=("127.0.0.1", port))
        await _paced_send(lambda p, t: tr.sendto(p + t.to_bytes(8, "little")), count)
        tr.close()

    asyncio.run(main())


# -- measurements --------------------------------------------------------------------------------
def _pair(recv_args: list[str], send_args: list[str], timeout: float = 60.0) -> np.ndarray:
    me = [sys.executable, "-m", "benchmarks.bench_swarm"]
    recv = subprocess.Popen(me + recv_args, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    send = None
    try:
        assert recv.stdout is not None
        line = recv.stdout.readline()
        if line.strip() != "ready":
            raise RuntimeError(f"receiver did not start: {line!r}")
        send = subprocess.Popen(me + send_args, cwd=ROOT)
        out, _ = recv.communicate(timeout=timeout)
        send.wait(timeout=timeout)
        return np.array(json.loads(out.strip().splitlines()[-1]))
    finally:
        for p in (recv, send):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()


def latency_rows() -> list[dict[str, Any]]:
    from etswarm.agents.runner.swarm import free_tcp_port

    port = free_tcp_port()
    z = _pair(["zrecv", f"tcp/127.0.0.1:{port}", str(MESSAGES)],
              ["zsend", f"tcp/127.0.0.1:{port}", str(MESSAGES)])
    port = free_tcp_port()
    zl = _pair(["zrecv", f"tcp/127.0.0.1:{port}", str(MESSAGES), "--lowlatency"],
               ["zsend", f"tcp/127.0.0.1:{port}", str(MESSAGES), "--lowlatency"])
    uport = free_tcp_port()
    u = _pair(["urecv", str(uport), str(MESSAGES)], ["usend", str(uport), str(MESSAGES)])
    zp50, zp99 = np.percentile(z, [50, 99])
    lp50, lp99 = np.percentile(zl, [50, 99])
    up50, up99 = np.percentile(u, [50, 99])
    ratio = zp50 / up50
    return [
        {"name": "event broadcast one-way latency p50 (zenoh)", "value": zp50, "unit": "us"},
        {"name": "event broadcast one-way latency p99 (zenoh)", "value": zp99, "unit": "us"},
        {"name": "same, lowlatency transport, p50", "value": lp50, "unit": "us"},
        {"name": "same, lowlatency transport, p99", "value": lp99, "unit": "us"},
        {"name": "asyncio UDP one-way latency p50 (baseline)", "value": up50, "unit": "us"},
        {"name": "asyncio UDP one-way latency p99 (baseline)", "value": up99, "unit": "us"},
        {"name": "latency ratio zenoh / UDP (p50)", "value": ratio, "unit": "x",
         "target": "<= 1.5", "ok": bool(ratio <= 1.5)},
        {"name": "latency ratio zenoh lowlatency / UDP (p50)", "value": lp50 / up50,
         "unit": "x", "target": "<= 1.5", "ok": bool(lp50 / up50 <= 1.5)},
        {"name": "zenoh messages delivered", "value": float(z.size), "unit": "msgs",
         "target": f"= {MESSAGES}", "ok": bool(z.size == MESSAGES)},
    ]


def _misses(run: Any) -> tuple[int, int, np.ndarray, np.ndarray]:
    late = rx = 0
    lat = []
    for i, t in run.traces.items():
        if i == 0:
            continue
        late += int(np.sum(t["rx_late"]))
        rx += int(t["rx_late"].size)
        lat.append((t["rx_recv_ns"] - t["rx_send_ns"]) / 1e3)
    ticks = np.concatenate([t["tick_late_ns"][t["tick_late_ns"] >= 0] / 1e3
                            for t in run.traces.values()])
    return late, rx, np.concatenate(lat), ticks


def cpu_per_step_us(run: Any) -> tuple[float, float]:
    """µs of process CPU per step over the run (``cpu_s - cpu_start_s`` of each trace's meta:
    the running phase, telemetry and Zenoh's threads included): followers' mean, leader."""
    per = {i: (t["meta"]["cpu_s"] - t["meta"]["cpu_start_s"]) / max(1, t["meta"]["steps"]) * 1e6
           for i, t in run.traces.items() if "cpu_start_s" in t["meta"] and "cpu_s" in t["meta"]}
    fol = [v for i, v in per.items() if i > 0]
    return (float(np.mean(fol)) if fol else float("nan")), per.get(0, float("nan"))


def example3_realtime_rows(steps: int = 8000, rt_priority: int | None = None,
                           lowlatency: bool = False) -> list[dict[str, Any]]:
    import os

    from etswarm.agents.runner.runner import RunConfig
    from etswarm.agents.runner.swarm import run_swarm
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.sim.simulator import simulate
    from etswarm.protocol.spec.scenario import load_scenario
    from etswarm.scenarios.report.build import reference_check

    if rt_priority and os.geteuid() != 0:
        return []
    sc = load_scenario(ROOT / "scenarios" / "library" / "paper-example-3.toml")
    with tempfile.TemporaryDirectory() as d:
        run = run_swarm(Problem.from_scenario(sc, steps=steps),
                        RunConfig(time_scale=1.0, out=Path(d) / "run", rt_priority=rt_priority,
                                  lowlatency=lowlatency))
    late, rx, lat, ticks = _misses(run)
    ok, _, _ = reference_check(run, simulate(run.problem))
    frac = 100.0 * late / max(1, rx)
    tag = "Example 3 real time" + (f" SCHED_FIFO {rt_priority}" if rt_priority else "") + \
        (" lowlatency" if lowlatency else "")
    return [
        {"name": f"{tag} (h=1 ms, {steps} steps): deadline misses", "value": frac,
         "unit": "%", "target": "<= 0.1 %", "ok": bool(frac <= 0.1)},
        {"name": f"{tag}: late messages", "value": float(late), "unit": f"of {rx}"},
        {"name": f"{tag}: delivery latency p50", "value": float(np.median(lat)), "unit": "us"},
        {"name": f"{tag}: delivery latency p99", "value": float(np.percentile(lat, 99)),
         "unit": "us"},
        {"name": f"{tag}: tick jitter p50", "value": float(np.median(ticks)), "unit": "us"},
        {"name": f"{tag}: tick jitter p99", "value": float(np.percentile(ticks, 99)),
         "unit": "us"},
        {"name": f"{tag}: matches reference", "value": float(ok), "unit": "bool"},
        {"name": f"{tag}: follower process CPU per step", "value": cpu_per_step_us(run)[0],
         "unit": "us"},
        {"name": f"{tag}: leader process CPU per step", "value": cpu_per_step_us(run)[1],
         "unit": "us"},
    ]


def fifty_rows(steps: int = 500) -> list[dict[str, Any]]:
    sys.path.insert(0, str(ROOT / "tests" / "kits"))
    from swarmkit import random_scenario_toml

    from etswarm.agents.runner.runner import RunConfig
    from etswarm.agents.runner.swarm import run_swarm
    from etswarm.protocol.problem import Problem
    from etswarm.protocol.spec.scenario import parse_scenario

    sc = parse_scenario(random_scenario_toml(50, seed=11, steps=steps))
    with tempfile.TemporaryDirectory() as d:
        run = run_swarm(Problem.from_scenario(sc),
                        RunConfig(time_scale=10.0, out=Path(d) / "run", ready_timeout=60))
    late, rx, lat, ticks = _misses(run)
    frac = 100.0 * late / max(1, rx)
    ready = run.timings["ready_s"]
    return [
        {"name": f"50 followers at 10 ms/step ({steps} steps): deadline misses", "value": frac,
         "unit": "%", "target": "<= 1 %", "ok": bool(frac <= 1.0)},
        {"name": "50 followers: all 51 agents ready after launch", "value": ready, "unit": "s",
         "target": "<= 5 s", "ok": bool(ready <= 5.0)},
        {"name": "50 followers: delivery latency p50", "value": float(np.median(lat)),
         "unit": "us"},
        {"name": "50 followers: delivery latency p99", "value": float(np.percentile(lat, 99)),
         "unit": "us"},
        {"name": "50 followers: tick jitter p99", "value": float(np.percentile(ticks, 99)),
         "unit": "us"},
        {"name": "50 followers: follower process CPU per step", "value": cpu_per_step_us(run)[0],
         "unit": "us"},
    ]


def run() -> list[dict[str, Any]]:
    return [*latency_rows(), *example3_realtime_rows(),
            *example3_realtime_rows(lowlatency=True),
            *example3_realtime_rows(rt_priority=10), *fifty_rows()]


if __name__ == "__main__":
    role, *rest = sys.argv[1:]
    if role == "zrecv":
        _zenoh_recv(rest[0], int(rest[1]), 60.0, lowlatency="--lowlatency" in rest)
    elif role == "zsend":
        _zenoh_send(rest[0], int(rest[1]), lowlatency="--lowlatency" in rest)
    elif role == "urecv":
        _udp_recv(int(rest[0]), int(rest[1]), 60.0)
    elif role == "usend":
        _udp_send(int(rest[0]), int(rest[1]))
    else:
        raise SystemExit(f"unknown role {role!r}")
