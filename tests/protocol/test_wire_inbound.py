"""protocol.inbound: every reject by its named reason, the filter against an independent oracle
(property-based), the magnitude limit on the shipped scenarios, and the crash paths of issue 8
(a step of 2^64 - 1, a sender that is not its key's agent) in a follower's step loop."""

from __future__ import annotations

import asyncio
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from swarmkit import LIBRARY, example3_problem
from wirekit import Receiver, start, stop, tag, telemetry, vector

from etswarm.agents.records.trace import TraceRecorder, load_trace
from etswarm.agents.runtime.agent import FollowerAgent
from etswarm.agents.runtime.clock import LoopClock, StepSchedule, VirtualTimeLoop
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.simulator import simulate
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.protocol.wire.control import control_tag
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.messages import MAX_MAGNITUDE, Kind, VectorMessage, encode_send_time
from etswarm.protocol.wire.rejects import Reason, RejectCounts

KEY = bytes(range(32))
RUN = "r1"
K = 100
AT = encode_send_time(1)


def _filter(**kw) -> InboundFilter:
    return InboundFilter(n=2, max_sender=4, steps=K, run_id=RUN, control_key=KEY, **kw)


def _eta(sender=1, step=5, index=1, values=(1.0, 2.0)) -> bytes:
    return vector(1, sender, step, index, list(values))


DATA = [  # (payload, attachment, key's agent, reason)
    (b"", AT, 1, Reason.LENGTH),
    (b"\xe7\x03", AT, 1, Reason.LENGTH),
    (b"\x00" + _eta()[1:], AT, 1, Reason.MAGIC),
    (b"\xe7\x02" + _eta()[2:], AT, 1, Reason.VERSION),
    (b"\xe7\x03\x09" + _eta()[3:], AT, 1, Reason.KIND),
    (stop(), AT, 1, Reason.KIND),                          # a STOP on a data key
    (_eta()[:-1], AT, 1, Reason.LENGTH),
    (_eta() + b"\x00", AT, 1, Reason.LENGTH),
    (vector(1, 1, 5, 1, [1.0, 2.0, 3.0]), AT, 1, Reason.DIMENSION),
    (vector(1, 1, 5, 1, []), AT, 1, Reason.DIMENSION),
    (_eta(sender=9), AT, 1, Reason.SENDER_RANGE),
    (_eta(sender=0), AT, 0, Reason.SENDER_RANGE),          # the leader does not send ETA
    (vector(2, 3, 5, 5, [1.0, 2.0]), AT, 0, Reason.SENDER_RANGE),   # a sample from 3
    (vector(2, 0, 5, 4, [1.0, 2.0]), AT, 0, Reason.ORDER),          # sample index != step
    (_eta(values=(math.nan, 1.0)), AT, 1, Reason.NON_FINITE),
    (_eta(values=(1.0, -math.inf)), AT, 1, Reason.NON_FINITE),
    (_eta(values=(1.0, 2 * MAX_MAGNITUDE)), AT, 1, Reason.MAGNITUDE),
    (_eta(), None, 1, Reason.ATTACHMENT),
    (_eta(), b"1234567", 1, Reason.ATTACHMENT),
    (_eta(sender=3), AT, 2, Reason.SENDER_KEY),            # sender 3 on obs/2/eta
    (_eta(step=2**64 - 1, index=1), AT, 1, Reason.STEP_BEYOND_RUN),
    (_eta(step=K + 1), AT, 1, Reason.STEP_BEYOND_RUN),
    (_eta(step=5, index=6), AT, 1, Reason.ORDER),          # index above its step
]


@pytest.mark.parametrize(("payload", "att", "who", "reason"), DATA)
def test_each_data_reject_has_its_reason(payload, att, who, reason):
    f = _filter()
    assert f.data(payload, att, who) is None
    assert f.counts == {str(reason): 1} and f.last_error.reason == reason
    assert Receiver(2, 4, K, RUN, KEY).see("data", who, payload, att) == str(reason)


