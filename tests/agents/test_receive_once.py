"""Receive once per process (issue 16, agents/runtime/intake.py): a packed host subscribes once per
data key its agents need, decodes and filters each publication once and hands it to every local
listener; the process's own counters (``meta["process_rx"]``) say so.

Unit: the :class:`Intake` alone — one subscription per sender for any number of listeners, the
last to leave undeclares it, a refusal counted for each listener of its key. In memory: the
counters of packed and unpacked in-process runs against what the network delivered to each
session (the memory transport's tap) and against the published broadcasts. Over Zenoh (the
acceptance test): 100 followers on a generated random digraph in 4 packed host processes; each
process received every broadcast some local agent needs once (not once per local recipient), and
the report matches the reference simulator.
"""

from __future__ import annotations

import asyncio
import collections
import json
import subprocess
import sys
import time

import pytest
from swarmkit import ROOT, generated_scenario_toml, random_scenario_toml

from etswarm.agents.records.trace import load_trace
from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.agents.runtime.intake import Intake, Mailbox
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.protocol.wire.idranges import parse_agent_ids
from etswarm.protocol.wire.keys import parse_key
from etswarm.protocol.wire.messages import Kind, VectorMessage, encode_send_time
from etswarm.protocol.wire.rejects import RejectCounts
from etswarm.scenarios.report.build import build_report

CLI = "import sys; from etswarm.scenarios.commands.cli import main; sys.exit(main(sys.argv[1:]))"
AT = encode_send_time(1)


class _Sub:
    def __init__(self, subs: dict, key: str):
        self.subs, self.key = subs, key

    def undeclare(self) -> None:
        del self.subs[self.key]


def test_an_intake_subscribes_once_per_sender_and_counts_a_refusal_for_each_listener():
    subs: dict[str, object] = {}

    def subscribe(key, sink):
        assert key not in subs, f"{key} subscribed twice"
        subs[key] = sink
        return _Sub(subs, key)

    it = Intake(n=2, max_sender=9, subscribe=subscribe)
    a, b, c = (Mailbox(i, RejectCounts(), it) for i in (1, 2, 5))
    la = it.listen(3, a, "k/3")
    lb = it.listen(3, b, "k/3")
    it.listen(4, c, "k/4")
    assert sorted(subs) == ["k/3", "k/4"]
    on3, on4 = subs["k/3"], subs["k/4"]
    on3(VectorMessage(Kind.ETA, 3, 1, 1, (1.0, 2.0)).encode(), AT, 10)
    on3(VectorMessage(Kind.ETA, 3, 1, 1, (1.0, 2.0)).encode(), AT, 11)     # a repeat
    on3(VectorMessage(Kind.ETA, 4, 2, 2, (1.0, 2.0)).encode(), AT, 12)     # 4 on 3's key
    on4(VectorMessage(Kind.ETA, 4, 2, 1, (3.0, 4.0)).encode(), AT, 13)
    assert it.deliveries == 4 and it.decodes == 0
    got_a = a.take()                       # the first to take pumps for all
    assert it.decodes == it.deliveries == 4 and it.handed == 3 and it.refused == 2
    got_b, got_c = b.take(), c.take()
    assert [(m.sender, m.step, r) for m, _, _, r in got_a] == [(3, 1, 10)]
    assert [(m.sender, m.step, r) for m, _, _, r in got_b] == [(3, 1, 10)]
    assert [(m.sender, m.step, r) for m, _, _, r in got_c] == [(4, 2, 13)]
    assert got_a[0][0] is got_b[0][0]      # decoded once, the same message to both
    # each listener of key 3 counts what it would have refused alone; 5 heard nothing wrong
    assert a.counts == b.counts == {"order": 1, "sender_key": 1} and c.counts == {}
    assert it.filter.counts == {"order": 1, "sender_key": 1}
    la.undeclare()
    assert sorted(subs) == ["k/3", "k/4"]          # b still listens to 3
    lb.undeclare()
    assert sorted(subs) == ["k/4"]                 # the last listener of 3 left
    st = it.stats()
    assert st["subscriptions"] == 2 and st["declared"] == 1 and st["senders"] == "3-4"


