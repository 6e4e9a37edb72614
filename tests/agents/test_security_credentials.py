"""Credentials of a secured run (``agents/transport/credentials.py``): the files and their modes,
the certificates, refusals of bad files, and that secrets never reach a command line."""

from __future__ import annotations

import json
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.x509.oid import NameOID
from swarmkit import ROOT

from etswarm.agents.runner.runner import RunConfig
from etswarm.agents.runner.swarm import _agent_argv
from etswarm.agents.transport import credentials as creds
from etswarm.agents.transport.zenoh_config import make_config, secure_endpoint
from etswarm.protocol.errors import SpecError
from etswarm.protocol.wire.acl import identities

RUN = "cred-t"


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


@pytest.mark.parametrize("kind", ["mtls", "usrpwd"])
def test_files_and_modes(tmp_path, kind):
    d = tmp_path / "secure"
    files = creds.generate(d, RUN, 3, kind)
    assert sorted(files) == sorted(identities(3))
    assert _mode(d) == 0o700
    extra = {"users.txt"} if kind == "usrpwd" else set()
    assert {p.name for p in d.iterdir()} == {f"{w}.json" for w in identities(3)} | extra
    for p in d.iterdir():
        assert _mode(p) == 0o600, p
    for who, path in files.items():
        c = creds.load(path)
        assert (c.kind, c.identity, c.run_id, c.followers) == (kind, who, RUN, 3)
        assert "password" not in repr(c) and "PRIVATE" not in repr(c)


def test_certificates(tmp_path):
    files = creds.generate(tmp_path / "s", RUN, 2, "mtls", hosts=["10.0.0.7", "lab-b"])
    ca = None
    seen_keys = set()
    for who, path in files.items():
        doc = json.loads(path.read_text())
        # one private key per file, the identity's own; the CA's key is in no file
        assert doc["private_key"].count("PRIVATE KEY-----") == 2
        assert doc["private_key"] not in seen_keys
        seen_keys.add(doc["private_key"])
        ca_cert = x509.load_pem_x509_certificate(doc["ca"].encode())
        ca = ca or ca_cert
        assert ca_cert == ca                       # one CA for the run
        cert = x509.load_pem_x509_certificate(doc["certificate"].encode())
        cert.verify_directly_issued_by(ca)
        cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
        assert cn == who
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        assert {str(v) for v in san.get_values_for_type(x509.IPAddress)} >= {"127.0.0.1",
                                                                              "10.0.0.7"}
        assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "lab-b"}
    assert "CA" in ca.subject.rfc4514_string() and RUN in ca.subject.rfc4514_string()
    # another run's CA did not sign these
    other = json.loads(creds.generate(tmp_path / "o", RUN, 2, "mtls")["runner"].read_text())
    other_ca = x509.load_pem_x509_certificate(other["ca"].encode())
    cert = x509.load_pem_x509_certificate(json.loads(files["agent-1"].read_text())
                                          ["certificate"].encode())
    with pytest.raises(Exception):  # noqa: B017 - cryptography raises its own types
        cert.verify_directly_issued_by(other_ca)


def test_usrpwd_dictionary(tmp_path):
    files = creds.generate(tmp_path / "s", RUN, 2, "usrpwd")
    lines = (tmp_path / "s" / "users.txt").read_text().splitlines()
    users = dict(line.split(":", 1) for line in lines)
    assert sorted(users) == sorted(identities(2))
    assert len(set(users.values())) == len(users)          # a password each
    for who, path in files.items():
        c = creds.load(path)
        assert (c.user, c.password) == (who, users[who])
        # only the runner (the one node that accepts connections) has the dictionary
        assert (c.dictionary is not None) == (who == "runner")