def test_order_is_per_sender_and_strict():
    f = _filter()
    assert f.data(_eta(step=5, index=1), AT, 1) is not None
    assert f.data(_eta(step=5, index=1), AT, 1) is None           # a replay
    assert f.data(_eta(step=7, index=1), AT, 1) is None           # index repeats
    assert f.data(_eta(step=4, index=2), AT, 1) is None           # step goes back
    assert f.data(_eta(step=9, index=2), AT, 1) is not None
    assert f.data(_eta(sender=2, step=3, index=0), AT, 2) is not None   # another sender
    assert f.data(_eta(step=50, index=50), AT, 1) is not None     # a restart: index = step
    assert f.counts == {"order": 3} and f.accepted == 4
    s = _filter()
    for k in range(5):                                            # leader samples, every step
        assert s.data(vector(2, 0, k, k, [0.0, 1.0]), AT, 0) is not None
    assert s.data(vector(2, 0, 3, 3, [0.0, 1.0]), AT, 0) is None


def test_control_needs_this_runs_tag():
    f = _filter()
    p = stop(1)
    assert f.control(p, None) is None                              # the 4-byte STOP of issue 8
    assert f.control(p, bytes(32)) is None
    assert f.control(p, control_tag(KEY, "r2", p)) is None         # recorded in another run
    assert f.control(p, control_tag(bytes(32), RUN, p)) is None    # another key
    assert f.counts == {"control_signature": 4}
    assert f.control(p, control_tag(KEY, RUN, p)).reason == 1
    assert control_tag(KEY, RUN, p) == tag(KEY, RUN, p)           # the documented definition
    bad = b"\xe7\x03\x04\x07"                                     # signed, but reason 7
    assert f.control(bad, control_tag(KEY, RUN, bad)) is None and f.counts["field"] == 1
    g = InboundFilter(n=2, max_sender=4, run_id=RUN)              # no key yet: nothing passes
    assert g.control(p, control_tag(KEY, RUN, p)) is None
    assert g.counts == {"control_signature": 1}


def test_telemetry_rejects():
    f = _filter()
    assert f.telemetry(telemetry(2, 10, [1.0, 2.0]), 2).sender == 2
    assert f.telemetry(telemetry(2, 10, []), 2) is not None        # no state yet
    assert f.telemetry(telemetry(3, 10, [1.0, 2.0]), 2) is None
    assert f.telemetry(telemetry(2, 10, [1.0]), 2) is None
    assert f.telemetry(telemetry(2, 10, [math.nan, 1.0]), 2) is None
    assert f.telemetry(telemetry(2, 10, [1.0, 2.0], done=2), 2) is None
    assert f.telemetry(telemetry(9, 10, [1.0, 2.0]), 9) is None
    assert f.counts == {"sender_key": 1, "dimension": 1, "non_finite": 1, "field": 1,
                        "sender_range": 1}


def test_counts_are_ordered_names():
    c = RejectCounts()
    for r in (Reason.ORDER, Reason.LENGTH, Reason.ORDER):
        c.add(r)
    assert c.as_dict() == {"length": 1, "order": 2} and c.total() == 3
    assert [r.value for r in Reason][:3] == ["length", "magic", "version"]


# -- the filter against the oracle, property-based -------------------------------------------
def _mutate(data: st.DataObject, p: bytes) -> bytes:
    op = data.draw(st.integers(0, 5))
    b = bytearray(p)
    if op == 0 and b:
        return bytes(b[:data.draw(st.integers(0, len(b) - 1))])
    if op == 1:
        return bytes(b) + data.draw(st.binary(min_size=1, max_size=12))
    if op == 2 and b:
        for _ in range(data.draw(st.integers(1, 3))):
            i = data.draw(st.integers(0, len(b) - 1))
            b[i] ^= 1 << data.draw(st.integers(0, 7))
    if op == 3 and len(b) > 2:
        b[data.draw(st.integers(0, 2))] = data.draw(st.integers(0, 255))
    return bytes(b)


