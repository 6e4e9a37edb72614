"""What a trace must be to be used: its agent, its run, its plan, its shapes, its values.

A run directory is read long after the run, by a person who may have copied, truncated or
edited it, or by a command pointed at the wrong directory. A trace that is used unchecked can
make a confident wrong report (an ``eta`` of all NaN is a follower without estimates, not one
that matched; agent 2's file holding agent 1's trace is not agent 2). Every trace a report,
a replay or a figure uses passes :func:`check_trace` first, against a :class:`TraceSpec` of what
the plan and the run imply:

* **who**: ``format`` is a trace's, ``agent`` is the agent whose file (or reply) it is and is an
  agent of the plan, ``role`` is that agent's;
* **which run**: ``meta`` is a JSON object whose ``digest`` is the plan's, ``run_id`` the run's,
  ``steps`` the plan's K, and whose start (``epoch_ns``, ``period_ns``, ``window``) is the run's
  when that is known;
* **shapes**: ``tick_late_ns`` (K+1,), ``eta``/``v`` (K+1, n), ``eta_hat`` (n,), the ``tx_*``
  columns of one length m <= K+1, the ``rx_*`` columns of one length at most (K+1) times the
  agent's in-neighbours (twice, for a restarted agent);
* **values**: steps and senders within the run (``tx_step``, ``rx_step`` in 0..K,
  ``rx_applied_step`` in -2..K, ``rx_sender`` an in-neighbour), and the estimates finite
  wherever the agent was alive (rows ``from``..``to`` of each of its lives, up to
  ``steps_done``) until it diverged: a row may become non-finite only after a row beyond
  :data:`DIVERGED` (float64 cannot jump from a finite estimate to NaN in one step otherwise);
* **counters within the run**: ``steps_done`` an integer in 0..K, ``invalid`` and the
  ``rejects`` counts non-negative integers, the kill and rejoin steps in 0..K, ``completed`` a
  boolean.

:func:`trace_byte_limit` is what the plan allows a trace to occupy (the bound its reader is
given before it reads a byte, :mod:`etswarm.protocol.archive`). A failed check is one line
that names the field and what was wrong; the caller names the file.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeGuard

import numpy as np

from etswarm.agents.records.journal import journal_path, read_journal
from etswarm.agents.records.trace import META_MAX_BYTES, TRACE_FORMAT, load_trace
from etswarm.protocol.archive import describe_os_error
from etswarm.protocol.problem import Problem

__all__ = ["TraceSpec", "TraceSet", "check_trace", "read_agent_records", "trace_byte_limit",
           "journal_byte_limit", "run_identity", "DIVERGED"]

#: an estimate beyond this has diverged (the wire's magnitude limit): later rows may overflow
DIVERGED = 1e150
_INT_KINDS = "iu"


@dataclass(frozen=True)
class TraceSpec:
    """What agent ``agent``'s trace of a run of ``problem`` must be (module docstring); the
    run's ``run_id`` and start (``epoch_ns``, ``period_ns``, ``window``) when known."""

    problem: Problem
    agent: int
    run_id: str | None = None
    epoch_ns: int | None = None
    period_ns: float | None = None
    window: float | None = None

    @property
    def steps(self) -> int:
        return int(self.problem.steps)


def _rx_rows(problem: Problem, agent: int) -> int:
    """The most receptions agent ``agent`` can record: one per in-neighbour and step, twice
    over for an agent that lived twice (a restart)."""
    if agent == 0:
        return 0
    return 2 * (problem.steps + 1) * max(1, len(problem.in_neighbours(agent)))


