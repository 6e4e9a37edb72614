"""An agent's trace, appended as it grows: the journal next to ``--trace-out``.

A checkpoint must not stall the step loop: rewriting a whole ``.npz`` trace holds the GIL for
milliseconds, from any thread. The journal appends only what is new since the last flush:
rows of states and tick lateness up to ``steps_done``, new broadcasts and receptions, and the
meta. That is one ``os.write`` of raw bytes (about 0.1 ms for a second of Example 3), on the
loop. A process killed from outside loses at most the last period. :func:`read_journal` turns
the file back into the dict :func:`~etswarm.agents.records.trace.load_trace` gives; a torn last
record (the process died mid-write) is ignored.

Record layout (little-endian): ``<4s q q`` = tag, ``a`` (first row or 0), ``n`` (bytes that
follow), then the payload. Tags: ``META`` (JSON, the latest wins), ``STAT`` (float64 rows of the
states from row ``a``), ``TICK`` (int64 tick lateness from step ``a``), ``TX__`` (int64 rows of 4)
and ``RX__`` (int64 rows of 7), appended in order. The first record is ``HEAD``: JSON of the
agent id, role, steps and dimension.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np

from etswarm.agents.records.atomic import atomic_write
from etswarm.agents.records.trace import DEFAULT_TRACE_BYTES, TRACE_FORMAT, TraceRecorder
from etswarm.protocol.archive import read_regular

__all__ = ["Journal", "TraceFile", "read_journal", "journal_path"]

_REC = struct.Struct("<4sqq")
log = logging.getLogger("etswarm.agent")


def journal_path(trace_path: Path) -> Path:
    """Where the journal of the trace at ``trace_path`` lives."""
    return trace_path.with_name(trace_path.name + ".journal")


class Journal:
    """Appends a :class:`TraceRecorder`'s growth to a file (see the module docstring)."""

    def __init__(self, path: Path, trace: TraceRecorder):
        self.path = path
        self.trace = trace
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        self._rows = 0      # states and ticks written: rows 0 .. _rows - 1
        self._tx = self._rx = 0
        head = {"agent": trace.agent, "role": trace.role, "steps": trace.steps,
                "n": int(trace.states.shape[1])}
        self._write(b"HEAD", 0, json.dumps(head).encode())

    def _write(self, tag: bytes, a: int, payload: bytes) -> None:
        os.write(self._fd, _REC.pack(tag, a, len(payload)) + payload)

    def flush(self) -> None:
        """Append what is new since the last flush (a few hundred microseconds at most)."""
        t = self.trace
        parts = []
        upto = min(t.steps_done + 1, t.states.shape[0])
        if upto > self._rows:
            st = t.states[self._rows:upto].tobytes()
            tk = t.tick_late_ns[self._rows:upto].tobytes()
            parts += [_REC.pack(b"STAT", self._rows, len(st)) + st,
                      _REC.pack(b"TICK", self._rows, len(tk)) + tk]
            self._rows = upto
        for tag, rows, attr in ((b"TX__", t.tx, "_tx"), (b"RX__", t.rx, "_rx")):
            n0 = getattr(self, attr)
            if len(rows) > n0:
                data = rows.array_from(n0).tobytes()
                parts.append(_REC.pack(tag, n0, len(data)) + data)
                setattr(self, attr, len(rows))
        meta = json.dumps(t.meta_now()).encode()
        parts.append(_REC.pack(b"META", 0, len(meta)) + meta)
        os.write(self._fd, b"".join(parts))

    def close(self, *, remove: bool = False) -> None:
        os.close(self._fd)
        if remove:
            self.path.unlink(missing_ok=True)


class TraceFile:
    """An agent's trace on disk at ``path`` (``--trace-out``; ``None``: none): its journal
    while it runs (:meth:`checkpoint`), then the whole ``.npz`` written atomically
    (:meth:`write`), after which the journal goes."""

    def __init__(self, path: Path | None):
        self.path = path
        self.journal: Journal | None = None

    def checkpoint(self, trace: TraceRecorder) -> None:
        """Append the trace's growth to its journal (a fraction of a millisecond)."""
        if self.path is None:
            return
        try:
            if self.journal is None:
                self.journal = Journal(journal_path(self.path), trace)
            self.journal.flush()
        except OSError as exc:
            log.warning("checkpoint to %s failed: %s", journal_path(self.path), exc)

    def write(self, data: bytes) -> None:
        """The whole trace (``.npz`` bytes), atomically; then the journal is not needed."""
        if self.path is None:
            return
        try:
            atomic_write(self.path, data)
        except OSError as exc:
            log.error("cannot write the trace to %s: %s", self.path, exc)
            return
        if self.journal is not None:
            with contextlib.suppress(OSError):
                self.journal.close(remove=True)
            self.journal = None


