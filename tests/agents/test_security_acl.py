"""The access rules of a secured run (``protocol/wire/acl.py``), and the Zenoh 1.10.2 facts they
rest on, probed on loopback with real sessions and mutual TLS.

Facts (each a test below): a message passes when an allow rule's key expression includes its
key and no deny rule's does (deny wins, also over a narrower allow and under a default
"allow"); an allow rule on one concrete key does not admit a wildcard subscription; the node
that accepts a TLS connection and the one that made it both know the other's certificate
common name; a user/password client does not know its router's name.
"""

from __future__ import annotations

import json
import time

import pytest
import zenoh
from securekit import free_port

from etswarm.agents.transport import credentials as creds
from etswarm.agents.transport.zenoh_config import make_config
from etswarm.protocol.wire.acl import (
    READ_MESSAGES,
    access_control,
    agent_identity,
    grants,
    identities,
    parse_identity,
)
from etswarm.protocol.wire.keys import KINDS, key, key_matches

RUN, N = "acl-t", 4
P = f"etswarm/{RUN}"


# -- the table, as pure data ----------------------------------------------------------------------
def _every_key(run_id: str, N: int) -> list[str]:
    out = []
    for kind in KINDS:
        for who in [None, "runner", *range(N + 2)]:
            try:
                out.append(key(run_id, kind, who))
            except ValueError:
                continue
    return sorted(set(out))


def decide(acl: dict, subject: str, flow: str, message: str, k: str) -> bool:
    """Zenoh's decision as measured below: deny if a deny rule includes the key, else allow if
    an allow rule does, else the default."""
    rules = {r["id"]: r for r in acl["rules"]}
    mine = [rules[rid] for pol in acl["policies"] if subject in pol["subjects"]
            for rid in pol["rules"]]
    hits = [r for r in mine if flow in r["flows"] and message in r["messages"]
            and any(key_matches(e, k) for e in r["key_exprs"])]
    if any(r["permission"] == "deny" for r in hits):
        return False
    return bool(hits) or acl["default_permission"] == "allow"


@pytest.mark.parametrize("auth", ["mtls", "usrpwd"])
def test_each_identity_sends_only_on_its_own_keys(auth):
    acl = access_control(RUN, N, auth=auth)
    assert acl["enabled"] and acl["default_permission"] == "deny"
    field = "cert_common_names" if auth == "mtls" else "usernames"
    assert {s["id"]: s[field] for s in acl["subjects"]} == {w: [w] for w in identities(N)}
    table = grants(RUN, N)
    for who in identities(N):
        for message in ("put", "delete", "liveliness_token", "declare_queryable", "reply"):
            allowed = {k for k in _every_key(RUN, N) if decide(acl, who, "ingress", message, k)}
            assert allowed == set(table[who].get(message, [])), (who, message)
        for message in READ_MESSAGES:          # everyone of the run may read all of it
            assert decide(acl, who, "ingress", message, f"{P}/obs/*/eta")
        assert not decide(acl, who, "ingress", "put", "etswarm/other-run/ctl")
        assert decide(acl, who, "egress", "put", f"{P}/obs/1/eta")
    assert table["agent-2"]["put"] == [f"{P}/obs/2/eta", f"{P}/telemetry/2"]
    assert table["agent-0"]["put"] == [f"{P}/obs/0/v", f"{P}/telemetry/0"]
    assert table["runner"]["put"] == [f"{P}/ctl"]
    assert table["watcher"] == {}
    assert not decide(acl, "stranger", "ingress", "declare_subscriber", f"{P}/ctl")


def test_behind_router_accepts_the_run_from_the_router_only():
    acl = access_control(RUN, N, auth="mtls", behind_router=True)
    assert decide(acl, "runner", "ingress", "put", f"{P}/obs/2/eta")
    assert not decide(acl, "agent-2", "ingress", "put", f"{P}/obs/2/eta")
    assert not decide(acl, "runner", "ingress", "put", "etswarm/other/ctl")


def test_identities():
    assert identities(2) == ["runner", "agent-0", "agent-1", "agent-2", "watcher"]
    assert [parse_identity(x) for x in identities(2)] == ["runner", 0, 1, 2, "watcher"]
    for bad in ("agent-", "agent-01", "agent-x", "root", "agent--1"):
        with pytest.raises(ValueError, match="not an etswarm identity"):
            parse_identity(bad)
    with pytest.raises(ValueError):
        agent_identity(-1)
    with pytest.raises(ValueError, match="usrpwd or mtls"):
        access_control(RUN, N, auth="kerberos")


