"""Credentials of a secured run: generated for every identity, one file each, read back.

``etswarm run --secure [mtls|usrpwd]`` calls :func:`generate` for the run's identities
(:func:`etswarm.protocol.wire.acl.identities`: ``runner``, ``agent-0..agent-N``, ``watcher``) into
``RUN/secure/`` (mode 0700); every file there is mode 0600::

    RUN/secure/<identity>.json   one identity's credentials (format etswarm-credentials-1)
    RUN/secure/users.txt         usrpwd only: the dictionary "user:password" per line, read
                                 by the runner alone (the one node that accepts connections)

* ``mtls``: a per-run certificate authority (ECDSA P-256) signs one certificate per identity,
  common name = the identity, subject alternative names ``localhost``, ``127.0.0.1`` and any
  ``hosts`` given; the file holds the CA certificate, the identity's certificate and its
  private key (PEM). The CA's private key is never written: once the run's certificates are
  issued, nobody can mint another.
* ``usrpwd``: a random password (192 bits) per identity; the file holds the user name and the
  password.

Secrets never appear on a command line: an agent is given the path of its file
(``--credentials``), and the Zenoh config is built from it in the agent's own process
(:func:`etswarm.agents.transport.zenoh_config.make_config`). :func:`load` refuses a file that others
can read. The certificates are made with the ``cryptography`` package (no ``openssl`` binary
needed).
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
import secrets
import stat
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etswarm.protocol.errors import SpecError
from etswarm.protocol.wire.acl import identities

__all__ = ["AUTH_KINDS", "DEFAULT_AUTH", "FORMAT", "SECURE_DIR", "Credentials", "generate", "load",
           "identity_file", "make_ca", "issue_certificate", "write_private"]

AUTH_KINDS = ("mtls", "usrpwd")
DEFAULT_AUTH = "mtls"
FORMAT = "etswarm-credentials-1"
#: certificates of a run are valid this long (a run is minutes; a LAN set-up may take days)
VALID_DAYS = 30
DICTIONARY = "users.txt"
#: the folder of a run directory that holds its credentials
SECURE_DIR = "secure"


@dataclass(frozen=True)
class Credentials:
    """One identity's credentials (what :func:`load` read). ``path`` is the file itself."""

    kind: str                        # "mtls" | "usrpwd"
    identity: str                    # runner | agent-<i> | watcher
    run_id: str
    followers: int                   # N of the run (the access rules name agent-0..agent-N)
    path: Path
    user: str | None = None          # usrpwd
    password: str | None = None
    dictionary: Path | None = None   # usrpwd, runner only: the file of every user:password
    ca_pem: bytes | None = None      # mtls
    cert_pem: bytes | None = None
    key_pem: bytes | None = None
    #: the run's packed hosts (each one's agent ids): every node's access rules name them
    hosts: tuple[tuple[int, ...], ...] = ()

    def __repr__(self) -> str:       # never print a secret by accident
        return f"Credentials({self.kind}, {self.identity}, run {self.run_id}, {self.path})"

    def check(self, *, run_id: str, identity: str, followers: int | None = None) -> None:
        """Raise :class:`SpecError` unless these are ``identity``'s credentials for run
        ``run_id`` (of ``followers`` followers, when given)."""
        where = str(self.path)
        if self.identity != identity:
            raise SpecError(f"holds the credentials of {self.identity!r}, not {identity!r}; "
                            f"pass {identity}.json", field="--credentials", source=where)
        if self.run_id != run_id:
            raise SpecError(f"are for run {self.run_id!r}, not {run_id!r}; pass --run-id "
                            f"{self.run_id} or that run's credentials", field="--credentials",
                            source=where)
        if followers is not None and self.followers != followers:
            raise SpecError(f"are for a run of {self.followers} followers, the scenario has "
                            f"{followers}; use the run's own scenario or plan.npz",
                            field="--credentials", source=where)


def identity_file(directory: str | Path, identity: str) -> Path:
    return Path(directory) / f"{identity}.json"


