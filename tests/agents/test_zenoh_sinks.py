"""ZenohTransport's sinks over real Zenoh on loopback, on both transports: on the lowlatency
transport they run on Zenoh's own thread (``direct``), otherwise on a callback thread; either
way every publication arrives once, in order, with its attachment, and the sessions close."""

from __future__ import annotations

import threading
import time

import pytest

from etswarm.agents.runner.swarm import free_tcp_port
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.agents.transport.zenoh_session import ZenohTransport, lowlatency_of
from etswarm.protocol.wire.messages import decode_send_time, encode_send_time

#: every test here starts processes or real Zenoh sessions
pytestmark = pytest.mark.swarm

COUNT = 200


@pytest.mark.parametrize("lowlatency", [False, True])
def test_sinks_get_every_publication_in_order(lowlatency: bool) -> None:
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    rx = ZenohTransport.open(make_config(listen=[ep], lowlatency=lowlatency))
    tx = None
    try:
        assert rx.direct == lowlatency == lowlatency_of(make_config(lowlatency=lowlatency))
        got: list[tuple[bytes, int, bool]] = []
        done = threading.Event()

        def sink(payload: bytes, attachment: bytes | None, recv_ns: int) -> None:
            # a thread Python did not start (Zenoh's own) shows up as a dummy thread
            foreign = isinstance(threading.current_thread(), threading._DummyThread)
            got.append((payload, decode_send_time(attachment), foreign))
            if len(got) == COUNT:
                done.set()

        rx.subscribe("t/eta", sink)
        tx = ZenohTransport.open(make_config(listen=["tcp/127.0.0.1:0"], connect=[ep],
                                             lowlatency=lowlatency))
        pub = tx.publisher("t/eta", realtime=True)
        deadline = time.monotonic() + 20
        while not tx.session.declare_publisher("t/eta").matching_status.matching:
            assert time.monotonic() < deadline, "no route to the subscriber"
            time.sleep(0.02)
        for i in range(COUNT):
            pub.put(i.to_bytes(4, "little"), encode_send_time(1000 + i))
        assert done.wait(20), f"{len(got)} of {COUNT} arrived"
        assert [int.from_bytes(p, "little") for p, _, _ in got] == list(range(COUNT))
        assert [s for _, s, _ in got] == [1000 + i for i in range(COUNT)]
        assert {f for _, _, f in got} == {lowlatency}     # direct: on Zenoh's thread
    finally:
        for t in (tx, rx):
            if t is not None:
                t.close()
