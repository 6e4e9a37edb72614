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

pytestmark = pytest.mark.swarm

#: peers per mesh; a mesh of 6 peers and the rendezvous has 21 pairs, each opened by gossip
PEERS = 6
#: meshes per transport: before the fix the lowlatency loop failed in the first 1-3 of them
ROUNDS = 8


@pytest.mark.parametrize("lowlatency", [True, False], ids=["lowlatency", "default"])
def test_every_peer_sees_every_other_in_every_mesh(lowlatency):
    t0 = time.monotonic()
    for r in range(ROUNDS):
        missing = form_mesh(PEERS, lowlatency=lowlatency)
        assert missing == {}, (f"mesh {r + 1} of {ROUNDS}: peers that never saw some others' "
                               f"liveliness (peer: whom it missed): {missing}")
    assert time.monotonic() - t0 < ROUNDS * 45     # bounded: each mesh reports or fails