def trace_byte_limit(problem: Problem, agent: int) -> int:
    """The largest ``.npz`` agent ``agent``'s trace of ``problem`` can be: its arrays at the
    run's K, n and in-neighbours (broadcasts and receptions at most once per step and sender,
    twice for a restarted agent), its checkpoint, a ``meta`` of up to 1 MiB, and the archive's
    own headers."""
    k1, n, N = problem.steps + 1, problem.n, problem.N
    states = 8 * k1 * (n + 1)                          # eta or v, and tick_late_ns
    tx = 2 * k1 * (3 * 8 + 1)
    rx = _rx_rows(problem, agent) * (6 * 8 + 1)
    ckpt = 8 * (N + 2) * (n + 2) * (n + 4) + 8 * n
    return states + tx + rx + ckpt + META_MAX_BYTES + (64 << 10)


def journal_byte_limit(problem: Problem, agent: int) -> int:
    """The largest journal (:mod:`.journal`) of the same trace: its rows once each, and a
    ``meta`` record at every checkpoint (64 MiB of them: a day of checkpoints every 2 s)."""
    return trace_byte_limit(problem, agent) + (64 << 20)


def _is_int(x: Any) -> TypeGuard[int]:
    return isinstance(x, int) and not isinstance(x, bool)


def _is_number(x: Any) -> TypeGuard[float]:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _shown(x: Any) -> str:
    text = repr(x)
    return text if len(text) <= 40 else text[:37] + "..."


def _check_meta(meta: Any, spec: TraceSpec) -> str | None:
    if not isinstance(meta, dict):
        return f"meta: must be a JSON object, got {type(meta).__name__}"
    K = spec.steps
    digest = meta.get("digest")
    want = f"{spec.problem.digest:016x}"
    if digest != want:
        return (f"meta.digest: {_shown(digest)} is not the plan's ({want}): a trace of another "
                "scenario or run")
    if spec.run_id is not None and meta.get("run_id") != spec.run_id:
        return f"meta.run_id: {_shown(meta.get('run_id'))} is not the run's ({spec.run_id!r})"
    if not isinstance(meta.get("run_id"), str):
        return f"meta.run_id: must be a string, got {_shown(meta.get('run_id'))}"
    if meta.get("steps") != K or not _is_int(meta.get("steps")):
        return f"meta.steps: {_shown(meta.get('steps'))} is not the plan's {K} steps"
    done = meta.get("steps_done")
    if not _is_int(done) or not 0 <= done <= K:
        return f"meta.steps_done: {_shown(done)} is not a number of steps in 0..{K}"
    for name, value in (("epoch_ns", spec.epoch_ns), ("period_ns", spec.period_ns),
                        ("window", spec.window)):
        got = meta.get(name)
        if not _is_number(got) or (name != "epoch_ns" and got <= 0):
            return f"meta.{name}: must be a finite number > 0, got {_shown(got)}"
        if value is not None and got != value:
            return f"meta.{name}: {_shown(got)} is not the run's ({value!r})"
    if not (0 < meta["window"] <= 1):
        return f"meta.window: must be in (0, 1], got {_shown(meta['window'])}"
    if not _is_number(meta.get("time_scale")) or meta["time_scale"] <= 0:
        return f"meta.time_scale: must be a finite number > 0, got {_shown(meta.get('time_scale'))}"
    if "completed" in meta and not isinstance(meta["completed"], bool):
        return f"meta.completed: must be true or false, got {_shown(meta['completed'])}"
    if meta.get("completed") and done != K:
        return f"meta.completed: true, but meta.steps_done is {done} of {K}"
    inv = meta.get("invalid", 0)
    if not _is_int(inv) or inv < 0:
        return f"meta.invalid: must be a count >= 0, got {_shown(inv)}"
    rej = meta.get("rejects") or {}
    if not isinstance(rej, dict) or not all(isinstance(k, str) and _is_int(v) and v >= 0
                                            for k, v in rej.items()):
        return "meta.rejects: must map reasons to counts >= 0"
    for name in ("killed_at_step", "rejoined_at_step", "diverged_at_step"):
        x = meta.get(name)
        if x is not None and (not _is_int(x) or not 0 <= x <= K):
            return f"meta.{name}: {_shown(x)} is not a step in 0..{K}"
    return _check_lives(meta.get("incarnations"), K)