big = st.one_of(st.integers(0, 120), st.sampled_from([2**64 - 1, K + 1, 2**63]))
value = st.one_of(st.floats(-3, 3), st.sampled_from([math.nan, math.inf, 1e151, -1e150]))


@st.composite
def data_message(draw):
    kind = draw(st.sampled_from([1, 2]))
    sender = draw(st.integers(0, 6))
    step = draw(big)
    index = step if kind == 2 and draw(st.booleans()) else draw(big)
    dim = draw(st.sampled_from([2, 2, 2, 0, 1, 3]))
    p = vector(kind, sender, step, index, draw(st.lists(value, min_size=dim, max_size=dim)))
    return p, draw(st.integers(0, 4)), draw(st.sampled_from([AT, AT, None, b"x"]))


@settings(max_examples=300, deadline=None)
@given(data=st.data(), msgs=st.lists(data_message(), min_size=1, max_size=25))
def test_data_filter_agrees_with_the_oracle(data, msgs):
    f, oracle = _filter(), Receiver(2, 4, K, RUN, KEY)
    for p, who, att in msgs:
        if data.draw(st.booleans()):
            p = _mutate(data, p)
        msg = f.data(p, att, who)
        why = oracle.see("data", who, p, att)
        assert (msg is None) == (why is not None), (p, why)
        if msg is not None:
            assert (msg.sender, msg.step, msg.index) == oracle.accepted[-1]
    assert f.counts == oracle.counts


@settings(max_examples=300, deadline=None)
@given(data=st.data(), payload=st.one_of(
    st.binary(max_size=60), st.builds(stop, st.integers(0, 255)),
    st.builds(start, st.integers(-5, 2**40), st.integers(0, 2**64 - 1),
              st.integers(0, 2**64 - 1))),
    signed=st.sampled_from(["yes", "no", "other-run", "none"]))
def test_control_filter_agrees_with_the_oracle(data, payload, signed):
    if data.draw(st.booleans()):
        payload = _mutate(data, payload)
    att = {"yes": tag(KEY, RUN, payload), "no": bytes(32), "none": None,
           "other-run": tag(KEY, "r9", payload)}[signed]
    f, oracle = _filter(), Receiver(2, 4, K, RUN, KEY)
    assert (f.control(payload, att) is None) == (oracle.see("ctl", None, payload, att)
                                                 is not None)
    assert f.counts == oracle.counts


@settings(max_examples=300, deadline=None)
@given(data=st.data(), who=st.integers(0, 5), sender=st.integers(0, 6),
       state=st.lists(value, max_size=3), done=st.integers(0, 2))
def test_telemetry_filter_agrees_with_the_oracle(data, who, sender, state, done):
    p = telemetry(sender, 7, state, done=done)
    if data.draw(st.booleans()):
        p = _mutate(data, p)
    f, oracle = _filter(), Receiver(2, 4, K, RUN, KEY)
    assert (f.telemetry(p, who) is None) == (oracle.see("telemetry", who, p, None) is not None)
    assert f.counts == oracle.counts


@settings(max_examples=500, deadline=None)
@given(payload=st.binary(max_size=200), att=st.one_of(st.none(), st.binary(max_size=40)),
       who=st.one_of(st.none(), st.integers(0, 10)))
def test_garbage_never_raises(payload, att, who):
    f = _filter()
    f.data(payload, att, who)
    f.control(payload, att)
    f.telemetry(payload, who)
    assert 0 <= f.accepted <= 3 and f.counts.total() + f.accepted == 3