# -- the Zenoh facts, probed ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def ids(tmp_path_factory) -> dict[str, creds.Credentials]:
    d = tmp_path_factory.mktemp("acl") / "secure"
    return {w: creds.load(p) for w, p in creds.generate(d, RUN, N, "mtls").items()}


def _rule(rid, perm, messages, keys, flows=("ingress",)):
    return {"id": rid, "permission": perm, "flows": list(flows), "messages": list(messages),
            "key_exprs": list(keys)}


EGRESS = _rule("egress", "allow", ["put", "declare_subscriber"], ["**"], flows=("egress",))
SUBSCRIBE = _rule("sub", "allow", ["declare_subscriber"], ["**"])


def _acl(default, rules, cn="agent-1"):
    return {"enabled": True, "default_permission": default, "rules": rules,
            "subjects": [{"id": "s", "cert_common_names": [cn]}],
            "policies": [{"rules": [r["id"] for r in rules], "subjects": ["s"]}]}


def _config(cred, *, listen=(), connect=(), acl=None):
    """The run's TLS set-up (make_config), with the probe's own rules (or none) instead of the
    run's."""
    conf = make_config(listen=list(listen), connect=list(connect), credentials=cred)
    conf.insert_json5("access_control", json.dumps(acl or {"enabled": False}))
    return conf


def _deliver(listener_conf_of, connector_conf_of, publisher: str, keys: list[str],
             sub_expr: str = f"{P}/**") -> set[str]:
    """Open a listener and a connector, subscribe on the other side of ``publisher``, put each
    key 3 times; the keys that arrived."""
    ep = f"tls/127.0.0.1:{free_port()}"
    got: list[str] = []
    with zenoh.open(listener_conf_of(ep)) as lst, zenoh.open(connector_conf_of(ep)) as con:
        deadline = time.monotonic() + 5
        while not list(con.info.peers_zid()) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert list(con.info.peers_zid()), "no TLS link"
        pub, sub = (con, lst) if publisher == "connector" else (lst, con)
        s = sub.declare_subscriber(sub_expr, lambda smp: got.append(str(smp.key_expr)))
        time.sleep(0.3)
        for _ in range(3):
            for k in keys:
                pub.put(k, b"x")
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline and len(got) < 3 * len(keys):
            time.sleep(0.02)
        time.sleep(0.1)
        s.undeclare()
    return set(got)


KEYS = [f"{P}/obs/1/eta", f"{P}/obs/2/eta", f"{P}/ctl"]


def _probe(ids, acl, *, acl_at="listener", publisher="connector", listener="runner",
           connector="agent-1", sub_expr=f"{P}/**", keys=KEYS):
    def lst(ep):
        return _config(ids[listener], listen=[ep], acl=acl if acl_at == "listener" else None)

    def con(ep):
        return _config(ids[connector], connect=[ep], acl=acl if acl_at == "connector" else None)

    return _deliver(lst, con, publisher, keys, sub_expr)


@pytest.mark.swarm
def test_default_deny_lets_through_what_an_allow_rule_includes(ids):
    acl = _acl("deny", [EGRESS, SUBSCRIBE, _rule("p", "allow", ["put"], [f"{P}/obs/1/eta"])])
    assert _probe(ids, acl) == {f"{P}/obs/1/eta"}


@pytest.mark.swarm
def test_deny_wins_over_a_wider_allow(ids):
    acl = _acl("deny", [EGRESS, SUBSCRIBE, _rule("all", "allow", ["put"], [f"{P}/**"]),
                        _rule("no", "deny", ["put"], [f"{P}/ctl"])])
    assert _probe(ids, acl) == {f"{P}/obs/1/eta", f"{P}/obs/2/eta"}


@pytest.mark.swarm
def test_deny_wins_over_a_narrower_allow_and_the_default(ids):
    acl = _acl("deny", [EGRESS, SUBSCRIBE, _rule("one", "allow", ["put"], [f"{P}/obs/1/eta"]),
                        _rule("no", "deny", ["put"], [f"{P}/obs/*/eta"])])
    assert _probe(ids, acl) == set()
    acl = _acl("allow", [_rule("no", "deny", ["put"], [f"{P}/ctl"]),
                         _rule("yes", "allow", ["put"], [f"{P}/ctl"])])
    assert _probe(ids, acl) == {f"{P}/obs/1/eta", f"{P}/obs/2/eta"}