def _check_lives(lives: Any, K: int) -> str | None:
    if lives is None:
        return None
    if not isinstance(lives, list) or not lives or not all(
            isinstance(x, dict) and _is_int(x.get("from")) and 0 <= x["from"] <= K
            and (x.get("to") is None or (_is_int(x["to"]) and x["from"] <= x["to"] <= K))
            for x in lives):
        return "meta.incarnations: must be a list of {from, to} step ranges within the run"
    return None


def _lives(meta: dict[str, Any]) -> list[tuple[int, int]]:
    """The rows the agent computed: ``from``..``to`` of each life, the last up to
    ``steps_done``."""
    done = int(meta["steps_done"])
    lives = meta.get("incarnations") or [{"from": 0, "to": None}]
    out = []
    for x in lives:
        end = done if x.get("to") is None else int(x["to"])
        if end >= int(x["from"]):
            out.append((int(x["from"]), min(end, done)))
    return out


def _check_column(tr: Mapping[str, Any], name: str, length: int | None, kinds: str
                  ) -> tuple[int, str | None]:
    a = tr.get(name)
    if not isinstance(a, np.ndarray):
        return 0, f"{name}: missing"
    if a.ndim != 1 or a.dtype.kind not in kinds or (length is not None and a.shape[0] != length):
        want = f"({length},)" if length is not None else "one dimension"
        return 0, f"{name}: is {a.dtype} of shape {a.shape}; the run's has {want}"
    return int(a.shape[0]), None


def _check_table(tr: Mapping[str, Any], prefix: str, columns: Iterable[tuple[str, str]],
                 limit: int) -> str | None:
    """The ``prefix_*`` columns: one length, at most ``limit`` rows."""
    length = None
    for col, kinds in columns:
        m, why = _check_column(tr, f"{prefix}_{col}", length, kinds)
        if why:
            return why
        length = m
    if length is not None and length > limit:
        return (f"{prefix}_step: {length} rows, more than the {limit} the run can have "
                "(one per step and sender)")
    return None


def _check_range(a: np.ndarray, name: str, lo: int, hi: int) -> str | None:
    if a.size and (int(a.min()) < lo or int(a.max()) > hi):
        bad = a[(a < lo) | (a > hi)][0]
        return f"{name}: {int(bad)} is not within {lo}..{hi}"
    return None


def _check_states(states: np.ndarray, name: str, meta: dict[str, Any]) -> str | None:
    """Finite where the agent was alive, until it diverged (module docstring)."""
    for a, b in _lives(meta):
        block = states[a:b + 1]
        bad = ~np.isfinite(block).all(axis=1)
        if not bad.any():
            continue
        k = int(np.argmax(bad))
        with np.errstate(invalid="ignore"):
            before = float(np.max(np.abs(block[k - 1]))) if k > 0 else 0.0
        if not before > DIVERGED:
            return (f"{name}: not finite at step {a + k}, although the agent computed steps "
                    f"{a}..{b} (meta.steps_done = {meta['steps_done']}) and had not diverged")
    return None


