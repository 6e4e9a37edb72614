"""What the inbound filter costs per received message, side by side with decoding alone.

A follower's receive path used to be :func:`~etswarm.protocol.wire.messages.decode` of each payload
(with n and N); now it is :meth:`~etswarm.protocol.wire.inbound.InboundFilter.data` (the same
decode, with the magnitude check, then attachment, sender/key, step and order checks). Both
are timed here interleaved, on the same valid Example 3 event broadcasts (n = 2, 39 bytes), in
rounds (the median of the rounds is reported), plus a refused message (bad magic: the cheapest
reject), and a control message's HMAC-SHA256 verification (once or twice per run). Per-message
costs are in µs of one core; at 1 ms per step an agent receives a few messages per step.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

from etswarm.protocol.wire.control import control_tag
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.messages import (
    Kind,
    StopMessage,
    VectorMessage,
    decode,
    encode_send_time,
)

COUNT = 20_000      # messages per round
ROUNDS = 7


def _messages() -> list[bytes]:
    return [VectorMessage(Kind.ETA, 1, k, k, (0.5 + k * 1e-6, -0.25)).encode()
            for k in range(COUNT)]


def _time(fn: Any, items: list[bytes]) -> float:
    t0 = time.perf_counter()
    for p in items:
        fn(p)
    return (time.perf_counter() - t0) / len(items) * 1e6


def run() -> list[dict[str, Any]]:
    msgs = _messages()
    att = encode_send_time(time.time_ns())
    bad = [b"\x00" + m[1:] for m in msgs]
    key, run_id = bytes(range(32)), "bench"
    stop = StopMessage(0).encode()
    tag = control_tag(key, run_id, stop)
    dec, filt, rej, ctl = [], [], [], []
    for _ in range(ROUNDS):
        dec.append(_time(lambda p: decode(p, n=2, max_sender=4, kinds=(Kind.ETA, Kind.SAMPLE)),
                         msgs))
        f = InboundFilter(n=2, max_sender=4, steps=COUNT, run_id=run_id, control_key=key)
        filt.append(_time(lambda p, f=f: f.data(p, att, 1), msgs))
        assert f.accepted == COUNT and f.counts.total() == 0
        g = InboundFilter(n=2, max_sender=4, steps=COUNT)
        rej.append(_time(lambda p, g=g: g.data(p, att, 1), bad))
        ctl.append(_time(lambda p, f=f: f.control(p, tag), [stop] * (COUNT // 10)))
    d, fl = statistics.median(dec), statistics.median(filt)
    return [
        {"name": "decode alone, valid ETA (n = 2)", "value": d, "unit": "µs/msg"},
        {"name": "decode + inbound filter, valid ETA (n = 2)", "value": fl, "unit": "µs/msg",
         "target": "<= 2x decode alone", "ok": bool(fl <= 2 * d)},
        {"name": "filter overhead over decode alone", "value": fl - d, "unit": "µs/msg"},
        {"name": "filter, refused message (bad magic)", "value": statistics.median(rej),
         "unit": "µs/msg"},
        {"name": "control message: HMAC-SHA256 verify + decode", "value": statistics.median(ctl),
         "unit": "µs/msg"},
    ]


if __name__ == "__main__":
    for r in run():
        print(r)
