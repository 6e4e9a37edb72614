"""The one function that builds every Zenoh configuration (agents, runner, tests, benchmarks).

A swarm is a peer mesh: every session listens on an explicit endpoint and connects to the
runner's rendezvous endpoint; gossip then links the peers directly (``/work/shared/ZENOH_NOTES``:
peers that do not listen get nothing from each other). Multicast scouting is OFF unless asked
for (``multicast=True``, optionally on one interface): explicit endpoints are the default on a
LAN as on localhost.

Of two peers that learn of each other (by gossip or multicast), only the one with the greater
Zenoh id dials the other (:data:`AUTOCONNECT_STRATEGY`). Zenoh's default, both dial, opens two
links at once whenever a peer joins a mesh; the default transport closes the redundant one, but
the lowlatency transport (``transport/unicast/lowlatency``, one link per peer) then reads one
link's bytes as garbage (``Rx task finished with result Err(Batch len is invalid. Received 196610
but negotiated max len is 49152)``), drops the transport of that pair, and gossip never dials
again: the two agents never see each other's liveliness (nor data) and the run stays "joined
but not ready". Measured here with 5 peers and a rendezvous: 14 of 40 lowlatency meshes lost a
pair with both dialling, 0 of 40 with one (``tests/agents/test_zenoh_mesh.py``).

A secured session (``credentials``, see :mod:`.credentials` and ``docs/security.md``) adds
Zenoh's own mechanisms:

* ``mtls``: every ``tcp/`` endpoint becomes ``tls/``; the run's CA, this identity's certificate
  and key go inline (``transport/link/tls/*_base64``), ``enable_mtls`` (both sides must set it),
  ``verify_name_on_connect`` off: identity is the certificate's common name, checked by the
  access rules, not the host name;
* ``usrpwd``: ``transport/auth/usrpwd/{user, password}``, and the ``dictionary_file`` on the
  node that accepts connections (the runner);
* ``access_control``: the run's rules (:func:`etswarm.protocol.wire.acl.access_control`), default
  deny — except on a ``usrpwd`` client, which cannot tell its router's name (user/password
  authenticates the connecting side only); its router enforces the rules for it.
"""

from __future__ import annotations

import base64
import json
from collections.abc import Sequence
from typing import TYPE_CHECKING

import zenoh

from etswarm.protocol.wire.acl import access_control

if TYPE_CHECKING:
    from etswarm.agents.transport.credentials import Credentials

__all__ = ["LOOPBACK_ANY_PORT", "RUN_LEASE_MS", "AUTOCONNECT_STRATEGY", "RUNTIME_WORKERS",
           "make_config", "secure_endpoint"]

#: listen on loopback, any free port (the default for agents of a localhost run)
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
#: the link lease of a run's sessions (ms): a frozen process is taken for dead after this long
#: without keep-alives (4 per lease), so the runner notices a dead agent within a second; a
#: killed process closes its links at once (Zenoh's default lease is 10 s)
RUN_LEASE_MS = 800
#: of two peers that discover each other, only the one with the greater Zenoh id connects (one
#: link per pair, never two opened at once: see the module docstring); peers always connect to a
#: router they discover
AUTOCONNECT_STRATEGY = '{ peer: { to_router: "always", to_peer: "greater-zid" } }'
#: how long a client's ``open()`` keeps trying to reach its router (Zenoh's default for a
#: client is one attempt): 200 agent clients dialling one router at once on a loaded 2-core
#: machine saw 12 handshakes fail ("Unable to connect to any of [...]") and the run refused
CLIENT_CONNECT_MS = 10_000
#: the pause between a client's attempts, doubling from 100 ms up to 1 s
CLIENT_RETRY = "{ period_init_ms: 100, period_max_ms: 1000, period_increase_factor: 2 }"
_TLS = "transport/link/tls/"
#: Zenoh's runtime pools (the ``ZENOH_RUNTIME`` variable, in RON) that avoid a rare hang: two
#: workers for ``app`` and ``net`` (Zenoh's default is one). With one, a declaration can hang
#: for good while links are being opened: the worker that holds the routing lock parks in
#: ``block_in_place`` and its pool has no second worker to drive what it waits for
#: (eclipse-zenoh/zenoh-c#1308, zenoh#2581; upstream measured 8 hangs in 9 sweeps with one
#: worker, 0 in 7 with two). etswarm does not set it: measured here, the second workers cost
#: real time (Example 3 at 1 ms per step, 4 interleaved pairs: deadline misses 3.4-10.7 % with
#: one, 7.1-22.2 % with two, tick jitter p99 worse in all four), while the hang is rare (about
#: one mesh in 60 under heavy load) and never silent (the agent never becomes ready and the
#: runner names it). Set ``ZENOH_RUNTIME`` to this in the environment to trade the one for the
#: other; the test suite does (``tests/conftest.py``). ``docs/swarm.md``, "A rarer hang".
RUNTIME_WORKERS = "(app: (worker_threads: 2), net: (worker_threads: 2))"