def check_trace(tr: Mapping[str, Any], spec: TraceSpec) -> str | None:
    """``None`` if ``tr`` (as :func:`~.trace.load_trace` gives it) is agent ``spec.agent``'s
    trace of this run, else what is wrong (one line, naming the field)."""
    p, i, K = spec.problem, spec.agent, spec.steps
    if tr.get("format") != TRACE_FORMAT:
        return f"format: {_shown(tr.get('format'))} is not {TRACE_FORMAT!r}"
    agent = tr.get("agent")
    if not _is_int(agent) or agent != i:
        return (f"agent: says {_shown(agent)}, but this is agent {i}'s trace (a copy of "
                "another agent's?)")
    if not 0 <= i <= p.N:
        return f"agent: {i} is not an agent of the plan (0..{p.N})"
    role = "leader" if i == 0 else "follower"
    if tr.get("role") != role:
        return f"role: {_shown(tr.get('role'))} is not agent {i}'s ({role})"
    why = _check_meta(tr.get("meta"), spec)
    if why:
        return why
    meta = tr["meta"]
    m, why = _check_column(tr, "tick_late_ns", K + 1, _INT_KINDS)
    if why:
        return why
    why = _check_table(tr, "tx", (("step", _INT_KINDS), ("index", _INT_KINDS),
                                  ("send_ns", _INT_KINDS), ("forced", "b" + _INT_KINDS)),
                       K + 1)
    if why or (why := _check_range(np.asarray(tr["tx_step"]), "tx_step", 0, K)):
        return why
    name = "v" if i == 0 else "eta"
    states = tr.get(name)
    if not isinstance(states, np.ndarray) or states.shape != (K + 1, p.n) or \
            states.dtype.kind != "f":
        got = f"{states.dtype} of shape {states.shape}" if isinstance(states, np.ndarray) \
            else "missing"
        return f"{name}: is {got}; the run's is float of shape ({K + 1}, {p.n})"
    why = _check_states(states, name, meta)
    if why or i == 0:
        return why
    hat = tr.get("eta_hat")
    if hat is not None and (not isinstance(hat, np.ndarray) or hat.shape != (p.n,)):
        return f"eta_hat: is of shape {np.shape(hat)}; the run's is ({p.n},)"
    why = _check_table(tr, "rx", (("sender", _INT_KINDS), ("step", _INT_KINDS),
                                  ("index", _INT_KINDS), ("send_ns", _INT_KINDS),
                                  ("recv_ns", _INT_KINDS), ("applied_step", _INT_KINDS),
                                  ("late", "b" + _INT_KINDS)), _rx_rows(p, i))
    if why:
        return why
    senders = np.asarray(tr["rx_sender"])
    allowed = np.array(sorted(p.in_neighbours(i)), dtype=np.int64)
    stray = senders[~np.isin(senders, allowed)]
    if stray.size:
        return (f"rx_sender: {int(stray[0])} is not an in-neighbour of follower {i} "
                f"({', '.join(map(str, allowed.tolist()))})")
    return (_check_range(np.asarray(tr["rx_step"]), "rx_step", 0, K)
            or _check_range(np.asarray(tr["rx_applied_step"]), "rx_applied_step", -2, K))


def run_identity(metas: Mapping[int, Any], key_run_id: str | None
                 ) -> tuple[str | None, int | None, float | None, float | None]:
    """The run's ``(run_id, epoch_ns, period_ns, window)`` as the run directory tells them:
    the run id of its ``control.key`` when there is one, else the one most traces give (the
    lowest agent id breaks a tie); the start that most traces of that run give."""
    ok = {i: m for i, m in metas.items() if isinstance(m, dict)}
    run_id = key_run_id
    if run_id is None:
        ids = Counter(m.get("run_id") for _, m in sorted(ok.items())
                      if isinstance(m.get("run_id"), str))
        run_id = ids.most_common(1)[0][0] if ids else None
    starts = Counter((m.get("epoch_ns"), m.get("period_ns"), m.get("window"))
                     for _, m in sorted(ok.items()) if m.get("run_id") == run_id
                     and all(_is_number(m.get(k)) for k in ("epoch_ns", "period_ns", "window")))
    if not starts:
        return run_id, None, None, None
    epoch, period, window = starts.most_common(1)[0][0]
    return run_id, epoch, period, window


