"""An agent's trace: what it computed, sent, received and when — one ``.npz`` per agent.

The format is plain numpy (``np.load(path)``; no pickle). Every trace has

==================  ============  ==============================================================
key                 dtype/shape   meaning
==================  ============  ==============================================================
``format``          str           ``"etswarm-trace-1"``
``agent``           int           agent id (0 leader, 1..N followers)
``role``            str           ``"leader"`` or ``"follower"``
``meta``            str (JSON)    run id, pid, host, digest, steps, h, time scale, window, epoch,
                                  ``completed``, ``steps_done``, ``invalid`` messages (all
                                  rejects), ``rejects`` (by reason: ``{"order": 3, ...}``, only
                                  the non-zero ones), ``overruns``
``tick_late_ns``    int64 (K+1,)  wake-up lateness of step k's tick (ns); -1 if not reached
``tx_step``         int64 (m,)    steps at which the agent published (events; every step: leader)
``tx_index``        int64 (m,)    event index l of each publication
``tx_send_ns``      int64 (m,)    Unix time of each publication (ns)
``tx_forced``       bool (m,)     made by the keepalive or a rejoin, not by the trigger
==================  ============  ==============================================================

a follower adds ``eta`` (K+1, n) — :math:`\\eta_i(t_k)`, NaN where not reached —, ``eta_hat`` (n,)
— its own predictor after the last decision — and one row per
received message: ``rx_sender``, ``rx_step``, ``rx_index``, ``rx_send_ns``, ``rx_recv_ns``
(Unix ns), ``rx_applied_step`` (the step whose update used it, -1 if never) and ``rx_late``
(applied after the step it was due at, or never although an update needed it: a deadline
miss; ``rx_applied_step`` is -2 for a message an injected fault dropped). The leader adds ``v``
(K+1, n); it publishes :math:`v(t_k)` for k < K.

``meta`` also says ``steps_done`` (the steps this agent completed, kept current, so a trace
written at any moment — a checkpoint, an interrupted run — says how far it got), and, after an
injected kill (``docs/faults.md``), ``killed_at_step`` and ``incarnations`` (``[{"from", "to"}]``
step ranges the agent was alive in); its state at the kill is kept as ``ckpt_*`` arrays (the
observer's :meth:`~etswarm.protocol.observer.FollowerObserver.snapshot`, or ``ckpt_v``), from
which a restarted agent resumes. Rows of ``eta``/``v`` the agent never reached are NaN.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from etswarm.protocol.archive import ArchiveError, open_npz
from etswarm.protocol.wire.rejects import RejectCounts

__all__ = ["TRACE_FORMAT", "TraceRecorder", "Rows", "load_trace", "npz_bytes", "META_MAX_BYTES",
           "DEFAULT_TRACE_BYTES"]

TRACE_FORMAT = "etswarm-trace-1"
#: the largest ``meta`` a trace may hold (JSON text)
META_MAX_BYTES = 1 << 20
#: what :func:`load_trace` reads at most when its caller does not know the plan
DEFAULT_TRACE_BYTES = 1 << 30


class Rows:
    """A growing table of int64 rows, read back as tuples; a trace's broadcasts and receptions,
    so that a checkpoint copies arrays instead of converting Python lists. :meth:`append` only
    appends the tuple to a list (a step must stay cheap); the rows move into the array, many
    at once, when they are read (amortised O(1); :meth:`array` is one copy)."""

    def __init__(self, cols: int, cap: int = 64):
        self._a = np.empty((cap, cols), dtype=np.int64)
        self._n = 0
        self._tail: list[tuple[int, ...]] = []   # appended, not yet in _a

    def append(self, row: tuple[int, ...]) -> None:
        self._tail.append(row)

    def _flush(self) -> None:
        tail = self._tail
        if not tail:
            return
        need = self._n + len(tail)
        if need > self._a.shape[0]:
            grown = np.empty((max(need, 2 * self._a.shape[0]), self._a.shape[1]), np.int64)
            grown[:self._n] = self._a[:self._n]
            self._a = grown
        self._a[self._n:need] = tail
        self._n = need
        self._tail = []

    def __len__(self) -> int:
        return self._n + len(self._tail)

    def __getitem__(self, i: int) -> tuple[int, ...]:
        if i == -1 and self._tail:        # the last row (a sender's previous broadcast)
            return tuple(int(x) for x in self._tail[-1])
        self._flush()
        if i < 0:
            i += self._n
        if not 0 <= i < self._n:
            raise IndexError(i)
        return tuple(int(x) for x in self._a[i])

    def __iter__(self) -> Iterator[tuple[int, ...]]:
        self._flush()
        return (tuple(r) for r in self._a[:self._n].tolist())

    def array(self) -> np.ndarray:
        """The rows so far, (len, cols), a copy."""
        self._flush()
        return self._a[:self._n].copy()

    def array_from(self, start: int) -> np.ndarray:
        """Rows ``start ..`` (a view: use it at once)."""
        self._flush()
        return self._a[start:self._n]

    @classmethod
    def of(cls, columns: list[np.ndarray]) -> Rows:
        rows = cls(len(columns), max(64, len(columns[0]) if columns else 0))
        n = len(columns[0]) if columns else 0
        for j, c in enumerate(columns):
            rows._a[:n, j] = c
        rows._n = n
        return rows


class TraceRecorder:
    """Collects one agent's trace in preallocated arrays and growing tables; :meth:`to_npz_bytes`
    (or, for a checkpoint, :meth:`arrays` on the agent's loop and :func:`npz_bytes` in a worker
    thread: the copy is quick, the zip writing releases the GIL for the most part)."""

    def __init__(self, agent: int, *, steps: int, n: int, meta: dict[str, Any] | None = None):
        self.agent = int(agent)
        self.role = "leader" if agent == 0 else "follower"
        self.steps = int(steps)
        self.meta: dict[str, Any] = dict(meta or {})
        self.tick_late_ns = np.full(self.steps + 1, -1, dtype=np.int64)
        self.states = np.full((self.steps + 1, n), np.nan)  # eta (follower) or v (leader)
        self.tx = Rows(4)      # step, index, send_ns, forced (0/1)
        self.rx = Rows(7)      # sender, step, index, send_ns, recv_ns, applied_step, late
        self.late = 0          # receptions marked late so far
        self.steps_done = 0
        self.completed = False
        #: messages refused by the inbound filter, by reason (the filter counts into it)
        self.rejects = RejectCounts()
        self.extra: dict[str, np.ndarray] = {}  # e.g. a follower's final own prediction

    def record_tx(self, step: int, index: int, send_ns: int, *, forced: bool = False) -> None:
        self.tx.append((step, index, send_ns, int(forced)))

    def record_rx(self, sender: int, step: int, index: int, send_ns: int, recv_ns: int,
                  applied_step: int, *, late: bool | None = None) -> None:
        """``late`` defaults to "applied after its own step, or never"."""
        if late is None:
            late = applied_step < 0 or applied_step > step
        self.rx.append((sender, step, index, send_ns, recv_ns, applied_step, int(late)))
        self.late += bool(late)

    @property
    def invalid(self) -> int:
        """Messages refused, all reasons together (the meta's ``invalid``)."""
        return self.rejects.total()

    def meta_now(self) -> dict[str, Any]:
        """``meta`` with the counters as they are now (``completed``, ``steps_done``, ...)."""
        return {**self.meta, "completed": self.completed, "steps_done": self.steps_done,
                "invalid": self.invalid, "rejects": self.rejects.as_dict()}

    def arrays(self) -> dict[str, np.ndarray]:
        """Everything as arrays (copies: a worker thread may write them while the agent runs)."""
        meta = self.meta_now()
        tx = self.tx.array()
        out: dict[str, np.ndarray] = {
            "format": np.array(TRACE_FORMAT), "agent": np.array(self.agent),
            "role": np.array(self.role), "meta": np.array(json.dumps(meta)),
            "tick_late_ns": self.tick_late_ns.copy(),
            "tx_step": tx[:, 0], "tx_index": tx[:, 1], "tx_send_ns": tx[:, 2],
            "tx_forced": tx[:, 3].astype(bool),
        }
        out.update({k: np.array(v) for k, v in self.extra.items()})
        if self.role == "leader":
            out["v"] = self.states.copy()
            return out
        rx = self.rx.array()
        out.update({
            "eta": self.states.copy(), "rx_sender": rx[:, 0], "rx_step": rx[:, 1],
            "rx_index": rx[:, 2], "rx_send_ns": rx[:, 3], "rx_recv_ns": rx[:, 4],
            "rx_applied_step": rx[:, 5], "rx_late": rx[:, 6].astype(bool),
        })
        return out

    def to_npz_bytes(self) -> bytes:
        return npz_bytes(self.arrays())

    @classmethod
    def from_trace(cls, tr: dict[str, Any]) -> TraceRecorder:
        """A recorder that continues the trace ``tr`` (from :func:`load_trace`): a restarted
        agent keeps one trace over all its lives."""
        states = tr["v"] if tr["role"] == "leader" else tr["eta"]
        rec = cls(tr["agent"], steps=states.shape[0] - 1, n=states.shape[1], meta=tr["meta"])
        rec.tick_late_ns[:] = tr["tick_late_ns"]
        rec.states[:] = states
        forced = tr.get("tx_forced", np.zeros(len(tr["tx_step"]), dtype=bool))
        rec.tx = Rows.of([tr["tx_step"], tr["tx_index"], tr["tx_send_ns"],
                          np.asarray(forced, dtype=np.int64)])
        if rec.role == "follower":
            rec.rx = Rows.of([np.asarray(tr[f"rx_{c}"], dtype=np.int64) for c in
                              ("sender", "step", "index", "send_ns", "recv_ns",
                               "applied_step", "late")])
            rec.late = int(np.sum(tr["rx_late"]))
        rec.steps_done = int(tr["meta"].get("steps_done", 0))
        meta = tr["meta"]
        by = {str(k): int(v) for k, v in (meta.get("rejects") or {}).items()}
        if not by and meta.get("invalid"):
            by = {"unclassified": int(meta["invalid"])}     # written before reasons were kept
        rec.rejects.update(by)
        rec.extra = {k: v for k, v in tr.items() if k.startswith("ckpt_")}
        return rec


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """``arrays`` as ``.npz`` bytes (no pickle)."""
    buf = io.BytesIO()
    np.savez(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def load_trace(source: str | Path | bytes, *, max_bytes: int = DEFAULT_TRACE_BYTES
               ) -> dict[str, Any]:
    """Load a trace (path or ``.npz`` bytes) into a dict; ``meta`` is parsed from JSON.

    Read within ``max_bytes`` (:func:`~etswarm.protocol.archive.open_npz`: the file, each
    member and all members together; a reader that knows the plan passes
    :func:`~etswarm.agents.records.validate.trace_byte_limit`). Raises ``ValueError``
    (:class:`~etswarm.protocol.archive.ArchiveError` naming the member) for what is not a
    trace, ``OSError`` when the file cannot be opened. What the trace holds is checked by
    :func:`~etswarm.agents.records.validate.check_trace`."""
    with open_npz(source, max_bytes=max_bytes) as z:
        if "format" not in z or z.members["format"].dtype.kind != "U" or \
                str(z.read("format")) != TRACE_FORMAT:
            raise ArchiveError("not an etswarm trace (missing or wrong 'format')", "format")
        for k in ("agent", "role", "meta"):
            if k not in z or z.members[k].shape != ():
                raise ArchiveError(f"not an etswarm trace (no scalar {k!r})", k)
        out: dict[str, Any] = {k: z.read(k) for k in z.members}
    try:
        out["agent"] = int(out["agent"])
        out["role"] = str(out["role"])
        out["meta"] = _parse_meta(str(out["meta"]))
    except (ValueError, TypeError) as exc:
        raise ArchiveError(f"{exc}" if str(exc).startswith("meta") else
                           f"not an etswarm trace ({exc})") from None
    out["format"] = str(out["format"])
    return out


def _parse_meta(text: str) -> Any:
    """``meta``'s JSON (at most :data:`META_MAX_BYTES`; JSON nested beyond reason is not one
    we wrote)."""
    if len(text) > META_MAX_BYTES:
        raise ValueError(f"meta: {len(text)} characters, more than a trace's meta can be")
    try:
        return json.loads(text)
    except RecursionError:
        raise ValueError("meta: JSON nested too deep to be a trace's") from None
    except ValueError as exc:
        raise ValueError(f"meta: not JSON ({exc})") from None
