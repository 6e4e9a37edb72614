"""protocol.messages: versioned binary messages, pure encode/decode, validation of everything."""

import dataclasses
import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from etswarm.protocol.observer import Broadcast
from etswarm.protocol.wire.messages import (
    MAGIC,
    MAX_MAGNITUDE,
    VERSION,
    ChunkHeader,
    Kind,
    MessageError,
    Reason,
    StartMessage,
    StopMessage,
    TelemetryMessage,
    VectorMessage,
    decode,
    decode_send_time,
    encode_send_time,
    join_chunks,
    split_chunks,
    vector_size,
)
from etswarm.protocol.wire.status import AGENT_STATES, StatusRecord

finite = st.floats(allow_nan=False, allow_infinity=False)
within = st.floats(-MAX_MAGNITUDE, MAX_MAGNITUDE)   # what a vector message may carry
u64 = st.integers(0, 2**64 - 1)


@given(sender=st.integers(1, 0xFFFF), step=u64, index=u64,
       values=st.lists(within, min_size=1, max_size=20))
def test_eta_round_trip(sender, step, index, values):
    m = VectorMessage(Kind.ETA, sender, step, index, tuple(values))
    data = m.encode()
    assert len(data) == vector_size(len(values))
    assert decode(data) == m


@given(step=u64, values=st.lists(within, min_size=1, max_size=8))
def test_sample_round_trip(step, values):
    m = VectorMessage(Kind.SAMPLE, 0, step, step, tuple(values))
    assert decode(m.encode(), n=len(values)) == m


@given(values=st.lists(finite, min_size=1, max_size=4))
def test_any_finite_vector_encodes_and_the_decoder_bounds_its_magnitude(values):
    data = VectorMessage(Kind.ETA, 1, 3, 1, tuple(values)).encode()
    if max(map(abs, values)) <= MAX_MAGNITUDE:
        assert decode(data).values == tuple(values)
    else:
        with pytest.raises(MessageError, match="magnitude") as exc:
            decode(data)
        assert exc.value.reason == Reason.MAGNITUDE
    assert decode(data, max_magnitude=math.inf).values == tuple(values)


def test_layout_is_little_endian_and_compact():
    m = VectorMessage(Kind.ETA, 3, 578, 1, (1.5, -2.0))
    data = m.encode()
    assert len(data) == 39  # 23-byte header + 2 float64
    assert data[:3] == bytes([MAGIC, VERSION, 1])
    assert struct.unpack_from("<HQQH", data, 3) == (3, 578, 1, 2)
    assert struct.unpack_from("<2d", data, 23) == (1.5, -2.0)


def test_broadcast_conversion():
    b = Broadcast(2, 10, 3, np.array([0.25, 4.0]))
    m = VectorMessage.from_broadcast(b)
    assert m.kind == Kind.ETA and m.values == (0.25, 4.0)
    back = decode(m.encode()).to_broadcast()
    assert (back.sender, back.step, back.index) == (2, 10, 3)
    np.testing.assert_array_equal(back.eta, b.eta)
    assert VectorMessage.from_broadcast(Broadcast(0, 5, 5, np.ones(2))).kind == Kind.SAMPLE


@given(epoch=st.integers(1, 2**63 - 1), steps=u64, period=st.floats(1.0, 1e15),
       w=st.floats(1e-6, 1.0), dg=u64)
def test_start_round_trip(epoch, steps, period, w, dg):
    m = StartMessage(epoch, steps, period, w, dg)
    assert decode(m.encode()) == m


@given(sender=st.integers(0, 0xFFFF), step=u64, ev=u64, late=u64, done=st.booleans())
def test_telemetry_round_trip(sender, step, ev, late, done):
    m = TelemetryMessage(sender, step, ev, late, done)
    assert decode(m.encode()) == m


def test_stop_round_trip():
    for r in (0, 1):
        assert decode(StopMessage(r).encode()) == StopMessage(r)


def _vec(n=2, sender=1, kind=1, dim=None, values=None):
    values = values if values is not None else [1.0] * n
    return struct.pack("<BBBHQQH", MAGIC, VERSION, kind, sender, 5, 1,
                       n if dim is None else dim) + struct.pack(f"<{len(values)}d", *values)


