"""The decoder's fast path accepts exactly what the full checks accept, and names no reason
of its own: on valid messages and on every kind of damage, ``decode`` (fast path first) and
the checks alone give the same message or the same reject reason."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest

from etswarm.protocol.observer import Broadcast
from etswarm.protocol.wire.messages import (
    Kind,
    MessageError,
    VectorMessage,
    _decode_checked,
    decode,
)

KINDS = [None, (Kind.ETA, Kind.SAMPLE), (Kind.ETA,), (Kind.SAMPLE,), (Kind.TELEMETRY,)]


def _outcome(fn, buf, **kw):
    try:
        return ("ok", fn(buf, **kw))
    except MessageError as exc:
        return ("refused", exc.reason)


def _damaged(rng: np.random.Generator, n: int) -> list[bytes]:
    """Valid messages of dimension n and damaged ones (every field, every special value)."""
    out = []
    for _ in range(300):
        kind = Kind.ETA if rng.random() < 0.6 else Kind.SAMPLE
        sender = int(rng.integers(1, 9)) if kind == Kind.ETA else 0
        step = int(rng.integers(0, 2**40))
        index = step if kind == Kind.SAMPLE else int(rng.integers(0, step + 1))
        vals = tuple(float(x) for x in rng.standard_normal(n) * 10.0 ** rng.integers(-3, 160))
        good = struct.pack(f"<BBBHQQH{n}d", 0xE7, 3, int(kind), sender, step, index, n, *vals)
        out.append(good)
        b = bytearray(good)
        pos = int(rng.integers(0, len(b)))
        b[pos] = int(rng.integers(0, 256))
        out.append(bytes(b))
        for x in (math.nan, math.inf, -math.inf, 1e150, -1e150, 1.0000001e150, -0.0):
            v = list(vals)
            v[int(rng.integers(0, n))] = x
            out.append(struct.pack(f"<BBBHQQH{n}d", 0xE7, 3, int(kind), sender, step, index,
                                   n, *v))
        for fields in ((1, 0, step, index), (2, 3, step, step), (2, 0, step, step + 1),
                       (7, sender, step, index), (3, sender, step, index)):
            out.append(struct.pack(f"<BBBHQQH{n}d", 0xE7, 3, *fields, n, *vals))
        out.append(struct.pack(f"<BBBHQQH{n}d", 0xE7, 2, int(kind), sender, step, index, n,
                               *vals))
        out.append(good[:-1])
    return out


@pytest.mark.parametrize("n", [1, 2, 4])
def test_fast_path_agrees_with_the_full_checks(n: int) -> None:
    rng = np.random.default_rng(n)
    for buf in _damaged(rng, n):
        for kinds in KINDS:
            for max_sender in (None, 4):
                for mag in (1e150, 10.0):
                    kw = dict(n=n, max_sender=max_sender, kinds=kinds, max_magnitude=mag)
                    fast = _outcome(decode, buf, **kw)
                    full = _outcome(lambda b, **k: _decode_checked(b, **k), buf, **kw)
                    assert fast == full, (buf.hex(), kw)
                    if fast[0] == "ok":
                        assert fast[1].encode() == buf


def test_constructor_fast_checks_agree() -> None:
    ok = VectorMessage(Kind.ETA, 3, 10, 2, (1.0, -2.0))
    assert ok == VectorMessage.from_broadcast(Broadcast(3, 10, 2, np.array([1.0, -2.0])))
    for bad, reason in (((Kind.ETA, 0, 1, 1, (1.0,)), "sender_range"),
                        ((Kind.SAMPLE, 1, 1, 1, (1.0,)), "sender_range"),
                        ((Kind.SAMPLE, 0, 2, 1, (1.0,)), "order"),
                        ((Kind.ETA, 1, -1, 0, (1.0,)), "field"),
                        ((Kind.ETA, 1, 2**64, 0, (1.0,)), "field"),
                        ((Kind.ETA, 1, 1, 0, ()), "dimension"),
                        ((Kind.ETA, 1, 1, 0, (math.nan,)), "non_finite"),
                        ((Kind.ETA, 1, 1, 0, (1e308, 1e308)), None)):   # sum overflows: valid
        if reason is None:
            VectorMessage(*bad)
            continue
        with pytest.raises(MessageError) as exc:
            VectorMessage(*bad)
        assert exc.value.reason == reason
