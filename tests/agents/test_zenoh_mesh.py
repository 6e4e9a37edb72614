"""A swarm's Zenoh mesh forms completely, also on the lowlatency transport (issue 12).

Before ``make_config`` set ``autoconnect_strategy`` (``greater-zid``), both peers of a pair
that learnt of each other by gossip dialled at once; on the lowlatency transport that lost the
pair's link for good in about one mesh of three (5 peers), and a run stayed "joined but not
ready" (the root cause: :mod:`etswarm.agents.transport.zenoh_config`). These meshes are the
agents' own readiness wait over real Zenoh (``tests/kits/meshkit.py``); ``benchmarks/
stress_ready.py`` runs whole swarms 100 times in a row.
"""

from __future__ import annotations

import time

import pytest
from meshkit import form_mesh

from etswarm.agents.transport.zenoh_config import RUNTIME_WORKERS

pytestmark = pytest.mark.swarm

#: peers per mesh; a mesh of 6 peers and the rendezvous has 21 pairs, each opened by gossip
PEERS = 6
#: meshes per transport: before the fix the lowlatency loop failed in the first 1-3 of them
ROUNDS = 8


@pytest.mark.parametrize("lowlatency", [True, False], ids=["lowlatency", "default"])
def test_every_peer_sees_every_other_in_every_mesh(lowlatency):
    """A peer stuck inside ``declare_token`` fails the test as :class:`DeclareHangError`, with
    its stacks: Zenoh's deadlock zenoh#2581, not the mesh's formation (seen once in 4 fresh-clone
    runs of this suite in stop 20, with two workers per pool; not fixed here)."""
    t0 = time.monotonic()
    for r in range(ROUNDS):
        missing = form_mesh(PEERS, lowlatency=lowlatency)
        assert missing == {}, (f"mesh {r + 1} of {ROUNDS}: peers that never saw some others' "
                               f"liveliness (peer: whom it missed): {missing}")
    assert time.monotonic() - t0 < ROUNDS * 45     # bounded: each mesh reports or fails


def test_a_client_waits_for_a_router_that_comes_late():
    """A star's agent (a client) keeps dialling its router while it starts: Zenoh's default, one
    attempt, failed 12 of 200 clients that dialled one router at once on a loaded machine."""
    import threading

    from etswarm.agents.runner.swarm import free_tcp_port
    from etswarm.agents.transport.zenoh_config import CLIENT_CONNECT_MS, make_config
    from etswarm.agents.transport.zenoh_session import ZenohTransport

    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    router: list[ZenohTransport] = []
    late = threading.Timer(1.0, lambda: router.append(
        ZenohTransport.open(make_config(listen=[endpoint], mode="router"))))
    late.start()
    t0 = time.monotonic()
    client = ZenohTransport.open(make_config(listen=[], connect=[endpoint], mode="client",
                                             keep_dialling=True))
    try:
        waited = time.monotonic() - t0
        assert 0.8 < waited < CLIENT_CONNECT_MS / 1000, waited
        assert client.links() == 1
    finally:
        late.join()
        client.close()
        for r in router:
            r.close()


_THREADS = """
import collections, os, time
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.agents.transport.zenoh_session import ZenohTransport
t = ZenohTransport.open(make_config())
# a pool starts its workers when first used, and a new thread takes its name only once it runs:
# count until both pools are there and the counts held for 5 looks in a row (at most 5 s)
seen, same = None, 0
for _ in range(100):
    names = collections.Counter(open(f"/proc/self/task/{n}/comm").read().strip().rsplit("-", 1)[0]
                                for n in os.listdir("/proc/self/task"))
    now = (names["app"], names["net"])
    same = same + 1 if now == seen and all(now) else 0
    seen = now
    if same == 5:
        break
    time.sleep(0.05)
t.close()
print(*seen)
"""


@pytest.mark.parametrize("preset, expected", [(None, "1 1"), (RUNTIME_WORKERS, "2 2"),
                                               ("(app: (worker_threads: 3))", "3 1")],
                         ids=["zenoh's default", "RUNTIME_WORKERS", "the user's"])
def test_the_zenoh_runtime_pools_are_the_users_choice(preset, expected):
    """etswarm leaves Zenoh's runtime pools as they are (one ``app`` and one ``net`` worker), and
    a ``ZENOH_RUNTIME`` in the environment holds for a session it opens: RUNTIME_WORKERS
    (which the suite sets for itself, ``tests/conftest.py``) or any other, counted by a fresh
    process's thread names."""
    import os
    import subprocess
    import sys
    env = {k: v for k, v in os.environ.items() if k != "ZENOH_RUNTIME"}
    if preset is not None:
        env["ZENOH_RUNTIME"] = preset
    out = subprocess.run([sys.executable, "-c", _THREADS], env=env, capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split("\n")[-2] == expected