def secure_endpoint(endpoint: str, kind: str | None) -> str:
    """``endpoint`` as a session with ``kind`` of security uses it: ``tcp/`` -> ``tls/`` for
    ``mtls``, unchanged otherwise."""
    if kind == "mtls" and endpoint.startswith("tcp/"):
        return "tls/" + endpoint[len("tcp/"):]
    return endpoint


def _b64(pem: bytes | None) -> str:
    assert pem is not None
    return json.dumps(base64.b64encode(pem).decode())


def _secure(conf: zenoh.Config, cred: Credentials, mode: str) -> None:
    if cred.kind == "mtls":
        conf.insert_json5(_TLS + "root_ca_certificate_base64", _b64(cred.ca_pem))
        for side in ("listen", "connect"):
            conf.insert_json5(_TLS + f"{side}_private_key_base64", _b64(cred.key_pem))
            conf.insert_json5(_TLS + f"{side}_certificate_base64", _b64(cred.cert_pem))
        conf.insert_json5(_TLS + "enable_mtls", "true")
        conf.insert_json5(_TLS + "verify_name_on_connect", "false")
    elif cred.kind == "usrpwd":
        conf.insert_json5("transport/auth/usrpwd/user", json.dumps(cred.user))
        conf.insert_json5("transport/auth/usrpwd/password", json.dumps(cred.password))
        if cred.dictionary is not None:
            conf.insert_json5("transport/auth/usrpwd/dictionary_file",
                              json.dumps(str(cred.dictionary)))
    else:
        raise ValueError(f"credentials kind must be mtls or usrpwd, got {cred.kind!r}")
    behind_router = mode == "client"
    if cred.kind == "usrpwd" and behind_router:
        return
    conf.insert_json5("access_control", json.dumps(access_control(
        cred.run_id, cred.followers, auth=cred.kind, behind_router=behind_router,
        hosts=cred.hosts)))


def make_config(*, listen: Sequence[str] = (LOOPBACK_ANY_PORT,), connect: Sequence[str] = (),
                mode: str = "peer", multicast: bool = False,
                multicast_interface: str | None = None,
                lowlatency: bool = False, lease_ms: int | None = RUN_LEASE_MS,
                credentials: Credentials | None = None,
                keep_dialling: bool = False) -> zenoh.Config:
    """Return a :class:`zenoh.Config` for one swarm session.

    ``listen``/``connect``: Zenoh endpoints such as ``tcp/127.0.0.1:7447``; ``mode``: ``peer``
    (default), ``router`` or ``client``; ``multicast``: enable multicast scouting (off by
    default; ``multicast_interface`` pins it, e.g. ``"lo"`` or ``"eth0"``); ``lowlatency``: the
    ``transport/unicast/lowlatency`` transport (which needs QoS off); ``lease_ms``: the link
    lease this session announces (``None``: Zenoh's default); ``credentials``: a secured
    session (module docstring), its identity and run from the credentials; ``keep_dialling``:
    a client's ``open()`` keeps trying to reach its router for :data:`CLIENT_CONNECT_MS`
    (an agent starting with hundreds of others; a watcher or a stranger with wrong credentials
    is refused at the first attempt, as Zenoh does by default).

    Raises ``ValueError`` for an unknown mode; Zenoh raises ``ZError`` for a bad endpoint.
    """
    if mode not in ("peer", "router", "client"):
        raise ValueError(f"zenoh mode must be peer, router or client, got {mode!r}")
    kind = credentials.kind if credentials is not None else None
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("listen/endpoints",
                      json.dumps([secure_endpoint(e, kind) for e in listen]))
    conf.insert_json5("connect/endpoints",
                      json.dumps([secure_endpoint(e, kind) for e in connect]))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(multicast)))
    for scouting in ("gossip", "multicast"):
        conf.insert_json5(f"scouting/{scouting}/autoconnect_strategy", AUTOCONNECT_STRATEGY)
    if keep_dialling and mode == "client" and connect:
        conf.insert_json5("connect/timeout_ms",
                          f"{{ router: -1, peer: -1, client: {CLIENT_CONNECT_MS} }}")
        conf.insert_json5("connect/retry", CLIENT_RETRY)
    if multicast and multicast_interface:
        conf.insert_json5("scouting/multicast/interface", json.dumps(multicast_interface))
    if lease_ms is not None:
        conf.insert_json5("transport/link/tx/lease", json.dumps(int(lease_ms)))
        conf.insert_json5("transport/link/tx/keep_alive", "4")
    if lowlatency:
        conf.insert_json5("transport/unicast/qos/enabled", "false")
        conf.insert_json5("transport/unicast/lowlatency", "true")
    if credentials is not None:
        _secure(conf, credentials, mode)
    return conf
