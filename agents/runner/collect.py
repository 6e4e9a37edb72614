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

Nothing an agent published is lost: a dead follower's broadcasts after its last checkpoint are
on the wire, and are added to its file trace too (``meta["tx_from_wire"]`` counts them).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import numpy as np

from etswarm.agents.records.journal import journal_path, read_journal
from etswarm.agents.records.trace import Rows, TraceRecorder, load_trace, npz_bytes
from etswarm.agents.runner.monitor import EventRecord
from etswarm.protocol.problem import Problem

__all__ = ["assemble_traces", "wire_trace", "steps_reached", "trace_npz"]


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


def _from_disk(path: Path) -> dict[str, Any] | None:
    """The trace at ``path`` or in its journal (:mod:`.journal`), whichever got further (the
    file wins a tie: it is whole); ``None`` if neither is readable."""
    best = None
    for read in (load_trace, read_journal):
        p = path if read is load_trace else journal_path(path)
        if not p.is_file():
            continue
        try:
            tr = read(p)
        except (ValueError, KeyError, OSError, zipfile.BadZipFile):
            continue
        if best is None or steps_reached(tr) > steps_reached(best):
            best = tr
    return best


def assemble_traces(problem: Problem, steps: int, replies: dict[int, bytes],
                    files: dict[int, Path], events: list[EventRecord],
                    meta: dict[str, Any]) -> tuple[dict[int, dict[str, Any]], dict[int, str]]:
    """``(traces, sources)`` for agents ``0..N`` (module docstring); ``files[i]`` is where agent
    ``i``'s trace would be in the run directory."""
    traces: dict[int, dict[str, Any]] = {}
    sources: dict[int, str] = {}
    for i in range(problem.N + 1):
        tr = None
        if i in replies:
            try:
                tr, sources[i] = load_trace(replies[i]), "reply"
            except (ValueError, KeyError, OSError):
                tr = None
        if tr is None and files.get(i) is not None:
            tr = _from_disk(files[i])
            if tr is not None:
                sources[i] = "file"
        if tr is None:
            tr, sources[i] = wire_trace(problem, i, steps, events, meta), "wire"
        elif i > 0 and sources[i] == "file":
            tr = _add_wire_tx(tr, i, events)
        traces[i] = tr
    return traces, sources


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
