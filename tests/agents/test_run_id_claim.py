"""One runner per run id (issue 13): a runner that finds its run id taken on the network refuses
at once, naming the other runner; two that start at the same moment both refuse; and a runner
takes a status or a trace only from an agent that holds its control key.

Over the in-memory network (``agents/transport/memory.py``) here; the real thing — two
``etswarm run`` of one run id on one Zenoh network on loopback — is
``test_two_runners_of_one_run_id_on_one_network``."""

from __future__ import annotations

import asyncio
import subprocess
import sys
import time

import pytest
import zenoh
from securekit import CLI, finish, foreign, free_port, start_run
from swarmkit import ROOT, example3_problem

from etswarm.agents.runner.claim import RunIdTakenError, answer_runner, find_runner, runner_record
from etswarm.agents.runtime.bridge import LoopBridge
from etswarm.agents.transport.memory import MemoryNetwork
from etswarm.agents.transport.queries import query_candidates, status_of
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.protocol.wire.control import new_control_key, sign_reply, verify_reply
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import ChunkHeader
from etswarm.protocol.wire.rejects import MessageError, RejectCounts
from etswarm.protocol.wire.status import StatusRecord


def _claim(t, bridge, run_id, endpoint):
    rec = runner_record(run_id, endpoint)
    t.queryable(key(run_id, "runner"), bridge.sink(lambda q: answer_runner(rec, q)))
    return rec


def test_a_taken_run_id_is_found_and_names_the_runner():
    async def main():
        net = MemoryNetwork(asyncio.get_running_loop())
        bridge = LoopBridge(asyncio.get_running_loop())
        a, b = net.session("a"), net.session("b")
        assert await find_runner(b, "twin") is None              # nobody runs it yet
        rec = _claim(a, bridge, "twin", "tcp/127.0.0.1:7447")
        other = await find_runner(b, "twin")
        assert other == rec
        assert await find_runner(a, "twin", mine=rec.nonce) is None   # itself does not count
        assert await find_runner(b, "other-run") is None
        return RunIdTakenError("twin", other)

    exc = asyncio.run(main())
    assert "tcp/127.0.0.1:7447" in str(exc) and "--run-id" in str(exc)


def test_two_runners_that_start_at_once_both_refuse():
    """Neither sees the other before it declares; each sees the other after: both refuse."""
    async def main():
        net = MemoryNetwork(asyncio.get_running_loop())
        bridge = LoopBridge(asyncio.get_running_loop())
        a, b = net.session("a"), net.session("b")
        assert await find_runner(a, "twin") is None and await find_runner(b, "twin") is None
        ra = _claim(a, bridge, "twin", "tcp/127.0.0.1:1111")
        rb = _claim(b, bridge, "twin", "tcp/127.0.0.1:2222")
        return (await find_runner(a, "twin", mine=ra.nonce),
                await find_runner(b, "twin", mine=rb.nonce), ra, rb)

    seen_by_a, seen_by_b, ra, rb = asyncio.run(main())
    assert seen_by_a == rb and seen_by_b == ra


def test_a_reply_is_bound_to_the_runners_key_and_to_its_key_expression():
    secret, other = new_control_key(), new_control_key()
    k = key("r1", "status", 2)
    head = ChunkHeader(0, 1).encode()
    att = sign_reply(secret, k, b"payload", head)
    assert verify_reply(secret, k, b"payload", att) == head
    for bad_key, reply_key, payload, attachment in [
            (other, k, b"payload", att),                           # another runner's agents
            (secret, key("r1", "status", 3), b"payload", att),     # said for another agent
            (secret, key("r2", "status", 2), b"payload", att),     # in another run
            (secret, k, b"payloaD", att),                          # changed on the way
            (secret, k, b"payload", head),                         # unsigned
            (secret, k, b"payload", None)]:
        with pytest.raises(MessageError) as info:
            verify_reply(bad_key, reply_key, payload, attachment)
        assert info.value.reason == "reply_signature"


def test_the_runner_takes_status_only_from_its_own_agents():
    """Two agents answer on status/1: the one signed with the runner's key counts, the other
    (another runner's agent, signed with its own key) is counted as reply_signature."""
    mine, theirs = new_control_key(), new_control_key()

    async def main():
        net = MemoryNetwork(asyncio.get_running_loop())
        problem = example3_problem(10)
        for secret, pid in ((mine, 111), (theirs, 222)):
            s = net.session(f"agent-{pid}")
            st = StatusRecord(1, "follower", pid, "h", "twin", problem.digest, "ready", 0)

            def answer(q, st=st, secret=secret):
                k = key("twin", "status", 1)
                q.reply(k, st.encode(), sign_reply(secret, k, st.encode(),
                                                   ChunkHeader(0, 1).encode()))
                q.drop()
            s.queryable(key("twin", "status", 1), answer)
        counts = RejectCounts()
        runner = net.session("runner")
        got = await query_candidates(runner, key("twin", "status", "*"), 1.0, status_of, counts,
                                     verify=lambda k, p, a: verify_reply(mine, k, p, a))
        return got, counts

    got, counts = asyncio.run(main())
    assert [st.pid for st in got[1]] == [111]
    assert counts == {"reply_signature": 1}


def _runner_answers(endpoint: str, run_id: str, timeout: float) -> bool:
    """Whether a runner of ``run_id`` answers at ``endpoint`` within ``timeout`` (polled)."""
    conf = make_config(listen=["tcp/127.0.0.1:0"], connect=[endpoint])
    with zenoh.open(conf) as s:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any(r.ok is not None for r in s.get(key(run_id, "runner"), timeout=0.5)):
                return True
            time.sleep(0.1)
    return False


@pytest.mark.swarm
def test_two_runners_of_one_run_id_on_one_network(tmp_path):
    """The second runner joins the first's endpoint (``--rendezvous``) with the same run id:
    it refuses at once (exit 2, one line naming the first runner's endpoint, nothing written),
    and the first run is untouched (its report matches, no message of another run in it)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # 3000 steps at 5 ms: 15 s of run, so the first runner is still there when the second one
    # has started and dialled it (at 1 ms per step the first run was over before a second
    # runner, slow to start on a loaded machine, reached it: "no Zenoh node answers")
    first = start_run(tmp_path / "first", "--run-id", "twin", "--listen", endpoint,
                      steps=3000, time_scale=5)
    try:
        assert _runner_answers(endpoint, "twin", 60.0), "the first runner never answered"
        t0 = time.monotonic()
        second = subprocess.run(
            [sys.executable, "-c", CLI, "run", "paper-example-3", "--steps", "300", "--json",
             "--run-id", "twin", "--rendezvous", endpoint, "--out", str(tmp_path / "second")],
            capture_output=True, text=True, timeout=60, cwd=ROOT)
        took = time.monotonic() - t0
        still_running = first.poll() is None
    finally:
        rc, report, err = finish(first)
    assert still_running, "the first run ended before the second runner was done: lengthen it"
    assert second.returncode == 2, second.stderr
    lines = second.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("etswarm: error: --run-id: "), lines
    assert endpoint in lines[0] and "taken" in lines[0], lines[0]
    assert took < 30, took                   # at once: imports and one query, no run
    assert not (tmp_path / "second").exists()
    assert rc == 0, err[-2000:]
    assert report["partial"] is None and report["rejects"]["total"] == 0
    assert report["matches_reference"] or report["matches_replay"], report["first_difference"]
    problem = example3_problem(10)
    assert foreign(tmp_path / "first", {i: list(problem.in_neighbours(i))
                                        for i in range(1, problem.N + 1)}) == []
