"""protocol.messages: versioned binary messages, pure encode/decode, validation of everything."""

import math
import struct

import numpy as np
import pytest
from etswarm.protocol.messages import (
    MAGIC,
    VERSION,
    Kind,
    MessageError,
    StartMessage,
    StopMessage,
    TelemetryMessage,
    VectorMessage,
    decode,
    vector_size,
)
from etswarm.protocol.observer import Broadcast
from hypothesis import given
from hypothesis import strategies as st

finite = st.floats(allow_nan=False, allow_infinity=False)
u64 = st.integers(0, 2**64 - 1)


@given(sender=st.integers(1, 0xFFFF), step=u64, index=u64,
       values=st.lists(finite, min_size=1, max_size=20))
def test_eta_round_trip(sender, step, index, values):
    m = VectorMessage(Kind.ETA, sender, step, index, tuple(values))
    data = m.encode()
    assert len(data) == vector_size(len(values))
    assert decode(data) == m


@given(step=u64, values=st.lists(finite, min_size=1, max_size=8))
def test_sample_round_trip(step, values):
    m = VectorMessage(Kind.SAMPLE, 0, step, step, tuple(values))
    assert decode(m.encode(), n=len(values)) == m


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


@given(epoch=st.integers(1, 2**63 - 1), steps=u64,
       h=st.floats(1e-9, 1e3), ts=st.floats(1e-3, 1e3), w=st.floats(1e-6, 1.0), dg=u64)
def test_start_round_trip(epoch, steps, h, ts, w, dg):
    m = StartMessage(epoch, steps, h, ts, w, dg)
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
    (_vec(n=0, values=[]), {}, "vector length"),
    (_vec(), {"kinds": (Kind.START,)}, "unexpected message kind ETA"),
    (StopMessage(0).encode() + b"x", {}, "STOP message must be 4 bytes"),
    (bytes([MAGIC, VERSION, 4, 7]), {}, "stop reason"),
    (StartMessage(1, 1, 0.1, 1.0, 1.0, 0).encode()[:-1], {}, "START message must be"),
])
def test_decode_rejects(data, kw, match):
    with pytest.raises(MessageError, match=match):
        decode(data, **kw)


def test_start_validates_fields():
    with pytest.raises(MessageError, match="window"):
        StartMessage(1, 1, 0.1, 1.0, 1.5, 0)
    with pytest.raises(MessageError, match="time_scale"):
        StartMessage(1, 1, 0.1, 0.0, 1.0, 0)
    with pytest.raises(MessageError, match="epoch"):
        StartMessage(0, 1, 0.1, 1.0, 1.0, 0)
    assert StartMessage(1, 1, 0.002, 5.0, 1.0, 0).period_ns == pytest.approx(1e7)


def test_message_error_is_value_error():
    assert issubclass(MessageError, ValueError)