# -- the magnitude limit on the shipped scenarios --------------------------------------------
@pytest.mark.filterwarnings("ignore:overflow encountered")   # the trigger's gap may be inf
@pytest.mark.parametrize("path", sorted(LIBRARY.glob("*.toml")), ids=lambda p: p.stem)
def test_magnitude_limit_passes_legit_runs_and_bounds_one_update(path):
    p = Problem.from_scenario(load_scenario(path))
    ref = simulate(p)
    # legitimate: the largest value any agent broadcasts in the shipped run is far below it
    v = [np.linalg.matrix_power(p.E, k) @ p.v0 for k in (0, p.steps)]
    peak = max(float(np.abs(ref.eta).max()), *(float(np.abs(x).max()) for x in v),
               float(np.nanmax(ref.error)))
    assert peak < MAX_MAGNITUDE / 1e40, peak
    # safe: what a message carries has a finite norm, and a follower whose predictors all
    # hold +-MAX, rolled forward by the largest E^m of the run (as a late message would be),
    # updates to a finite estimate
    assert np.isfinite(np.linalg.norm(np.full(p.n, MAX_MAGNITUDE)))
    Ek = np.eye(p.n)
    grow = 1.0
    for _ in range(p.steps):
        Ek = Ek @ p.E
        grow = max(grow, float(np.linalg.norm(Ek, np.inf)))
    for i in range(1, p.N + 1):
        f = p.follower(i)
        s = f.snapshot()
        s["pred"][:] = MAX_MAGNITUDE * grow
        s["eta"][:] = MAX_MAGNITUDE * grow
        f.restore(s)
        f.decide()
        f.update()
        assert np.all(np.isfinite(f.eta)), (i, grow)


# -- the crash paths of issue 8, in a follower's step loop ------------------------------------
def test_a_follower_survives_what_crashed_it():
    plan = example3_problem(20)
    tr = TraceRecorder(3, steps=20, n=2)

    async def main():
        clock = LoopClock()
        f = FollowerAgent(plan.follower(3), max_sender=4, publish=lambda p, t: None,
                          clock=clock, trace=tr)
        on2, on4 = f.inbox.sink_for(2), f.inbox.sink_for(4)
        on2(VectorMessage(Kind.ETA, 2, 2**64 - 1, 1, (1.0, 2.0)).encode(), AT, 0)
        on2(VectorMessage(Kind.ETA, 2, 3, 2**64 - 1, (1.0, 2.0)).encode(), AT, 0)
        on4(VectorMessage(Kind.ETA, 3, 1, 1, (1.0, 2.0)).encode(), AT, 0)   # 3 on obs/4
        on4(VectorMessage(Kind.ETA, 4, 2, 1, (1.0, 2.0)).encode(), AT, 0)   # the real one
        await f.run(StepSchedule(clock.now_ns(), 1e6), 20)
        f.finish(20)
        return f

    with asyncio.Runner(loop_factory=VirtualTimeLoop) as r:
        f = r.run(main())
    assert tr.completed and tr.rejects.as_dict() == {"sender_key": 1, "step_beyond_run": 1,
                                                     "order": 1}
    back = load_trace(tr.to_npz_bytes())                 # the trace is written, not lost
    assert back["meta"]["rejects"] == tr.rejects.as_dict() and back["meta"]["invalid"] == 3
    assert [(int(s), int(k)) for s, k in zip(back["rx_sender"], back["rx_step"],
                                             strict=True)] == [(4, 2)]
    assert f.telemetry().rejects == 3
    assert struct.unpack_from("<Q", f.telemetry().encode(), 3 + 2 + 8 * 3 + 1 + 8 * 4)[0] == 3


def test_status_replies_that_nest_too_deep_are_refused_not_raised():
    from etswarm.agents.transport.queries import status_of
    from etswarm.protocol.wire.messages import MessageError
    from etswarm.protocol.wire.status import StatusRecord

    with pytest.raises(MessageError, match="not a status record"):
        StatusRecord.decode(b"[" * 100_000)
    assert status_of(1, b"[" * 100_000) is None
