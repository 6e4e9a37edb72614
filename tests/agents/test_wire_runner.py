"""The runner refuses what it receives too, and never fails a run for it: garbage status and
trace replies, forged and malformed telemetry (an early "done" among them), broadcasts on the
wrong key. The report's ``rejects`` key and the dashboard show the counts."""

from __future__ import annotations

import asyncio

import numpy as np
from swarmkit import example3_problem, reference
from wirekit import telemetry, vector

from etswarm.agents.runner.inprocess import run_in_process_async
from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runtime.clock import VirtualTimeLoop
from etswarm.agents.transport.base import Reply
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.agents.transport.queries import gather_payloads
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import ChunkHeader, TelemetryMessage, encode_send_time
from etswarm.protocol.wire.rejects import Reason
from etswarm.scenarios.dashboard.render import render
from etswarm.scenarios.dashboard.state import DashboardModel
from etswarm.scenarios.report.build import build_report, rejects_report

STEPS = 1200
RUN = "hostile"


def _hostile_run(tmp_path):
    problem = example3_problem(STEPS)

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop(), delay=lambda k, p: 1e-4)
        bad = net.session("intruder")

        def garbage(q) -> None:                       # answers every status and trace query
            q.reply(key(RUN, "status", 2), b"{not json")
            q.reply(key(RUN, "trace", 2), b"PK\x03\x04 nope", ChunkHeader(0, 1).encode())
            q.drop()

        bad.queryable(key(RUN, "status", 2), garbage)
        bad.queryable(key(RUN, "trace", 2), garbage)

        async def forge() -> None:
            await asyncio.sleep(1.0)                  # the run is under way (virtual time)
            for i in range(problem.N + 1):            # everyone is "done" (well-formed: taken,
                bad.put(key(RUN, "telemetry", i),     # but not believed before the end)
                        TelemetryMessage(i, STEPS, 1, 0, True).encode())
                bad.put(key(RUN, "telemetry", i), telemetry(i + 1, 5, [1.0, 2.0]))  # wrong key
                bad.put(key(RUN, "telemetry", i), b"\xe7")
            pub = bad.publisher(key(RUN, "eta", 2))
            pub.put(vector(1, 3, 10, 1, [1.0, 2.0]), encode_send_time(1))   # sender 3 on obs/2

        forger = asyncio.ensure_future(forge())
        run = await run_in_process_async(problem, RunConfig(run_id=RUN, ready_timeout=5.0),
                                         out=tmp_path / "run", network=net)
        await forger
        return run

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        return problem, r.run(main())


def test_the_runner_survives_garbage_and_counts_it(tmp_path):
    problem, run = _hostile_run(tmp_path)
    assert all(t["meta"]["completed"] and t["meta"]["steps_done"] == STEPS
               for t in run.traces.values())             # "done" was not believed early
    ref = reference(problem, STEPS)
    for i, ev in enumerate(ref.event_steps, start=1):
        assert run.traces[i]["tx_step"].tolist() == ev.tolist()
        np.testing.assert_allclose(run.traces[i]["eta"][-1], ref.eta[i - 1], atol=1e-12)
    # one garbage status, one trace: unsigned, so refused before they are parsed (the tag binds
    # a reply to an agent that holds the runner's control key)
    assert run.rejects["reply_signature"] >= 2
    # telemetry of i + 1 on i's key (of 5, no agent, on 4's), and the broadcast of 3 on obs/2
    assert run.rejects["sender_key"] == problem.N + 1 and run.rejects["sender_range"] == 1
    assert run.rejects["length"] == problem.N + 1
    # follower 3 and 4 listen to 2: they refused the mislabelled broadcast too
    assert [run.traces[i]["meta"]["rejects"] for i in (3, 4)] == [{"sender_key": 1}] * 2
    report = build_report(run)[0].to_json()
    assert report["matches_reference"] is True
    rj = report["rejects"]
    assert set(rj) == {"total", "by_reason", "per_agent", "runner"}
    assert set(rj["by_reason"]) == {r.value for r in Reason}
    assert rj["per_agent"]["3"] == {"total": 1, "by_reason": {"sender_key": 1}}
    assert rj["runner"]["total"] == sum(run.rejects.values())
    assert rj["runner"]["by_reason"] == run.rejects
    assert rj["total"] == rj["runner"]["total"] + 2
    assert report["run"]["invalid_messages"] == 2        # the old key is kept


def test_report_reads_traces_without_reasons(tmp_path):
    _, run = _hostile_run(tmp_path)
    run.traces[1]["meta"].pop("rejects")
    run.traces[1]["meta"]["invalid"] = 4
    assert rejects_report(run)["per_agent"]["1"] == {"total": 4,
                                                     "by_reason": {"unclassified": 4}}


def test_gather_payloads_keeps_two_repliers_apart():
    h = [ChunkHeader(i, 2).encode() for i in range(2)]
    replies = [Reply("k", b"a0", h[0]), Reply("k", b"x0", h[0]), Reply("k", b"a1", h[1]),
               Reply("k", b"x1", h[1]), Reply("k", b"solo"), Reply("k", b"?", b"bad")]
    assert gather_payloads(replies) == {"k": [b"a0a1", b"x0x1", b"solo"]}


def test_dashboard_shows_refused_messages():
    problem = example3_problem(100)
    mon = SwarmMonitor("r", agents=problem.N, n=problem.n)
    mon.telemetry = {i: TelemetryMessage(i, 50, 1, 0, state=(1.0, 0.0), rejects=3 * i)
                     for i in range(problem.N + 1)}
    mon.rejects.add(Reason.SENDER_KEY)
    model = DashboardModel(problem, mon)
    s = model.snapshot()
    assert [r.rejects for r in s.rows] == [3, 6, 9, 12]
    assert s.rejects == 3 + 6 + 9 + 12 + 1
    assert any("follower 4 refused 12 message(s)" in a.text for a in s.alerts)
    assert any("watcher" in a.text for a in s.alerts)
    from rich.console import Console

    con = Console(width=120, record=True, color_system=None)
    con.print(render(s, width=120, height=40))
    text = con.export_text()
    assert "refused 31" in text and " rej " in text