def test_load_refuses(tmp_path):
    files = creds.generate(tmp_path / "s", RUN, 2, "mtls")
    p = files["agent-1"]
    with pytest.raises(SpecError, match=r"--credentials: holds the credentials of 'agent-1', "
                                        r"not 'agent-2'"):
        creds.load(p, "agent-2")
    assert creds.load(tmp_path / "s", "agent-2").identity == "agent-2"   # a directory
    with pytest.raises(SpecError, match="is a directory"):
        creds.load(tmp_path / "s")
    with pytest.raises(SpecError, match="cannot read the credentials"):
        creds.load(tmp_path / "nope.json")
    c = creds.load(p)
    with pytest.raises(SpecError, match=r"are for run 'cred-t', not 'other'; pass --run-id"):
        c.check(run_id="other", identity="agent-1")
    with pytest.raises(SpecError, match="a run of 2 followers, the scenario has 4"):
        c.check(run_id=RUN, identity="agent-1", followers=4)
    os.chmod(p, 0o644)
    with pytest.raises(SpecError, match=r"readable by others \(mode 0644\); run: chmod 600"):
        creds.load(p)
    bad = tmp_path / "bad.json"
    for text in ("{", "[]", json.dumps({"format": "x"}),
                 json.dumps({"format": creds.FORMAT, "kind": "mtls"}),
                 json.dumps({"format": creds.FORMAT, "kind": "ssh", "identity": "runner",
                             "run_id": RUN, "followers": 1})):
        creds.write_private(bad, text)
        with pytest.raises(SpecError, match=f"{bad}: --credentials: not an etswarm"):
            creds.load(bad)
    creds.write_private(bad, json.dumps({"format": creds.FORMAT, "kind": "usrpwd",
                                         "identity": "runner", "run_id": RUN,
                                         "followers": 1}))
    with pytest.raises(SpecError, match="the usrpwd credentials lack 'user'"):
        creds.load(bad)
    with pytest.raises(SpecError, match="--secure: must be mtls or usrpwd"):
        creds.generate(tmp_path / "k", RUN, 1, "tls")


@pytest.mark.swarm
def test_agent_refuses_bad_credentials_in_one_line(tmp_path):
    files = creds.generate(tmp_path / "s", RUN, 4, "mtls")
    for argv, expect in [
        (["--id", "2", "--credentials", str(files["agent-3"])], "holds the credentials of"),
        (["--id", "3", "--credentials", str(files["agent-3"])], "are for run 'cred-t', not"),
        (["--id", "3", "--credentials", str(tmp_path / "none.json")], "cannot read"),
    ]:
        proc = subprocess.run([sys.executable, "-m", "etswarm.agents", "paper-example-3.toml",
                               *argv, "--run-id", "default" if "cannot" not in expect else RUN],
                              capture_output=True, text=True, timeout=60,
                              cwd=ROOT / "scenarios" / "library")
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("etswarm: error: "), proc.stderr
        assert expect in lines[0] and "--credentials" in lines[0]


def test_spawned_agents_get_a_path_never_a_secret(tmp_path):
    from etswarm.agents.records.rundir import RunDirectory

    run_dir = RunDirectory(tmp_path / "run")
    files = creds.generate(run_dir.path / creds.SECURE_DIR, RUN, 4, "usrpwd")
    secrets = {creds.load(p).password for p in files.values()}
    cfg = RunConfig(secure="usrpwd")
    for i in range(5):
        argv = _agent_argv(cfg, run_dir, RUN, i, "tcp/127.0.0.1:7447", True)
        j = argv.index("--credentials")
        assert Path(argv[j + 1]) == files[f"agent-{i}"]
        assert not any(s in a for s in secrets for a in argv)


def test_make_config(tmp_path):
    m = {w: creds.load(p) for w, p in creds.generate(tmp_path / "m", RUN, 2, "mtls").items()}
    u = {w: creds.load(p) for w, p in creds.generate(tmp_path / "u", RUN, 2, "usrpwd").items()}
    conf = make_config(listen=["tcp/127.0.0.1:0"], connect=["tcp/127.0.0.1:7447"],
                       credentials=m["agent-1"])
    assert json.loads(conf.get_json("listen/endpoints")) == ["tls/127.0.0.1:0"]
    assert json.loads(conf.get_json("connect/endpoints")) == ["tls/127.0.0.1:7447"]
    assert json.loads(conf.get_json("transport/link/tls/enable_mtls")) is True
    acl = json.loads(conf.get_json("access_control"))
    assert acl["enabled"] and acl["default_permission"] == "deny"
    conf = make_config(connect=["tcp/127.0.0.1:7447"], mode="client", credentials=u["agent-1"])
    assert json.loads(conf.get_json("transport/auth/usrpwd/user")) == "agent-1"
    assert json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")) is None
    assert json.loads(conf.get_json("access_control"))["enabled"] is False   # router enforces
    conf = make_config(listen=["tcp/127.0.0.1:0"], mode="router", credentials=u["runner"])
    assert json.loads(conf.get_json("transport/auth/usrpwd/dictionary_file")).endswith(
        "users.txt")
    assert json.loads(conf.get_json("access_control"))["enabled"] is True
    assert secure_endpoint("tcp/h:1", "usrpwd") == "tcp/h:1"
    assert secure_endpoint("tls/h:1", "mtls") == "tls/h:1"
