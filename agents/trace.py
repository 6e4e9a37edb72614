"""An agent's trace: what it computed, sent, received and when — one ``.npz`` per agent.

The format is plain numpy (``np.load(path)``; no pickle). Every trace has

==================  ============  ==============================================================
key                 dtype/shape   meaning
==================  ============  ==============================================================
``format``          str           ``"etswarm-trace-1"``
``agent``           int           agent id (0 leader, 1..N followers)
``role``            str           ``"leader"`` or ``"follower"``
``meta``            str (JSON)    run id, pid, host, digest, steps, h, time scale, window, epoch,
                                  ``completed``, ``steps_done``, ``invalid`` messages, ``overruns``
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
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["TRACE_FORMAT", "TraceRecorder", "load_trace"]

TRACE_FORMAT = "etswarm-trace-1"


class TraceRecorder:
    """Collects one agent's trace in preallocated arrays and lists; :meth:`to_npz_bytes`."""

    def __init__(self, agent: int, *, steps: int, n: int, meta: dict[str, Any] | None = None):
        self.agent = int(agent)
        self.role = "leader" if agent == 0 else "follower"
        self.steps = int(steps)
        self.meta: dict[str, Any] = dict(meta or {})
        self.tick_late_ns = np.full(self.steps + 1, -1, dtype=np.int64)
        self.states = np.full((self.steps + 1, n), np.nan)  # eta (follower) or v (leader)
        self.tx: list[tuple[int, int, int]] = []
        self.tx_forced: list[bool] = []
        self.rx: list[tuple[int, int, int, int, int, int, bool]] = []
        self.steps_done = 0
        self.completed = False
        self.invalid = 0
        self.extra: dict[str, np.ndarray] = {}  # e.g. a follower's final own prediction

    def record_tx(self, step: int, index: int, send_ns: int, *, forced: bool = False) -> None:
        self.tx.append((step, index, send_ns))
        self.tx_forced.append(forced)

    def record_rx(self, sender: int, step: int, index: int, send_ns: int, recv_ns: int,
                  applied_step: int, *, late: bool | None = None) -> None:
        """``late`` defaults to "applied after its own step, or never"."""
        if late is None:
            late = applied_step < 0 or applied_step > step
        self.rx.append((sender, step, index, send_ns, recv_ns, applied_step, late))

    @property
    def late(self) -> int:
        return sum(1 for r in self.rx if r[6])

    def arrays(self) -> dict[str, np.ndarray]:
        meta = {**self.meta, "completed": self.completed, "steps_done": self.steps_done,
                "invalid": self.invalid}
        tx = np.array(self.tx, dtype=np.int64).reshape(-1, 3)
        out: dict[str, np.ndarray] = {
            "format": np.array(TRACE_FORMAT), "agent": np.array(self.agent),
            "role": np.array(self.role), "meta": np.array(json.dumps(meta)),
            "tick_late_ns": self.tick_late_ns,
            "tx_step": tx[:, 0], "tx_index": tx[:, 1], "tx_send_ns": tx[:, 2],
            "tx_forced": np.array(self.tx_forced, dtype=bool),
        }
        out.update(self.extra)
        if self.role == "leader":
            out["v"] = self.states
            return out
        rx = np.array([r[:6] for r in self.rx], dtype=np.int64).reshape(-1, 6)
        out.update({
            "eta": self.states, "rx_sender": rx[:, 0], "rx_step": rx[:, 1],
            "rx_index": rx[:, 2], "rx_send_ns": rx[:, 3], "rx_recv_ns": rx[:, 4],
            "rx_applied_step": rx[:, 5],
            "rx_late": np.array([r[6] for r in self.rx], dtype=bool),
        })
        return out

    def to_npz_bytes(self) -> bytes:
        buf = io.BytesIO()
        np.savez(buf, **self.arrays())  # type: ignore[arg-type]
        return buf.getvalue()


    @classmethod
    def from_trace(cls, tr: dict[str, Any]) -> TraceRecorder:
        """A recorder that continues the trace ``tr`` (from :func:`load_trace`): a restarted
        agent keeps one trace over all its lives."""
        states = tr["v"] if tr["role"] == "leader" else tr["eta"]
        rec = cls(tr["agent"], steps=states.shape[0] - 1, n=states.shape[1], meta=tr["meta"])
        rec.tick_late_ns[:] = tr["tick_late_ns"]
        rec.states[:] = states
        forced = tr.get("tx_forced", np.zeros(len(tr["tx_step"]), dtype=bool))
        rec.tx = list(zip(tr["tx_step"].tolist(), tr["tx_index"].tolist(),
                          tr["tx_send_ns"].tolist(), strict=True))
        rec.tx_forced = [bool(f) for f in forced]
        if rec.role == "follower":
            cols = [tr[f"rx_{c}"].tolist() for c in ("sender", "step", "index", "send_ns",
                                                     "recv_ns", "applied_step", "late")]
            rec.rx = [(*r[:6], bool(r[6])) for r in zip(*cols, strict=True)]
        rec.steps_done = int(tr["meta"].get("steps_done", 0))
        rec.invalid = int(tr["meta"].get("invalid", 0))
        rec.extra = {k: v for k, v in tr.items() if k.startswith("ckpt_")}
        return rec


def load_trace(source: str | Path | bytes) -> dict[str, Any]:
    """Load a trace (path or ``.npz`` bytes) into a dict; ``meta`` is parsed from JSON."""
    f = io.BytesIO(source) if isinstance(source, (bytes, bytearray)) else source
    with np.load(f, allow_pickle=False) as z:
        if "format" not in z or str(z["format"]) != TRACE_FORMAT:
            raise ValueError("not an etswarm trace (missing or wrong 'format')")
        out: dict[str, Any] = {k: z[k] for k in z.files}
    out["agent"] = int(out["agent"])
    out["role"] = str(out["role"])
    out["meta"] = json.loads(str(out["meta"]))
    out["format"] = str(out["format"])
    return out
