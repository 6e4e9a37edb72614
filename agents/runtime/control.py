"""The control path of one run: the agent's :class:`ControlChannel`, and the control key.

Start and stop come from the runner on ``ctl`` with an HMAC tag over run id and payload
(:mod:`etswarm.protocol.wire.control`); an agent accepts them only when the tag verifies under this
run's secret. The secret reaches an agent in one of three ways:

* an agent spawned by ``etswarm run``: ``--control-key-file RUN/control.key``, a 0600 file the
  runner writes (:func:`write_control_key_file`, read by :func:`read_control_key_file`);
* an in-process agent (:mod:`.inprocess`): :attr:`AgentOptions.control_key
  <etswarm.agents.runtime.process.AgentOptions>`;
* a remote agent started by hand without ``--control-key-file``: trust on first use — it asks
  the runner's plan queryable (:func:`fetch_control_key`), which serves the key beside the plan
  when the run expects remote agents (``--remote``). The session that answers is the one that
  defines the run's numbers; if two sessions answer with different keys the agent refuses to
  guess. ``--secure`` (Zenoh access control) restricts who may query and who may answer.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import stat
from pathlib import Path

from etswarm.agents.records.rundir import CONTROL_KEY_NAME
from etswarm.agents.runtime.intake import log_reject
from etswarm.agents.transport.base import Transport
from etswarm.protocol.wire.control import CONTROL_KEY_MARK, ControlKeyRecord
from etswarm.protocol.wire.inbound import InboundFilter
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import StartMessage, StopMessage
from etswarm.protocol.wire.rejects import MessageError, Reason

__all__ = ["ControlChannel", "write_control_key_file", "read_control_key_file",
           "fetch_control_key", "key_reply", "ControlKeyError", "CONTROL_KEY_FILE",
           "HELD_CONTROL"]

log = logging.getLogger("etswarm.agent")

#: the key file's name in a run directory (the run directory's own name for it)
CONTROL_KEY_FILE = CONTROL_KEY_NAME
#: control messages kept while the key is not known yet (more are refused)
HELD_CONTROL = 16


class ControlKeyError(ValueError):
    """The control key cannot be had (file unreadable or wrong, no runner serves it)."""


class ControlChannel:
    """Loop-side control state: the runner's start (a future) and stop (an event), fed by the
    ``ctl`` sink through the filter. Messages that arrive before the key is known are held
    (at most :data:`HELD_CONTROL`) and verified by :meth:`set_key`."""

    def __init__(self, loop: asyncio.AbstractEventLoop, inbound: InboundFilter, who: str):
        self.start: asyncio.Future[StartMessage] = loop.create_future()
        self.stop = asyncio.Event()
        self.inbound, self.who = inbound, who
        self._held: list[tuple[bytes, bytes | None]] = []

    def on_ctl(self, payload: bytes, attachment: bytes | None, recv_ns: int) -> None:
        if self.inbound.control_key is None and len(self._held) < HELD_CONTROL:
            self._held.append((payload, attachment))
            return
        msg = self.inbound.control(payload, attachment)
        if msg is None:
            log_reject(self.who, self.inbound.counts, self.inbound)
        elif isinstance(msg, StartMessage):
            if not self.start.done():
                self.start.set_result(msg)
        elif isinstance(msg, StopMessage):
            self.stop.set()

    def set_key(self, secret: bytes) -> None:
        self.inbound.control_key = secret
        held, self._held = self._held, []
        for payload, attachment in held:
            self.on_ctl(payload, attachment, 0)


def write_control_key_file(path: str | Path, record: ControlKeyRecord) -> Path:
    """Write ``record`` to ``path``, readable by its owner only (0600), atomically."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with contextlib.suppress(FileNotFoundError):
        tmp.unlink()
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(record.encode())
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    return path


def read_control_key_file(path: str | Path, run_id: str, digest: int) -> bytes:
    """The secret in ``path`` for run ``run_id`` (plan ``digest``); :class:`ControlKeyError`
    naming what is wrong otherwise. A file others may read is used, with a warning."""
    path = Path(path)
    try:
        text = path.read_text()
        mode = path.stat().st_mode
    except (OSError, UnicodeDecodeError) as exc:
        raise ControlKeyError(f"cannot read it ({exc.__class__.__name__}: {exc})") from None
    try:
        rec = ControlKeyRecord.decode(text)
    except MessageError as exc:
        raise ControlKeyError(str(exc)) from None
    if rec.run_id != run_id:
        raise ControlKeyError(f"it is the key of run {rec.run_id!r}, not of --run-id "
                              f"{run_id!r}")
    if rec.digest is not None and rec.digest != digest:
        raise ControlKeyError(f"it is for plan {rec.digest:016x}, this agent's plan is "
                              f"{digest:016x}")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning("%s can be read by others (mode %o): chmod 600 it", path, mode & 0o777)
    return rec.key


def key_reply(run_id: str, secret: bytes, digest: int) -> tuple[bytes, bytes]:
    """``(payload, attachment)`` of the plan queryable's control-key reply (the runner's side
    of :func:`fetch_control_key`)."""
    return ControlKeyRecord(run_id, secret, digest).encode().encode(), CONTROL_KEY_MARK


async def fetch_control_key(transport: Transport, run_id: str, digest: int, *,
                            timeout: float, inbound: InboundFilter | None = None,
                            poll: float = 0.25) -> bytes:
    """Trust on first use: the control key the runner's plan queryable serves for this run and
    plan. :class:`ControlKeyError` if none is served within ``timeout`` seconds, or if
    different sessions serve different keys. Replies that do not parse are counted
    (``reply``) in ``inbound``."""
    loop = asyncio.get_running_loop()
    deadline = loop.time() + timeout
    while True:
        keys: set[bytes] = set()
        for r in await transport.query(key(run_id, "plan"), min(2.0, timeout)):
            if r.attachment is None or bytes(r.attachment) != CONTROL_KEY_MARK:
                continue                                   # a chunk of the plan itself
            try:
                rec = ControlKeyRecord.decode(r.payload)
            except MessageError as exc:
                if inbound is not None:
                    inbound.reject(Reason.REPLY, str(exc))
                continue
            if rec.run_id == run_id and rec.digest in (None, digest):
                keys.add(rec.key)
            elif inbound is not None:
                inbound.reject(Reason.REPLY, f"a control key for run {rec.run_id} plan "
                                             f"{rec.digest}")
        if len(keys) == 1:
            return keys.pop()
        if len(keys) > 1:
            raise ControlKeyError(f"{len(keys)} sessions serve different control keys for run "
                                  f"{run_id!r}: cannot tell which is the runner; pass "
                                  "--control-key-file RUN/control.key")
        if loop.time() >= deadline:
            raise ControlKeyError(f"the runner of run {run_id!r} serves no control key (it "
                                  "does only for agents it expects with --remote); pass "
                                  "--control-key-file RUN/control.key")
        await asyncio.sleep(poll)
