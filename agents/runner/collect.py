r"""Every agent's trace at the end of a run — also when some agents died or the run was cut short.

:func:`assemble_traces` takes, for each agent, the best record there is, and says which
(``sources``):

* ``"reply"`` — the trace the live agent sent in answer to the runner's query;
* ``"file"`` — the trace in the run directory: written by the agent itself on exit or at an
  injected kill, or, for a process killed from outside, its journal (:mod:`.journal`, appended
  every few seconds);
* ``"wire"`` — nothing on disk: rebuilt from what the runner heard. For a follower its event
  broadcasts (steps, indices, send times; its estimates stay NaN), for the leader the exact
  :math:`v(t_k) = E^k v(0)` of the plan (the leader is deterministic).

Every reply and record is checked before it counts (:mod:`etswarm.agents.records.validate`:
the agent it names, the run's id, digest and start, its shapes, values and counters); one that
fails is passed over for the next source and named in ``Assembled.rejected``.

Nothing an agent published is lost: a dead follower's broadcasts after its last checkpoint are
on the wire, and are added to its file trace too (``meta["tx_from_wire"]`` counts them).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etswarm.agents.records.trace import Rows, TraceRecorder, load_trace, npz_bytes
from etswarm.agents.records.validate import TraceSet, TraceSpec, check_trace, trace_byte_limit
from etswarm.agents.runner.monitor import EventRecord
from etswarm.protocol.problem import Problem

__all__ = ["assemble_traces", "Assembled", "wire_trace", "steps_reached", "trace_npz"]


def wire_trace(problem: Problem, agent: int, steps: int, events: list[EventRecord],
               meta: dict[str, Any]) -> dict[str, Any]:
    """A trace rebuilt from what the runner heard of ``agent`` (see the module docstring)."""
    rec = TraceRecorder(agent, steps=steps, n=problem.n, meta={**meta, "rebuilt_from": "wire"})
    if agent == 0:
        gen = problem.leader()
        rec.states[0] = gen.v
        for k in range(steps):
            rec.record_tx(k, k, 0)
            gen.advance()
            rec.states[k + 1] = gen.v
        rec.steps_done = steps
    else:
        seen: set[int] = set()
        for e in sorted((e for e in events if e.sender == agent), key=lambda e: e.step):
            if e.step not in seen:
                seen.add(e.step)
                rec.record_tx(e.step, e.index, e.send_ns)
        rec.steps_done = 0
    return load_trace(rec.to_npz_bytes())


def _add_wire_tx(tr: dict[str, Any], agent: int, events: list[EventRecord]) -> dict[str, Any]:
    """``tr`` with the broadcasts heard on the wire that it does not hold (after its last
    checkpoint) appended."""
    have = set(tr["tx_step"].tolist())
    extra = []
    for e in sorted((e for e in events if e.sender == agent), key=lambda e: e.step):
        if e.step not in have:          # one broadcast per step (a repeat is not news)
            have.add(e.step)
            extra.append(e)
    if not extra:
        return tr
    rec = TraceRecorder.from_trace(tr)
    for e in extra:
        rec.record_tx(e.step, e.index, e.send_ns)
    rows = rec.tx.array()
    rows = rows[np.argsort(rows[:, 0], kind="stable")]
    rec.tx = Rows.of([rows[:, j] for j in range(rows.shape[1])])
    rec.meta["tx_from_wire"] = len(extra)
    return load_trace(rec.to_npz_bytes())


@dataclass
class Assembled:
    """What :func:`assemble_traces` found: a trace for every agent, where each came from,
    and why the records refused were refused (one line each, naming the file or the reply)."""

    traces: dict[int, dict[str, Any]]
    sources: dict[int, str]
    rejected: dict[int, str] = field(default_factory=dict)
    ignored: list[str] = field(default_factory=list)


def _reply_trace(problem: Problem, i: int, raw: bytes, meta: dict[str, Any]
                 ) -> tuple[dict[str, Any] | None, str | None]:
    """Agent ``i``'s reply as its trace of this run, or why not."""
    try:
        tr = load_trace(raw, max_bytes=trace_byte_limit(problem, i))
    except (ValueError, KeyError, OSError) as exc:
        return None, f"agent {i}'s reply: {exc}"
    spec = TraceSpec(problem, i, meta.get("run_id"), meta.get("epoch_ns"),
                     meta.get("period_ns"), meta.get("window"))
    why = check_trace(tr, spec)
    return (tr, None) if why is None else (None, f"agent {i}'s reply: {why}")


def assemble_traces(problem: Problem, replies: dict[int, bytes], disk: TraceSet,
                    events: list[EventRecord], meta: dict[str, Any]) -> Assembled:
    """A trace for each agent ``0..N`` (module docstring): its reply, else its record on disk
    (``disk``, from :func:`~etswarm.agents.records.validate.read_agent_records`: checked), else
    the wire; every reply and record refused is named in ``rejected``. ``meta`` is the run's
    (run id, start, digest ...): replies are checked against it, wire traces carry it."""
    traces: dict[int, dict[str, Any]] = {}
    sources: dict[int, str] = {}
    rejected: dict[int, list[str]] = {i: list(v) for i, v in disk.rejected.items()}
    for i in range(problem.N + 1):
        tr = None
        if i in replies:
            tr, why = _reply_trace(problem, i, replies[i], meta)
            if tr is not None:
                sources[i] = "reply"
            else:
                rejected.setdefault(i, []).insert(0, why or f"agent {i}'s reply")
        if tr is None and i in disk.traces:
            tr, sources[i] = disk.traces[i], "file"
        if tr is None:
            tr, sources[i] = wire_trace(problem, i, problem.steps, events, meta), "wire"
        elif i > 0 and sources[i] == "file":
            tr = _add_wire_tx(tr, i, events)
        traces[i] = tr
    return Assembled(traces, sources, {i: "; ".join(v) for i, v in rejected.items() if v},
                     list(disk.ignored))


def steps_reached(tr: dict[str, Any]) -> int:
    """How many steps a trace's agent completed (its ``meta``, else its finite states)."""
    done = tr["meta"].get("steps_done")
    if done is not None:
        return int(done)
    states = tr["v"] if tr["role"] == "leader" else tr["eta"]
    ok = np.flatnonzero(np.isfinite(states).all(axis=1))
    return int(ok[-1]) if ok.size else 0


def trace_npz(tr: dict[str, Any]) -> bytes:
    """A trace dict (as :func:`load_trace` gives it) as ``.npz`` bytes again."""
    return npz_bytes({k: np.array(json.dumps(v)) if k == "meta" else np.asarray(v)
                      for k, v in tr.items()})
