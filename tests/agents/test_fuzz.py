"""Fuzzing live agents: at least 10^4 random and mutated messages sent to a running swarm.

Example 3 runs in process (the real runner and agent lifecycles over the in-memory network, in
virtual time) while an attacker session publishes, at every step, random bytes and mutations of
valid ETA, SAMPLE, START, STOP and TELEMETRY messages — truncations, bit flips, wrong versions
and kinds, huge steps, NaN/inf and huge values, sender/key mismatches, replays of its own and of
the swarm's messages, forged and cross-run stops. An independent oracle (``tests/kits/wirekit.py``)
sees every delivery, in each receiver's order, and says what must be refused and why.

The swarm must run to the end, keep finite estimates, refuse exactly what the oracle refuses
(by reason, per receiver) and accept exactly what it accepts.
"""

from __future__ import annotations

import asyncio
import struct
from collections import Counter

import numpy as np
import pytest
from swarmkit import example3_problem
from wirekit import Fuzzer, Receiver

from etswarm.agents.runner.inprocess import TaskLauncher, run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.wire.keys import key, parse_key
from etswarm.scenarios.report.build import rejects_report

STEPS = 1200
PER_STEP = 9                       # attacks per step: about 10^4 over the run
FIRST, LAST = 20, STEPS - 30       # the attack window (steps)
TOPIC = {"eta": "data", "v": "data", "ctl": "ctl", "telemetry": "telemetry"}


def _fuzz_run(tmp_path, seed: int):
    problem = example3_problem(STEPS)
    run_id = f"fuzz{seed}"
    receivers: dict[str, Receiver] = {}
    started: dict[str, int] = {}
    listened = sorted({j for i in range(1, problem.N + 1) for j in problem.in_neighbours(i)
                       if j > 0})
    fuzzer = Fuzzer(seed, n=problem.n, N=problem.N, K=STEPS, run_id=run_id, edges=listened)
    sent = Counter()

    def tap(k: str, session: str, payload: bytes, attachment: bytes | None) -> None:
        rcv = receivers.get(session)
        pk = parse_key(k)
        if rcv is None or pk.kind not in TOPIC:
            return
        expected = 0 if pk.kind == "v" else pk.who if isinstance(pk.who, int) else None
        why = rcv.see(TOPIC[pk.kind], expected, payload, attachment)
        if why is None and pk.kind == "ctl" and payload[2] == 3 and "epoch" not in started:
            started["epoch"], = struct.unpack_from("<q", payload, 3)
        if why is None and session == "runner" and len(fuzzer.seen) < 10_000 \
                and fuzzer.rng.random() < 0.02:
            fuzzer.seen.append((pk.kind, pk.who if isinstance(pk.who, int) else None, payload,
                                attachment))                         # the swarm's, to replay

    def on_launch(launcher: TaskLauncher) -> None:
        for name in ["runner", *(f"agent-{i}" for i in range(problem.N + 1))]:
            receivers[name] = Receiver(problem.n, problem.N, STEPS, run_id,
                                       launcher.control_key)

    async def attack(net: MemoryNetwork) -> None:
        me = net.session("attacker")
        pubs = {}
        loop = asyncio.get_running_loop()
        while "epoch" not in started:
            await asyncio.sleep(1e-3)
        period = 1e-3
        t0 = started["epoch"] / 1e9
        await asyncio.sleep(max(0.0, t0 + FIRST * period - loop.time()))
        while (step := int((loop.time() - t0) / period)) < LAST:
            for _ in range(PER_STEP):
                kind, who, payload, att = fuzzer.next(step)
                k = key(run_id, kind, who) if kind in ("eta", "telemetry") else key(run_id, kind)
                if k not in pubs:
                    pubs[k] = me.publisher(k)
                pubs[k].put(payload, att)
                sent[kind] += 1
            await asyncio.sleep(period)

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), tap=tap)
        attacker = asyncio.ensure_future(attack(net))
        run = await run_in_process_async(
            problem, RunConfig(run_id=run_id, ready_timeout=5.0), out=tmp_path / "run",
            network=net, on_launch=on_launch)
        await attacker
        return run

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    return problem, run, receivers, sent


@pytest.mark.parametrize("seed", [1, 2])
def test_live_agents_refuse_what_they_must_and_only_that(tmp_path, seed):
    problem, run, receivers, sent = _fuzz_run(tmp_path, seed)
    total_sent = sum(sent.values())
    assert total_sent >= 10_000, sent
    # the swarm ran to the end: every agent finished, every step was computed, all finite
    assert run.exit_codes == {i: 0 for i in range(problem.N + 1)}
    for i, tr in run.traces.items():
        assert tr["meta"]["completed"] and tr["meta"]["steps_done"] == STEPS, i
        states = tr["v"] if i == 0 else tr["eta"]
        assert np.all(np.isfinite(states)), f"agent {i} has a non-finite estimate"
    # every receiver refused exactly what the oracle refuses, for the oracle's reason
    for i in range(problem.N + 1):
        oracle = receivers[f"agent-{i}"]
        assert run.traces[i]["meta"]["rejects"] == dict(oracle.counts), i
        assert run.traces[i]["meta"]["invalid"] == sum(oracle.counts.values())
        if i > 0:                 # and accepted (applied, or recorded unused) what it accepts
            rx = run.traces[i]
            got = sorted(zip(rx["rx_sender"].tolist(), rx["rx_step"].tolist(),
                             rx["rx_index"].tolist(), strict=True))
            assert got == sorted(oracle.accepted), i
    runner = receivers["runner"]
    assert run.rejects == dict(runner.counts)
    assert sorted((w[1], w[2], w[3]) for w in run.wire) == sorted(runner.accepted)
    # the report adds them up; the attack exercised every reason a stranger can cause
    rep = rejects_report(run)
    refused = sum(sum(r.counts.values()) for r in receivers.values())
    assert rep["total"] == refused > 0.8 * total_sent
    seen = {k for k, v in rep["by_reason"].items() if v}
    assert seen >= {"length", "magic", "version", "kind", "dimension", "non_finite",
                    "magnitude", "sender_range", "sender_key", "step_beyond_run", "order",
                    "attachment", "control_signature", "field"}, seen
    print(f"fuzz seed {seed}: {total_sent} messages sent ({dict(sent)}), "
          f"{refused} deliveries refused: {rep['by_reason']}")