def write_private(path: Path, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` with mode 0600 from the first byte (temporary file + rename)."""
    raw = data.encode() if isinstance(data, str) else data
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)          # also when the temporary file existed already
        os.write(fd, raw)
        os.fsync(fd)
    finally:
        os.close(fd)
    os.replace(tmp, path)
    return path


# -- certificates ------------------------------------------------------------------------------
def make_ca(run_id: str) -> tuple[Any, Any]:
    """A new certificate authority for run ``run_id``: ``(private key, certificate)``."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, f"etswarm CA {run_id}"[:64])])
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name)
            .public_key(key.public_key()).serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
            .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True,
                                         crl_sign=True, content_commitment=False,
                                         key_encipherment=False, data_encipherment=False,
                                         key_agreement=False, encipher_only=False,
                                         decipher_only=False), critical=True)
            .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()),
                           critical=False)
            .sign(key, hashes.SHA256()))
    return key, cert


def issue_certificate(ca_key: Any, ca_cert: Any, common_name: str,
                      hosts: Iterable[str] = ()) -> tuple[bytes, bytes]:
    """A certificate for ``common_name`` signed by the CA, usable as TLS server and client:
    ``(certificate PEM, PKCS#8 private key PEM)``. Subject alternative names: ``localhost``,
    ``127.0.0.1`` and ``hosts`` (IP addresses or DNS names)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    key = ec.generate_private_key(ec.SECP256R1())
    names: list[x509.GeneralName] = []
    for h in ["localhost", "127.0.0.1", *hosts]:
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    now = datetime.datetime.now(datetime.UTC)
    cert = (x509.CertificateBuilder()
            .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, common_name)]))
            .issuer_name(ca_cert.subject).public_key(key.public_key())
            .serial_number(x509.random_serial_number())
            .not_valid_before(now - datetime.timedelta(minutes=5))
            .not_valid_after(now + datetime.timedelta(days=VALID_DAYS))
            .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
            .add_extension(x509.SubjectAlternativeName(list(dict.fromkeys(names))),
                           critical=False)
            .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH,
                                                  ExtendedKeyUsageOID.CLIENT_AUTH]),
                           critical=False)
            .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(
                ca_key.public_key()), critical=False)
            .sign(ca_key, hashes.SHA256()))
    return (cert.public_bytes(serialization.Encoding.PEM),
            key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                              serialization.NoEncryption()))


def _ca_pem(cert: Any) -> bytes:
    from cryptography.hazmat.primitives import serialization

    return bytes(cert.public_bytes(serialization.Encoding.PEM))


# -- a run's credentials -----------------------------------------------------------------------
def generate(directory: str | Path, run_id: str, N: int, kind: str = DEFAULT_AUTH, *,
             hosts: Iterable[str] = (), packs: Iterable[Iterable[int]] = ()
             ) -> dict[str, Path]:
    """Write the credentials of every identity of a run of ``N`` followers into ``directory``
    (created with mode 0700; files 0600); identity -> its file. ``packs``: the run's packed
    hosts (each one's agent ids), identities ``host-<ids>`` allowed exactly their agents'
    keys (:func:`etswarm.protocol.wire.acl.host_identity`); ``hosts``: host names for the
    certificates."""
    if kind not in AUTH_KINDS:
        raise SpecError(f"must be mtls or usrpwd, got {kind!r}", field="--secure")
    d = Path(directory)
    d.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(d, 0o700)
    out: dict[str, Path] = {}
    groups = [sorted(set(g)) for g in packs]
    base = {"format": FORMAT, "kind": kind, "run_id": run_id, "followers": int(N),
            "hosts": groups}
    if kind == "usrpwd":
        words = {who: secrets.token_urlsafe(24) for who in identities(N, groups)}
        write_private(d / DICTIONARY, "".join(f"{u}:{p}\n" for u, p in words.items()))
        for who, pw in words.items():
            doc = {**base, "identity": who, "user": who, "password": pw}
            if who == "runner":
                doc["dictionary"] = DICTIONARY
            out[who] = write_private(identity_file(d, who), json.dumps(doc, indent=1))
        return out
    ca_key, ca_cert = make_ca(run_id)
    ca = _ca_pem(ca_cert).decode()
    host_list = list(hosts)
    for who in identities(N, groups):
        cert, key = issue_certificate(ca_key, ca_cert, who, host_list)
        doc = {**base, "identity": who, "ca": ca, "certificate": cert.decode(),
               "private_key": key.decode()}
        out[who] = write_private(identity_file(d, who), json.dumps(doc, indent=1))
    return out


def load(path: str | Path, identity: str | None = None) -> Credentials:
    """Read one identity's credentials: ``path`` is its file, or a directory holding
    ``<identity>.json``. Raises :class:`SpecError` (naming the file and the fix) for a missing,
    unreadable, malformed or world/group-readable file, or one of another identity."""
    p = Path(path)
    if p.is_dir():
        if identity is None:
            raise SpecError("is a directory: give the identity's file", field="--credentials",
                            source=str(p))
        p = identity_file(p, identity)
    where = str(p)
    try:
        mode = p.stat().st_mode
        text = p.read_text()
    except OSError as exc:
        raise SpecError(f"cannot read the credentials ({exc.strerror}); pass the file made by "
                        "'etswarm run --secure' (RUN/secure/<identity>.json)",
                        field="--credentials", source=where) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SpecError(f"readable by others (mode {stat.S_IMODE(mode):04o}); "
                        f"run: chmod 600 {p}", field="--credentials", source=where)
    try:
        doc = json.loads(text)
        if doc.get("format") != FORMAT:
            raise ValueError(f"format is {doc.get('format')!r}, expected {FORMAT!r}")
        kind, who, run_id = doc["kind"], doc["identity"], doc["run_id"]
        followers = int(doc["followers"])
        hosts = tuple(tuple(int(i) for i in g) for g in doc.get("hosts", []))
        if kind not in AUTH_KINDS:
            raise ValueError(f"kind {kind!r} is not mtls or usrpwd")
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SpecError(f"not an etswarm credentials file ({exc})", field="--credentials",
                        source=where) from None
    if identity is not None and who != identity:
        raise SpecError(f"holds the credentials of {who!r}, not {identity!r}; pass "
                        f"{identity}.json", field="--credentials", source=where)
    try:
        if kind == "usrpwd":
            dic = p.parent / doc["dictionary"] if doc.get("dictionary") else None
            return Credentials(kind, who, run_id, followers, p, user=str(doc["user"]),
                               password=str(doc["password"]), dictionary=dic, hosts=hosts)
        return Credentials(kind, who, run_id, followers, p, ca_pem=doc["ca"].encode(),
                           cert_pem=doc["certificate"].encode(),
                           key_pem=doc["private_key"].encode(), hosts=hosts)
    except (KeyError, AttributeError) as exc:
        raise SpecError(f"the {kind} credentials lack {exc}", field="--credentials",
                        source=where) from None