def _published(traces: dict[int, dict]) -> dict[int, int]:
    """How many data publications each agent made (leader: samples; follower: broadcasts)."""
    return {i: len(t["tx_step"]) for i, t in traces.items()}


def _check_once_per_process(problem: Problem, traces: dict[int, dict],
                            hosts: list[list[int]]) -> None:
    """Every host's counters: one delivery and decode per publication of each sender some
    local follower listens to, one hand-over per local listener."""
    pub = _published(traces)
    for ids in hosts:
        need = sorted({j for i in ids if i > 0 for j in problem.in_neighbours(i)})
        rx = [{k: v for k, v in traces[i]["meta"]["process_rx"].items() if k != "declared"}
              for i in ids]
        assert all(r == rx[0] for r in rx), ids    # one process: its agents say the same
        st = rx[0]
        assert (parse_agent_ids(st["senders"]) if st["senders"] else ()) == tuple(need), ids
        assert st["subscriptions"] == len(need), ids
        assert st["deliveries"] == st["decodes"] == sum(pub[j] for j in need), (ids, st)
        assert st["handed"] == sum(pub[j] for i in ids if i > 0
                                   for j in problem.in_neighbours(i)), (ids, st)
        assert st["refused"] == 0


@pytest.mark.parametrize("k", [1, 4])
def test_in_memory_a_process_receives_each_publication_once(tmp_path, k):
    path = tmp_path / "random-12.toml"
    path.write_text(random_scenario_toml(12, 7, steps=240))
    problem = Problem.from_scenario(load_scenario(path))
    per_session: collections.Counter[str] = collections.Counter()

    def tap(key, session, payload, attachment):
        if parse_key(key).kind in ("eta", "v"):
            per_session[session] += 1

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), tap=tap,
                            delay=lambda key, payload: 0.3e-3)
        return await run_in_process_async(problem, RunConfig(ready_timeout=5.0,
                                                             agents_per_process=k),
                                          out=tmp_path / "run", network=net)

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        run = r.run(main())
    assert build_report(run)[0].to_json()["matches_reference"] is True
    hosts = [list(range(j, min(j + k, 13))) for j in range(0, 13, k)]
    _check_once_per_process(problem, run.traces, hosts)
    # the counters are what the network delivered to each session: one per subscribed key
    for ids in hosts:
        name = f"agent-{ids[0]}" if k == 1 else f"host-{ids[0]}-{ids[-1]}"
        assert per_session[name] == run.traces[ids[0]]["meta"]["process_rx"]["deliveries"]
    if k == 4:   # a broadcast heard by several agents of a host was received once
        assert sum(run.traces[h[0]]["meta"]["process_rx"]["handed"] for h in hosts) > \
            sum(per_session.values())