def read_journal(path: Path, *, max_bytes: int = DEFAULT_TRACE_BYTES,
                 expect: tuple[int, int, int] | None = None) -> dict[str, Any]:
    """The trace recorded in the journal at ``path`` (as :func:`load_trace` gives it), read
    within ``max_bytes``; ``expect`` = ``(agent, steps, n)``: its ``HEAD`` must say so (checked
    before anything is allocated). Raises ``ValueError`` if it is not such a journal,
    ``OSError`` if it cannot be opened."""
    data = read_regular(path, max_bytes)
    off, head = 0, None
    states = np.zeros((0, 0))
    ticks = np.zeros(0, dtype=np.int64)
    tx: list[np.ndarray] = []
    rx: list[np.ndarray] = []
    meta: dict[str, Any] = {}
    while off + _REC.size <= len(data):
        tag, a, n = _REC.unpack_from(data, off)
        body = data[off + _REC.size: off + _REC.size + n]
        if len(body) < n:
            break                                   # torn: the writer died mid-record
        off += _REC.size + n
        if tag == b"HEAD":
            head = _head(body, expect, path)
            K, dim = int(head["steps"]), int(head["n"])
            states = np.full((K + 1, dim), np.nan)
            ticks = np.full(K + 1, -1, dtype=np.int64)
        elif head is None:
            raise ValueError(f"{path}: not an etswarm trace journal")
        elif tag == b"STAT":
            rows = np.frombuffer(body, dtype=np.float64).reshape(-1, states.shape[1])
            _fits(path, "STAT", a, rows.shape[0], states.shape[0])
            states[a:a + rows.shape[0]] = rows
        elif tag == b"TICK":
            vals = np.frombuffer(body, dtype=np.int64)
            _fits(path, "TICK", a, vals.size, ticks.shape[0])
            ticks[a:a + vals.size] = vals
        elif tag == b"TX__":
            tx.append(np.frombuffer(body, dtype=np.int64).reshape(-1, 4))
        elif tag == b"RX__":
            rx.append(np.frombuffer(body, dtype=np.int64).reshape(-1, 7))
        elif tag == b"META":
            meta = _meta(body, path)
    if head is None:
        raise ValueError(f"{path}: not an etswarm trace journal")
    if not meta:
        raise ValueError(f"{path}: no META record (cut before its first checkpoint ended)")
    T = np.concatenate(tx) if tx else np.zeros((0, 4), dtype=np.int64)
    R = np.concatenate(rx) if rx else np.zeros((0, 7), dtype=np.int64)
    out: dict[str, Any] = {
        "format": TRACE_FORMAT, "agent": int(head["agent"]), "role": str(head["role"]),
        "meta": {**meta, "rebuilt_from": "journal"}, "tick_late_ns": ticks,
        "tx_step": T[:, 0], "tx_index": T[:, 1], "tx_send_ns": T[:, 2],
        "tx_forced": T[:, 3].astype(bool),
    }
    if head["role"] == "leader":
        out["v"] = states
        return out
    out.update({"eta": states, "rx_sender": R[:, 0], "rx_step": R[:, 1], "rx_index": R[:, 2],
                "rx_send_ns": R[:, 3], "rx_recv_ns": R[:, 4], "rx_applied_step": R[:, 5],
                "rx_late": R[:, 6].astype(bool)})
    return out


def _head(body: bytes, expect: tuple[int, int, int] | None, path: Path) -> dict[str, Any]:
    """The ``HEAD`` record, checked (types, and ``expect``) before its arrays are made."""
    try:
        head = json.loads(body)
        agent, role, K, n = head["agent"], head["role"], head["steps"], head["n"]
    except (ValueError, KeyError, TypeError, RecursionError):
        raise ValueError(f"{path}: not an etswarm trace journal (its HEAD)") from None
    if not all(isinstance(x, int) and not isinstance(x, bool) and x >= 0 for x in (agent, K, n)) \
            or role not in ("leader", "follower"):
        raise ValueError(f"{path}: HEAD {body[:80]!r} is not an etswarm trace journal's")
    if expect is not None and (agent, K, n) != expect:
        raise ValueError(f"{path}: HEAD says agent {agent}, {K} steps, n = {n}; the run's "
                         f"agent {expect[0]} has {expect[1]} steps, n = {expect[2]}")
    return head  # type: ignore[no-any-return]


def _meta(body: bytes, path: Path) -> dict[str, Any]:
    try:
        meta = json.loads(body)
    except (ValueError, RecursionError):
        raise ValueError(f"{path}: a META record that is not JSON") from None
    if not isinstance(meta, dict):
        raise ValueError(f"{path}: a META record that is not a JSON object")
    return meta


def _fits(path: Path, tag: str, at: int, rows: int, have: int) -> None:
    if at < 0 or at + rows > have:
        raise ValueError(f"{path}: a {tag} record of rows {at}..{at + rows - 1}, beyond the "
                         f"run's {have} rows")