@pytest.mark.swarm
def test_an_allow_on_one_key_does_not_admit_a_wildcard_subscription(ids):
    one = _acl("deny", [_rule("egress", "allow", ["put"], ["**"], flows=("egress",)),
                        _rule("sub1", "allow", ["declare_subscriber"], [f"{P}/obs/1/eta"])],
               cn="runner")
    # agent-1 listens with the rules and publishes; the runner subscribes through them
    kw = {"acl_at": "listener", "publisher": "listener", "listener": "agent-1",
          "connector": "runner", "keys": [f"{P}/obs/1/eta"]}
    assert _probe(ids, one, sub_expr=f"{P}/obs/*/eta", **kw) == set()
    assert _probe(ids, one, sub_expr=f"{P}/obs/1/eta", **kw) == {f"{P}/obs/1/eta"}


@pytest.mark.swarm
def test_the_connecting_side_knows_the_listener_by_its_common_name(ids):
    acl = _acl("deny", [EGRESS, SUBSCRIBE, _rule("p", "allow", ["put"], [f"{P}/obs/1/eta"])])
    # the rules sit on the runner, which connects; agent-1 listens and publishes
    assert _probe(ids, acl, acl_at="connector", publisher="listener", listener="agent-1",
                  connector="runner") == {f"{P}/obs/1/eta"}


@pytest.mark.swarm
def test_the_runs_rules_end_to_end(ids):
    """Two nodes with the run's own rules (make_config): agent-3 may put its key, not agent
    2's nor ctl; the runner may put ctl."""
    keys = [f"{P}/obs/3/eta", f"{P}/obs/2/eta", f"{P}/ctl", f"{P}/telemetry/3"]

    got = _deliver(lambda ep: make_config(listen=[ep], credentials=ids["runner"]),
                   lambda ep: make_config(listen=[], connect=[ep], credentials=ids["agent-3"]),
                   "connector", keys)
    assert got == {f"{P}/obs/3/eta", f"{P}/telemetry/3"}
    got = _deliver(lambda ep: make_config(listen=[ep], credentials=ids["agent-4"]),
                   lambda ep: make_config(listen=[], connect=[ep], credentials=ids["runner"]),
                   "connector", keys)
    assert got == {f"{P}/ctl"}


@pytest.mark.swarm
def test_a_packed_host_sends_only_for_its_own_agents(tmp_path):
    """A packed host's identity (host-<ids>) may put exactly its agents' keys: host-3-4 not
    agent 2's (another host's), nor ctl; every node knows the hosts from the credentials."""
    files = creds.generate(tmp_path / "s", RUN, N, "mtls", packs=[(0, 1, 2), (3, 4)])
    c = {w: creds.load(p) for w, p in files.items()}
    assert c["runner"].hosts == ((0, 1, 2), (3, 4)) and "host-0-2" in c
    table = grants(RUN, N, [(3, 4)])["host-3-4"]
    assert set(table["put"]) == set(grants(RUN, N)["agent-3"]["put"]) | set(
        grants(RUN, N)["agent-4"]["put"])
    keys = [f"{P}/obs/3/eta", f"{P}/obs/4/eta", f"{P}/telemetry/4", f"{P}/obs/2/eta",
            f"{P}/telemetry/2", f"{P}/ctl"]
    got = _deliver(lambda ep: make_config(listen=[ep], credentials=c["runner"]),
                   lambda ep: make_config(listen=[], connect=[ep], credentials=c["host-3-4"]),
                   "connector", keys)
    assert got == {f"{P}/obs/3/eta", f"{P}/obs/4/eta", f"{P}/telemetry/4"}
    got = _deliver(lambda ep: make_config(listen=[ep], credentials=c["host-0-2"]),
                   lambda ep: make_config(listen=[], connect=[ep], credentials=c["host-3-4"]),
                   "connector", keys)
    assert got == {f"{P}/obs/3/eta", f"{P}/obs/4/eta", f"{P}/telemetry/4"}


@pytest.mark.swarm
def test_a_usrpwd_client_cannot_tell_its_router(tmp_path):
    """Why make_config gives a usrpwd client no rules: with them it would accept nothing."""
    files = creds.generate(tmp_path / "u", RUN, N, "usrpwd")
    c = {w: creds.load(p) for w, p in files.items()}
    ep = f"tcp/127.0.0.1:{free_port()}"
    got: list[str] = []
    ruled = make_config(listen=[], connect=[ep], mode="client", credentials=c["agent-2"])
    ruled.insert_json5("access_control", json.dumps(
        access_control(RUN, N, auth="usrpwd", behind_router=True)))
    with zenoh.open(make_config(listen=[ep], mode="router", credentials=c["runner"])) as r, \
            zenoh.open(ruled) as client:
        client.declare_subscriber(f"{P}/**", lambda s: got.append(str(s.key_expr)))
        time.sleep(0.3)
        for _ in range(3):
            r.put(f"{P}/ctl", b"x")
        time.sleep(0.3)
    assert got == []
