r"""Control messages bound to their run: the HMAC tag, and the control key record.

A start or stop (:class:`~etswarm.protocol.wire.messages.StartMessage`,
:class:`~etswarm.protocol.wire.messages.StopMessage`) is accepted only with a valid tag as its
publication's attachment:

.. math::
    \text{tag} = \mathrm{HMAC\text{-}SHA256}\big(K,\ \texttt{"etswarm-ctl-1"}\,\|\,0\,\|\,
    \text{run id}\,\|\,0\,\|\,\text{payload}\big)

(32 bytes; :func:`control_tag`, :func:`verify_control`). ``K`` is a per-run secret of 32
random bytes the runner draws (:func:`new_control_key`) and hands to its agents — spawned ones
through a 0600 file in the run directory, in-process ones through their options, remote ones
through a file or, trust on first use, served with the plan. So a control message is accepted
only from the session that holds this run's secret: a 4-byte STOP from anyone else fails, and a
message recorded in another run fails too (another secret, and the run id is inside the MAC).
The tag is checked before the payload is parsed (:mod:`.inbound`); :func:`hmac.compare_digest`
compares in constant time.

The secret travels as one line of text, the **control key record** (:class:`ControlKeyRecord`)::

    etswarm-control-key-1 run=<run id> digest=<plan digest, 16 hex> key=<64 hex>

(``digest=`` may be ``-`` when unknown). It is the content of the key file, and the payload of
the plan queryable's extra reply (attachment :data:`CONTROL_KEY_MARK`, which is not a chunk
header, so a reader of the plan alone skips it).

**Replies are bound to the runner too.** An agent answers its ``status`` and ``trace``
queryables with the same key: each reply's attachment is its chunk header (8 bytes) followed by

.. math::
    \text{tag} = \mathrm{HMAC\text{-}SHA256}\big(K,\ \texttt{"etswarm-rep-1"}\,\|\,0\,\|\,
    \text{reply key}\,\|\,0\,\|\,\text{chunk header}\,\|\,\text{part}\big)

(:func:`sign_reply`, :func:`verify_reply`). The reply key (``etswarm/<run>/status/<i>``) names
the run and the agent, so a reply recorded for another agent or run does not verify. A runner
thus takes a status, a trace or a chunk of one only from an agent that holds its secret: one it
launched (the key file) or admitted (trust on first use) — never from the agents of another
runner that happens to use the same run id on the same network. Pure: no I/O.
"""

from __future__ import annotations

import hashlib
import hmac
import re
import secrets
from dataclasses import dataclass

from etswarm.protocol.wire.keys import valid_run_id
from etswarm.protocol.wire.rejects import MessageError, Reason

__all__ = ["CONTROL_KEY_SIZE", "CONTROL_TAG_SIZE", "CONTROL_KEY_MARK", "new_control_key",
           "control_tag", "sign_control", "verify_control", "ControlKeyRecord", "reply_tag",
           "sign_reply", "verify_reply", "CHUNK_HEADER_SIZE"]

CONTROL_KEY_SIZE = 32
CONTROL_TAG_SIZE = 32
#: the attachment that marks the plan queryable's control-key reply (12 bytes: no chunk header)
CONTROL_KEY_MARK = b"etswarm-ckey"
_DOMAIN = b"etswarm-ctl-1\x00"
_REPLY_DOMAIN = b"etswarm-rep-1\x00"
#: a reply's chunk header (:mod:`.chunks`), which a signed reply's tag follows
CHUNK_HEADER_SIZE = 8
_RECORD = re.compile(r"^etswarm-control-key-1 run=(?P<run>\S+) digest=(?P<digest>-|[0-9a-f]{16})"
                     r" key=(?P<key>[0-9a-f]{64})\s*$")


def new_control_key() -> bytes:
    """A fresh per-run secret (32 bytes from :mod:`secrets`)."""
    return secrets.token_bytes(CONTROL_KEY_SIZE)


def control_tag(key: bytes, run_id: str, payload: bytes) -> bytes:
    """The 32-byte HMAC-SHA256 tag of a control ``payload`` in run ``run_id``."""
    if len(key) != CONTROL_KEY_SIZE:
        raise ValueError(f"a control key is {CONTROL_KEY_SIZE} bytes, got {len(key)}")
    msg = _DOMAIN + run_id.encode() + b"\x00" + bytes(payload)
    return hmac.new(key, msg, hashlib.sha256).digest()