@pytest.mark.swarm
@pytest.mark.slow
def test_100_followers_in_4_packed_hosts_receive_once_per_process_and_match_the_simulator(
        tmp_path):
    # 100 followers, random digraph (p = 0.05, seed 11; mu = 17 is 0.9 of its mu* = 18.74),
    # h = 10 ms at time scale 8: 80 ms steps, 200 steps (16 s), slow enough that none is late
    sc = tmp_path / "generated-100.toml"
    sc.write_text(generated_scenario_toml(
        100, graph='generate = "random"\np = 0.05\nleader_links = [1, 2, 3]', seed=11,
        steps=200, mu=17.0))
    out = tmp_path / "run"
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", CLI, "run", str(sc), "--agents-per-process",
                           "26", "--time-scale", "8", "--json", "--no-bound", "--out", str(out),
                           "--ready-timeout", "60"], capture_output=True, cwd=ROOT, timeout=120)
    try:
        report = json.loads(proc.stdout)
    except json.JSONDecodeError:
        raise AssertionError(f"no report (exit {proc.returncode}): "
                             f"{proc.stderr.decode()[-2000:]}") from None
    took = time.monotonic() - t0
    hosts = sorted(p.name for p in (out / "agents").glob("host-*.log"))
    assert hosts == ["host-0-25.log", "host-26-51.log", "host-52-77.log", "host-78-100.log"]
    assert report["incidents"] == [] and report["compared_steps"] == 200
    problem = Problem.from_scenario(load_scenario(sc))
    traces = {i: load_trace(out / "agents" / f"agent-{i}.npz") for i in range(101)}
    groups = [list(range(0, 26)), list(range(26, 52)), list(range(52, 78)),
              list(range(78, 101))]
    for ids in groups:               # one process each: the host's agents share its pid
        assert len({traces[i]["meta"]["pid"] for i in ids}) == 1, ids
    _check_once_per_process(problem, traces, groups)
    pub = _published(traces)
    handed = sum(traces[g[0]]["meta"]["process_rx"]["handed"] for g in groups)
    received = sum(traces[g[0]]["meta"]["process_rx"]["deliveries"] for g in groups)
    assert received < 0.8 * handed, (received, handed)      # once per process, not recipient
    assert sum(pub.values()) > 2000
    if report["deadline_misses"]:      # a loaded machine: late messages, as they came
        assert report["matches_replay"] is True, report["replay_first_difference"]
    else:
        assert proc.returncode == 0 and report["matches_reference"] is True, \
            report["first_difference"]
    print(f"100 followers in 4 processes: {received} deliveries for {handed} receptions, "
          f"{report['deadline_misses']} late, {took:.1f} s")


# -- the hot path's checks (issue 16, item 4) ------------------------------------------------
def test_sendable_refuses_what_a_receiver_would_and_keeps_the_rest():
    import math

    import numpy as np

    from etswarm.protocol.observer import Broadcast
    from etswarm.protocol.wire.rejects import MAX_MAGNITUDE

    ok = Broadcast(3, 10, 2, np.array([1.0, -2.0]))
    assert VectorMessage.sendable(ok) == VectorMessage.from_broadcast(ok)
    assert VectorMessage.sendable(Broadcast(0, 5, 5, np.ones(2))).kind == Kind.SAMPLE
    for bad in ([math.nan, 1.0], [1.0, math.nan], [math.inf, 0.0], [-math.inf, 0.0],
                [2 * MAX_MAGNITUDE, 0.0], [0.0, -2 * MAX_MAGNITUDE], [1e308, 1e308]):
        assert VectorMessage.sendable(Broadcast(3, 10, 2, np.array(bad))) is None, bad
    edge = Broadcast(3, 10, 2, np.array([MAX_MAGNITUDE, -MAX_MAGNITUDE]))
    assert VectorMessage.sendable(edge) is not None


def test_the_latency_sketch_is_within_its_resolution_of_the_window_percentiles():
    import numpy as np

    from etswarm.agents.runtime.agent import LatencySketch

    assert LatencySketch().quantiles((0.5, 0.99)) is None
    rng = np.random.default_rng(3)
    for scale in (40.0, 9e4, 2e7):
        x = np.maximum(0, rng.lognormal(0, 0.8, 3000) * scale).astype(int)
        s = LatencySketch(512)
        s.extend([-7, *x.tolist()])             # a negative latency is left out
        n = len(s)
        assert 256 <= n <= 512
        ref = np.percentile(x[-n:], [50, 99], method="lower")   # its rank q (n - 1)
        got = np.array(s.quantiles((0.5, 0.99)))
        assert np.all(np.abs(got / ref - 1) <= 1 / 16 + 1e-9), (scale, got, ref)
    small = LatencySketch(8)
    small.extend([3, 5, 9, 11])
    assert small.quantiles((0.0, 1.0)) == (3.0, 11.0)     # exact below 16 ns
