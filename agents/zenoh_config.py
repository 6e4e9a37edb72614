"""The one function that builds every Zenoh configuration (agents, runner, tests, benchmarks).

A swarm is a peer mesh: every session listens on an explicit endpoint and connects to the
runner's rendezvous endpoint; gossip then links the peers directly (``/work/shared/ZENOH_NOTES``:
peers that do not listen get nothing from each other). Multicast scouting is OFF unless asked
for (``multicast=True``, optionally on one interface): explicit endpoints are the default on a
LAN as on localhost.
"""

from __future__ import annotations

import json
from collections.abc import Sequence

import zenoh

__all__ = ["LOOPBACK_ANY_PORT", "RUN_LEASE_MS", "make_config"]

#: listen on loopback, any free port (the default for agents of a localhost run)
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
#: the link lease of a run's sessions (ms): a frozen process is taken for dead after this long
#: without keep-alives (4 per lease), so the runner notices a dead agent within a second; a
#: killed process closes its links at once (Zenoh's default lease is 10 s)
RUN_LEASE_MS = 800


def make_config(*, listen: Sequence[str] = (LOOPBACK_ANY_PORT,), connect: Sequence[str] = (),
                mode: str = "peer", multicast: bool = False,
                multicast_interface: str | None = None,
                lowlatency: bool = False, lease_ms: int | None = RUN_LEASE_MS) -> zenoh.Config:
    """Return a :class:`zenoh.Config` for one swarm session.

    ``listen``/``connect``: Zenoh endpoints such as ``tcp/127.0.0.1:7447``; ``mode``: ``peer``
    (default), ``router`` or ``client``; ``multicast``: enable multicast scouting (off by
    default; ``multicast_interface`` pins it, e.g. ``"lo"`` or ``"eth0"``); ``lowlatency``: the
    ``transport/unicast/lowlatency`` transport (which needs QoS off); ``lease_ms``: the link
    lease this session announces (``None``: Zenoh's default).

    Raises ``ValueError`` for an unknown mode; Zenoh raises ``ZError`` for a bad endpoint.
    """
    if mode not in ("peer", "router", "client"):
        raise ValueError(f"zenoh mode must be peer, router or client, got {mode!r}")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast)))
    if multicast and multicast_interface:
        conf.insert_json5("scouting/multicast/interface", json.dumps(multicast_interface))
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    if lowlatency:
        conf.insert_json5("transport/unicast/qos/enabled", "false")
        conf.insert_json5("transport/unicast/lowlatency", "true")
    return conf