def sign_control(key: bytes, run_id: str, payload: bytes) -> tuple[bytes, bytes]:
    """``(payload, tag)``: what the runner publishes (the tag as the attachment)."""
    return payload, control_tag(key, run_id, payload)


def verify_control(key: bytes | None, run_id: str, payload: bytes,
                   attachment: bytes | None) -> None:
    """Raise :class:`MessageError` (``control_signature``) unless ``attachment`` is the tag of
    ``payload`` under ``key`` in run ``run_id`` (no key yet: nothing can be verified)."""
    if key is None:
        raise MessageError("no control key to verify with yet", Reason.CONTROL_SIGNATURE)
    if attachment is None or len(attachment) != CONTROL_TAG_SIZE:
        raise MessageError("a control message without its 32-byte tag",
                           Reason.CONTROL_SIGNATURE)
    if not hmac.compare_digest(bytes(attachment), control_tag(key, run_id, payload)):
        raise MessageError("a control message with a wrong tag (not from this run's runner)",
                           Reason.CONTROL_SIGNATURE)


def reply_tag(key: bytes, reply_key: str, header: bytes, payload: bytes) -> bytes:
    """The 32-byte tag of one reply (module docstring): ``header`` is its chunk header."""
    if len(key) != CONTROL_KEY_SIZE:
        raise ValueError(f"a control key is {CONTROL_KEY_SIZE} bytes, got {len(key)}")
    msg = _REPLY_DOMAIN + reply_key.encode() + b"\x00" + bytes(header) + bytes(payload)
    return hmac.new(key, msg, hashlib.sha256).digest()


def sign_reply(key: bytes, reply_key: str, payload: bytes, header: bytes) -> bytes:
    """The attachment of a signed reply: its chunk ``header``, then its tag."""
    return bytes(header) + reply_tag(key, reply_key, header, payload)


def verify_reply(key: bytes, reply_key: str, payload: bytes, attachment: bytes | None) -> bytes:
    """The chunk header of a reply whose tag verifies under ``key``; raises
    :class:`MessageError` (``reply_signature``) otherwise."""
    want = CHUNK_HEADER_SIZE + CONTROL_TAG_SIZE
    if attachment is None or len(attachment) != want:
        raise MessageError("a reply without its chunk header and 32-byte tag (not from an "
                           "agent of this runner)", Reason.REPLY_SIGNATURE)
    head, tag = bytes(attachment[:CHUNK_HEADER_SIZE]), bytes(attachment[CHUNK_HEADER_SIZE:])
    if not hmac.compare_digest(tag, reply_tag(key, reply_key, head, payload)):
        raise MessageError("a reply with a wrong tag (not from an agent of this runner)",
                           Reason.REPLY_SIGNATURE)
    return head


@dataclass(frozen=True)
class ControlKeyRecord:
    """Run ``run_id``'s control secret ``key``, for the plan of ``digest`` (``None``: any)."""

    run_id: str
    key: bytes
    digest: int | None = None

    def __post_init__(self) -> None:
        if not valid_run_id(self.run_id):
            raise MessageError(f"not a run id: {self.run_id!r}", Reason.FIELD)
        if len(self.key) != CONTROL_KEY_SIZE:
            raise MessageError(f"a control key is {CONTROL_KEY_SIZE} bytes, got "
                               f"{len(self.key)}", Reason.FIELD)

    def encode(self) -> str:
        digest = "-" if self.digest is None else f"{self.digest:016x}"
        return f"etswarm-control-key-1 run={self.run_id} digest={digest} key={self.key.hex()}\n"

    @classmethod
    def decode(cls, data: str | bytes) -> ControlKeyRecord:
        try:
            text = data.decode() if isinstance(data, bytes) else data
        except UnicodeDecodeError:
            text = ""
        m = _RECORD.match(text)
        if m is None:
            raise MessageError("not an etswarm control key record (expected 'etswarm-control-"
                               "key-1 run=ID digest=HEX key=HEX')", Reason.REPLY)
        digest = None if m["digest"] == "-" else int(m["digest"], 16)
        return cls(m["run"], bytes.fromhex(m["key"]), digest)
