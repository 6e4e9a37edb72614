"""The agents' step loops on a virtual clock and an in-memory bus (no Zenoh, no real time)."""

import numpy as np
import pytest
from swarmkit import example3_problem, reference, virtual_swarm

from etswarm.agents.records.trace import TraceRecorder
from etswarm.agents.runtime.agent import FollowerAgent
from etswarm.agents.runtime.clock import LoopClock, StepSchedule, VirtualTimeLoop
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import Kind, VectorMessage, decode, encode_send_time

STEPS = 1200  # Example 3: followers 1, 2 fire at 578, followers 3, 4 at 1155


@pytest.fixture(scope="module")
def plan():
    return example3_problem(STEPS)


def test_swarm_matches_reference_event_for_event(plan):
    # deliveries take 0.3 of a 1 ms step: well inside the window
    leader, fs = virtual_swarm(plan, STEPS, delay=lambda k, p: 0.3e-3)
    ref = reference(plan, STEPS)
    for f, ev in zip(fs, ref.event_steps, strict=True):
        assert [s for s, *_ in f.trace.tx] == ev.tolist()
        assert [l for _, l, *_ in f.trace.tx] == list(range(len(ev)))
        assert f.trace.late == 0
        np.testing.assert_allclose(f.obs.eta, ref.eta[f.id - 1], rtol=0, atol=1e-12)
        np.testing.assert_allclose(f.trace.states[-1], ref.eta[f.id - 1], rtol=0, atol=1e-12)
    np.testing.assert_allclose(leader.trace.states[-1], ref.v, atol=1e-12)
    assert sum(len(ev) - 1 for ev in ref.event_steps) == 4


def test_only_events_are_published(plan):
    sent = []
    leader, fs = virtual_swarm(plan, 300, delay=lambda k, p: sent.append(k) or 0.0)
    eta = [k for k in sent if k.endswith("/eta")]
    assert len(eta) == plan.followers  # the t0 events only, nothing else from followers
    assert sum(1 for k in sent if k.endswith("/v")) == 300


def test_short_window_still_exact(plan):
    leader, fs = virtual_swarm(plan, STEPS, window=0.5, delay=lambda k, p: 0.2e-3)
    ref = reference(plan, STEPS)
    for f, ev in zip(fs, ref.event_steps, strict=True):
        assert [s for s, *_ in f.trace.tx] == ev.tolist()
        assert f.trace.late == 0


def test_late_broadcast_is_counted_and_rolled_forward(plan):
    # every broadcast of follower 1 arrives 2.5 steps late
    def delay(k, payload):
        return 2.5e-3 if k == key("t", "eta", 1) else 0.0

    leader, fs = virtual_swarm(plan, 700, delay=delay)
    f2 = fs[1]  # follower 2 hears follower 1
    late = [r for r in f2.trace.rx if r[0] == 1]
    assert len(late) == 2  # t0 and step 578
    for _, step, _, _, _, applied, is_late in late:
        assert is_late and applied == step + 2  # window of step k+2 closes at t_{k+3}
    assert f2.trace.late == 2
    assert all(f.trace.late == 0 for f in fs if f.id != 2)


def test_late_broadcast_prediction_is_exact():
    plan = example3_problem(10)
    f = plan.follower(2)  # neighbours 0, 1, 3
    x = np.array([0.3, -0.7])
    for _ in range(4):
        f.decide()
        f.update()
    f.decide()
    assert f.receive(VectorMessage(Kind.ETA, 1, 1, 1, tuple(x)).to_broadcast()) is True
    np.testing.assert_allclose(f.pred[f._row[1]], np.linalg.matrix_power(plan.E, 3) @ x,
                               atol=1e-15)


def test_invalid_messages_are_dropped_and_counted(plan):
    import asyncio

    async def main():
        clock = LoopClock()
        tr = TraceRecorder(1, steps=3, n=2)
        f = FollowerAgent(plan.follower(1), max_sender=4, publish=lambda p, t: None,
                          clock=clock, trace=tr)
        f.inbox.put(b"garbage", None, 0)
        f.inbox.put(VectorMessage(Kind.ETA, 9, 0, 0, (1.0, 2.0)).encode(), None, 0)  # id > N
        f.inbox.put(VectorMessage(Kind.ETA, 4, 0, 0, (1.0, 2.0, 3.0)).encode(), None, 0)  # n = 3
        valid = VectorMessage(Kind.ETA, 4, 0, 0, (1.0, 2.0)).encode()
        f.inbox.put(valid, encode_send_time(5), 7)
        await f.run(StepSchedule(clock.now_ns(), 1e6), 3)
        return f

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        f = r.run(main())
    assert f.trace.invalid == 3
    assert f.trace.rejects.as_dict() == {"magic": 1, "dimension": 1, "sender_range": 1}
    assert [(x[0], x[1], x[5]) for x in f.trace.rx] == [(4, 0, 0)]


def test_future_broadcasts_wait_for_their_step(plan):
    import asyncio

    async def main():
        clock = LoopClock()
        tr = TraceRecorder(1, steps=5, n=2)
        f = FollowerAgent(plan.follower(1), max_sender=4, publish=lambda p, t: None,
                          clock=clock, trace=tr)
        f.inbox.put(VectorMessage(Kind.ETA, 4, 3, 1, (1.0, 2.0)).encode(), encode_send_time(0), 0)
        await f.run(StepSchedule(clock.now_ns(), 1e6), 5)
        return f

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        f = r.run(main())
    assert [(x[1], x[5], x[6]) for x in f.trace.rx] == [(3, 3, False)]


def test_telemetry_snapshot(plan):
    leader, fs = virtual_swarm(plan, 50)
    t = fs[0].telemetry()
    assert (t.sender, t.step, t.events, t.late, t.done) == (1, 50, 1, 0, True)
    assert decode(t.encode()) == t