@pytest.mark.parametrize(("data", "kw", "match"), [
    (b"", {}, "too short"),
    (b"\x00\x01\x01" + bytes(40), {}, "bad magic"),
    (bytes([MAGIC, 9, 1]) + bytes(40), {}, "unsupported protocol version 9"),
    (bytes([MAGIC, VERSION, 77]), {}, "unknown message kind 77"),
    (_vec()[:-1], {}, "says n = 2"),
    (_vec(dim=3), {}, "says n = 3"),
    (_vec(n=3), {"n": 2}, "does not match the system's n = 2"),
    (_vec(values=[1.0, math.nan]), {}, "finite"),
    (_vec(values=[math.inf, 1.0]), {}, "finite"),
    (_vec(sender=9), {"max_sender": 4}, "sender 9 out of range"),
    (_vec(sender=0), {}, "from a follower"),
    (_vec(sender=2, kind=2), {}, "from sender 0"),
    (_vec(n=0, values=[]), {}, "no values"),
    (_vec(), {"kinds": (Kind.START,)}, "unexpected message kind ETA"),
    (StopMessage(0).encode() + b"x", {}, "STOP message must be 4 bytes"),
    (bytes([MAGIC, VERSION, 4, 7]), {}, "stop reason"),
    (StartMessage(1, 1, 1e6, 1.0, 0).encode()[:-1], {}, "START message must be"),
])
def test_decode_rejects(data, kw, match):
    with pytest.raises(MessageError, match=match):
        decode(data, **kw)


def test_start_validates_fields():
    with pytest.raises(MessageError, match="window"):
        StartMessage(1, 1, 1e6, 1.5, 0)
    with pytest.raises(MessageError, match="period"):
        StartMessage(1, 1, 0.0, 1.0, 0)
    with pytest.raises(MessageError, match="period"):
        StartMessage(1, 1, math.inf, 1.0, 0)
    with pytest.raises(MessageError, match="epoch"):
        StartMessage(0, 1, 1e6, 1.0, 0)


def test_start_carries_pacing_not_the_model():
    # h reaches an agent once, in its plan; the start has the wall-clock period and the digest
    fields = {f.name for f in dataclasses.fields(StartMessage)}
    assert fields == {"epoch_ns", "steps", "period_ns", "window", "digest"}
    assert len(StartMessage(1, 1, 1e6, 1.0, 0).encode()) == 3 + 8 + 8 + 8 + 8 + 8


@given(t=st.integers(-2**63, 2**63 - 1))
def test_send_time_round_trip(t):
    att = encode_send_time(t)
    assert len(att) == 8 and decode_send_time(att) == t


def test_send_time_absent_or_malformed_is_unknown():
    assert decode_send_time(None) == 0
    assert decode_send_time(b"1234567") == 0 and decode_send_time(bytes(9)) == 0


@given(data=st.binary(max_size=300), size=st.integers(1, 64))
def test_chunks_round_trip(data, size):
    chunks = split_chunks(data, size)
    assert all(len(p) <= size for _, p in chunks)
    wire = [(h.encode(), p) for h, p in chunks]          # what crosses: attachment + payload
    parts = {}
    for att, p in reversed(wire):                         # any arrival order
        head = ChunkHeader.decode(att)
        parts[head.index] = p
        count = head.count
    assert join_chunks(parts, count) == data
    if count > 1:
        parts.pop(0)
        assert join_chunks(parts, count) is None          # a lost chunk is never papered over


def test_chunk_header_validation():
    assert ChunkHeader.decode(None) == ChunkHeader(0, 1)  # no attachment: a single part
    with pytest.raises(MessageError, match="8 bytes"):
        ChunkHeader.decode(b"abc")
    with pytest.raises(MessageError, match="index"):
        ChunkHeader.decode(struct.pack("<II", 3, 3))


@given(i=st.integers(0, 0xFFFF), pid=st.integers(1, 2**31), host=st.text(max_size=20),
       state=st.sampled_from(AGENT_STATES), step=u64, digest=u64)
def test_status_round_trip(i, pid, host, state, step, digest):
    r = StatusRecord(i, "leader" if i == 0 else "follower", pid, host, "run-1", digest, state,
                     step)
    assert StatusRecord.decode(r.encode()) == r


@pytest.mark.parametrize("raw", [b"", b"{", b"[]", b'{"id": 1}', b"\xff\xfe",
                                 b'{"id": 1, "role": "x", "pid": 1, "host": "", "run_id": "",'
                                 b' "state": "done", "step": 0, "digest": "00"}'])
def test_status_rejects(raw):
    with pytest.raises(MessageError):
        StatusRecord.decode(raw)


def test_message_error_is_value_error():
    assert issubclass(MessageError, ValueError)
