"""Who may do what in a secured run: its identities and its Zenoh access-control rules.

A secured run (``etswarm run --secure``) knows exactly these identities, each authenticated by
Zenoh (a user name with ``usrpwd``, a certificate common name with ``mtls``)::

    runner       the run's runner (and rendezvous)
    agent-<i>    the leader (i = 0) and the followers (i = 1..N)
    host-<ids>   a packed host running the agents <ids> in one process (e.g. ``host-0-25``,
                 ``host-11-20,40``; :func:`host_identity`), when the run has packed hosts
    watcher      a passive watcher (``etswarm watch``, the dashboard of ``etswarm run``)

Every node of the run enforces the same table on what it RECEIVES (Zenoh ``ingress``), with
``default_permission: "deny"`` (``P = etswarm/<run>``, see :mod:`.keys`):

=============  ==========================================================================
who            may send (besides reading: subscribe, query, watch liveliness on ``P/**``)
=============  ==========================================================================
runner         put ``P/ctl``; token ``P/alive/runner``; serve ``P/plan``, ``P/start``,
               ``P/runner``
agent-0        put ``P/obs/0/v``, ``P/telemetry/0``; tokens ``P/alive/0``, ``P/ready/0``;
               serve ``P/trace/0``, ``P/status/0``
agent-i        put ``P/obs/i/eta``, ``P/telemetry/i``; tokens ``P/alive/i``, ``P/ready/i``;
               serve ``P/trace/i``, ``P/status/i``
host-<ids>     exactly what agent-i may, for each i of <ids> (the union; no other key)
watcher        nothing (read only)
=============  ==========================================================================

Anything else — another agent's key, ``ctl`` from anyone but the runner, any key outside the
run, a ``delete`` — is dropped silently by the receiving node. What a node sends (``egress``)
is allowed on ``P/**`` to every identity of the run. Zenoh lets a message through when some
allow rule's key expression *includes* the message's (so a subscription to ``P/obs/*/eta`` is
covered by ``P/**``), and a matching deny rule would win over any allow (verified on 1.10.2:
``tests/agents/test_security_acl.py``); this table uses allow rules only.

A star run (the runner a Zenoh router, the agents its clients) is enforced by the router, which
forwards between the clients: a client's only link is to the router, from which it accepts
everything of the run (:func:`access_control` with ``behind_router=True``).

Pure data: no Zenoh import, the ``access_control`` section of a Zenoh config as a dict.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

from etswarm.protocol.wire.idranges import check_agent_ids, format_ids, parse_agent_ids
from etswarm.protocol.wire.keys import RUNNER, key

__all__ = ["RUNNER_IDENTITY", "WATCHER_IDENTITY", "ALL_MESSAGES", "READ_MESSAGES",
           "agent_identity", "host_identity", "identities", "parse_identity", "grants",
           "access_control", "SUBJECT_FIELDS"]


RUNNER_IDENTITY = RUNNER
WATCHER_IDENTITY = "watcher"
#: every message kind Zenoh's access control filters (zenoh 1.x)
ALL_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                "liveliness_token", "liveliness_query", "declare_liveliness_subscriber")
#: what every identity of the run may send: the read side of pub/sub, queries, liveliness
READ_MESSAGES = ("declare_subscriber", "query", "liveliness_query",
                 "declare_liveliness_subscriber")
#: how an identity is named in a subject: by the authentication in use
SUBJECT_FIELDS = {"usrpwd": "usernames", "mtls": "cert_common_names"}


def agent_identity(i: int) -> str:
    """``agent-<i>``: the user name and certificate common name of agent ``i``."""
    if isinstance(i, bool) or not isinstance(i, int) or i < 0:
        raise ValueError(f"agent id must be an int >= 0, got {i!r}")
    return f"agent-{i}"


def host_identity(ids: Iterable[int]) -> str:
    """``host-<ids>`` (e.g. ``host-0-25``): the identity of the packed host of agents ``ids``."""
    xs = sorted(set(ids))
    if not xs or any(isinstance(i, bool) or not isinstance(i, int) or i < 0 for i in xs):
        raise ValueError(f"a host runs agent ids >= 0, got {ids!r}")
    return f"host-{format_ids(xs)}"


def identities(N: int, hosts: Iterable[Iterable[int]] = ()) -> list[str]:
    """Every identity of a run of ``N`` followers: runner, agent-0..agent-N, the packed hosts
    (``hosts``: each one's agent ids), watcher."""
    return [RUNNER_IDENTITY, *(agent_identity(i) for i in range(N + 1)),
            *(host_identity(h) for h in hosts), WATCHER_IDENTITY]


def parse_identity(name: str) -> int | str:
    """``"agent-3"`` -> 3; ``"runner"``, ``"watcher"`` and a host's ``"host-<ids>"``
    unchanged; ``ValueError`` otherwise."""
    if name in (RUNNER_IDENTITY, WATCHER_IDENTITY):
        return name
    if name.startswith("host-"):
        try:
            if host_identity(parse_agent_ids(name[5:])) == name:
                return name
        except ValueError:
            pass
    head, _, num = name.partition("-")
    if head == "agent" and num.isdigit() and str(int(num)) == num:
        return int(num)
    raise ValueError(f"not an etswarm identity: {name!r} (runner, agent-<i> or watcher)")


def grants(run_id: str, N: int, hosts: Iterable[Iterable[int]] = ()
           ) -> dict[str, dict[str, list[str]]]:
    """What each identity may SEND beyond reading: identity -> message kind -> key expressions
    (the table of the module docstring; a packed host the union of its agents'; the watcher
    has none)."""
    k = run_id
    out: dict[str, dict[str, list[str]]] = {
        RUNNER_IDENTITY: {"put": [key(k, "ctl")],
                          "liveliness_token": [key(k, "alive", RUNNER)],
                          "declare_queryable": [key(k, "plan"), key(k, "start"),
                                                key(k, "runner")],
                          "reply": [key(k, "plan"), key(k, "start"), key(k, "runner")]}}
    for i in range(N + 1):
        data = key(k, "v") if i == 0 else key(k, "eta", i)
        serve = [key(k, "trace", i), key(k, "status", i)]
        out[agent_identity(i)] = {"put": [data, key(k, "telemetry", i)],
                                  "liveliness_token": [key(k, "alive", i), key(k, "ready", i)],
                                  "declare_queryable": serve, "reply": list(serve)}
    for h in hosts:
        ids = sorted(set(h))
        check_agent_ids(ids, N, field=f"host of agents {format_ids(ids)}")
        union: dict[str, list[str]] = {}
        for i in ids:
            for message, keys in out[agent_identity(i)].items():
                union.setdefault(message, []).extend(keys)
        out[host_identity(ids)] = union
    out[WATCHER_IDENTITY] = {}
    return out


def _rule(rid: str, flows: list[str], messages: list[str] | tuple[str, ...],
          key_exprs: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "flows": flows, "messages": list(messages),
            "key_exprs": key_exprs}


def access_control(run_id: str, N: int, *, auth: str, behind_router: bool = False,
                   hosts: Iterable[Iterable[int]] = ()) -> dict[str, Any]:
    """The ``access_control`` section of every node's Zenoh config in run ``run_id`` of ``N``
    followers; ``auth`` is ``"usrpwd"`` (subjects by user name) or ``"mtls"`` (by certificate
    common name). ``behind_router``: a client of a star run (accepts the run from the router).
    ``hosts``: the run's packed hosts (their agent ids; every node must be given the same)."""
    if auth not in SUBJECT_FIELDS:
        raise ValueError(f"auth must be usrpwd or mtls, got {auth!r}")
    field = SUBJECT_FIELDS[auth]
    everything = f"{key(run_id, 'ctl').rsplit('/', 1)[0]}/**"   # P/**
    egress = _rule("egress", ["egress"], ALL_MESSAGES, [everything])
    if behind_router:
        rules = [egress, _rule("from-router", ["ingress"], ALL_MESSAGES, [everything])]
        subjects = [{"id": RUNNER_IDENTITY, field: [RUNNER_IDENTITY]}]
        policies = [{"rules": ["egress", "from-router"], "subjects": [RUNNER_IDENTITY]}]
    else:
        rules = [egress, _rule("read", ["ingress"], READ_MESSAGES, [everything])]
        subjects, policies = [], []
        for who, table in grants(run_id, N, hosts).items():
            subjects.append({"id": who, field: [who]})
            own = []
            for message, keys in table.items():
                rid = f"{who}:{message}"
                rules.append(_rule(rid, ["ingress"], [message], keys))
                own.append(rid)
            policies.append({"rules": ["egress", "read", *own], "subjects": [who]})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}