@dataclass
class TraceSet:
    """The agents' records in a run directory's ``agents/``, each checked
    (:func:`read_agent_records`): ``traces`` the valid ones by agent (of an agent's file and
    journal, the one that got further; the file wins a tie), ``sources`` where each came from
    (``file`` or ``journal``), ``rejected`` one line per record refused (``agents/agent-2.npz:
    agent: says 1, ...``) by agent id, ``ignored`` the lines of files that are no agent's of
    the plan, and the run's identity they were checked against."""

    traces: dict[int, dict[str, Any]]
    sources: dict[int, str]
    rejected: dict[int, list[str]]
    ignored: list[str]
    run_id: str | None
    epoch_ns: int | None
    period_ns: float | None
    window: float | None

    def reason(self, agent: int) -> str:
        """Why agent ``agent`` has no valid record (``agents/agent-<i>.npz: missing``)."""
        lines = self.rejected.get(agent)
        return "; ".join(lines) if lines else f"agents/agent-{agent}.npz: missing"


def _where(path: Path) -> str:
    return f"{path.parent.name}/{path.name}"


def _load(path: Path, read: Callable[[Path], dict[str, Any]]) -> tuple[dict[str, Any] | None,
                                                                       str | None]:
    try:
        return read(path), None
    except OSError as exc:
        return None, f"{_where(path)}: cannot be read: {describe_os_error(exc)}"
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        why = str(exc).removeprefix(f"{path}: ")          # named once (the journal names it)
        return None, f"{_where(path)}: {why}"


def read_agent_records(agents: Path, problem: Problem, *, run_id: str | None = None,
                       start: tuple[int, float, float] | None = None) -> TraceSet:
    """Every agent's trace file and journal under ``agents`` (``RUN/agents``), read within the
    plan's limits (:func:`trace_byte_limit`) and checked (:func:`check_trace`) against the run:
    its ``run_id`` and ``start`` (epoch_ns, period_ns, window) when given, else as the records
    themselves tell (:func:`run_identity`)."""
    found: dict[int, list[tuple[str, Path, dict[str, Any]]]] = {}
    rejected: dict[int, list[str]] = {}
    ignored: list[str] = []
    for i in range(problem.N + 1):
        path = agents / f"agent-{i}.npz"
        limit = trace_byte_limit(problem, i)
        expect = (i, problem.steps, problem.n)
        for kind, p, read in (
                ("file", path, lambda q, lim=limit: load_trace(q, max_bytes=lim)),
                ("journal", journal_path(path),
                 lambda q, lim=limit, e=expect: read_journal(
                     q, max_bytes=journal_byte_limit(problem, e[0]), expect=e))):
            if not (p.exists() or p.is_symlink()):
                continue
            tr, why = _load(p, read)
            if tr is None:
                rejected.setdefault(i, []).append(why or f"{_where(p)}: unreadable")
            else:
                found.setdefault(i, []).append((kind, p, tr))
    try:
        others = sorted(agents.glob("agent-*.npz"))
    except OSError:
        others = []
    for p in others:
        tail = p.name[len("agent-"):-len(".npz")]
        if not (tail.isdigit() and int(tail) <= problem.N):
            ignored.append(f"{_where(p)}: no agent of the plan (0..{problem.N}) has this name; "
                           "it is not read")
    metas = {i: recs[0][2].get("meta") for i, recs in found.items()}
    rid, epoch, period, window = (run_id, *start) if start is not None else \
        run_identity(metas, run_id)
    traces: dict[int, dict[str, Any]] = {}
    sources: dict[int, str] = {}
    for i, recs in found.items():
        spec = TraceSpec(problem, i, rid, epoch, period, window)
        for kind, p, tr in recs:
            why = check_trace(tr, spec)
            if why is not None:
                rejected.setdefault(i, []).append(f"{_where(p)}: {why}")
            elif i not in traces or int(tr["meta"]["steps_done"]) > \
                    int(traces[i]["meta"]["steps_done"]):
                traces[i], sources[i] = tr, kind
    return TraceSet(traces, sources, rejected, ignored, rid, epoch, period, window)
