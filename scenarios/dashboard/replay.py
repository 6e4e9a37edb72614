"""A finished run played back through the live dashboard: :class:`Replay`.

The run directory holds what the live view was made of: every follower's broadcasts (its
trace: step, index and send time of each), the agents' telemetry with its receive times
(``telemetry.csv``), and the start (each trace's ``meta``). :class:`Replay` puts them on one
time line and feeds a :class:`~etswarm.agents.runner.monitor.SwarmMonitor` up to a chosen instant,
so the same :class:`~etswarm.scenarios.dashboard.state.DashboardModel` and
:func:`~etswarm.scenarios.dashboard.render.render` show it, at any speed, paused, or after a seek.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass
from pathlib import Path

from etswarm.agents.records.rundir import RunDirectory
from etswarm.agents.runner.monitor import EventRecord, SwarmMonitor
from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.wire.keys import key
from etswarm.protocol.wire.messages import StartMessage, TelemetryMessage, vector_size
from etswarm.scenarios.dashboard.state import DashboardModel, Snapshot, report_verdict
from etswarm.scenarios.report.rebuild import (
    open_plan,
    read_report_json,
    read_telemetry,
    read_traces,
)

__all__ = ["Replay", "ReplayClock", "load_replay"]


@dataclass(frozen=True)
class _Item:
    t_ns: int
    event: EventRecord | None = None
    telemetry: TelemetryMessage | None = None


class _ReplayMonitor(SwarmMonitor):
    """A monitor whose broadcasts come decoded from the records (``poll`` hands them over)."""

    def __init__(self, run_id: str):
        super().__init__(run_id)
        self.pending: list[EventRecord] = []

    def poll(self) -> list[EventRecord]:
        new, self.pending = self.pending, []
        self.events += new
        return new


class Replay:
    """The time line of a recorded run; :meth:`snapshot_at` is the dashboard at ``t_ns``."""

    def __init__(self, run_id: str, problem: Problem, start: StartMessage | None,
                 items: list[_Item], completed: dict[int, bool],
                 verdict: tuple[str | None, str | None] = (None, None)):
        self.run_id, self.problem, self.start = run_id, problem, start
        self.verdict = verdict            # the report's, shown at the end
        self._bound: tuple[InterEventBound | None, str] | None = None
        self.items = sorted(items, key=lambda it: it.t_ns)
        self._times = [it.t_ns for it in self.items]
        self.completed = completed
        self.t_first = self._times[0] if self._times else 0
        self.t_last = self._times[-1] if self._times else 0
        self.reset()

    @property
    def duration_ns(self) -> int:
        return self.t_last - self.t_first

    def reset(self) -> None:
        """Back to the beginning (a new monitor and model)."""
        self.monitor = _ReplayMonitor(self.run_id)
        self.monitor.start = self.start
        for i in range(self.problem.N + 1):
            self.monitor.presence.on_change(key(self.run_id, "alive", i), True)
            self.monitor.presence.on_change(key(self.run_id, "ready", i), True)
        self.model = DashboardModel(self.problem, self.monitor, source="replay")
        self.model.set_verdict(*self.verdict)
        if self._bound is not None:
            self.model.set_bound(*self._bound)
        self._fed = 0

    def set_bound(self, bound: InterEventBound | None, note: str) -> None:
        """Theorem 3's bound, for this model and every one after a seek back."""
        self._bound = (bound, note)
        self.model.set_bound(bound, note)

    def feed_to(self, t_ns: int) -> None:
        """Hand the monitor everything recorded up to ``t_ns`` (seeking back replays from the
        beginning)."""
        stop = bisect.bisect_right(self._times, t_ns)
        if stop < self._fed:
            self.reset()
        mon = self.monitor
        for it in self.items[self._fed:stop]:
            if it.event is not None:
                mon.pending.append(it.event)
            elif it.telemetry is not None:
                mon.telemetry[it.telemetry.sender] = it.telemetry
                mon.telemetry_log.append((it.t_ns, it.telemetry))
        self._fed = max(self._fed, stop)
        if t_ns >= self.t_last:
            for i, ok in self.completed.items():
                if not ok:
                    mon.presence.on_change(key(self.run_id, "alive", i), False)
            self.model.finish(t_ns)       # the end of the record: the run's clock stops

    def snapshot_at(self, t_ns: int, source: str = "replay") -> Snapshot:
        self.feed_to(t_ns)
        self.model.source = source
        return self.model.snapshot(t_ns)


class ReplayClock:
    """Where a replay is on its time line, in integer nanoseconds (a Unix time in ns, about
    1.8e18, is beyond a float's 53 bits: kept as a float it lands up to 128 ns off, and the last
    record — the end of the run — would never be reached). ``advance`` moves it by wall time
    times ``speed`` (not while ``paused``); ``seek`` by a fraction of the run; both stop at the
    ends."""

    def __init__(self, replay: Replay, speed: float = 1.0):
        self.first, self.last = replay.t_first, replay.t_last
        self.speed = speed
        self.t_ns = self.first

    @property
    def at_end(self) -> bool:
        return self.t_ns >= self.last

    def _clamp(self, t_ns: int) -> int:
        return min(max(t_ns, self.first), self.last)

    def advance(self, wall_s: float, *, paused: bool = False) -> int:
        if not paused:
            self.t_ns = self._clamp(self.t_ns + round(wall_s * 1e9 * self.speed))
        return self.t_ns

    def seek(self, fraction: float) -> int:
        self.t_ns = self._clamp(self.t_ns + round(fraction * (self.last - self.first)))
        return self.t_ns


def load_replay(path: str | Path) -> Replay:
    """The time line of the run directory at ``path``."""
    d = RunDirectory(path)
    problem = open_plan(Path(path))
    ts = read_traces(Path(path), problem)             # checked (records.validate)
    traces = ts.traces
    if not traces:
        raise SpecError("the run directory holds no agent trace to replay", source=str(path))
    meta = next(iter(traces.values()))["meta"]
    start = StartMessage(int(meta["epoch_ns"]), int(meta["steps"]), float(meta["period_ns"]),
                         float(meta["window"]), int(meta["digest"], 16)) \
        if "period_ns" in meta else None
    items: list[_Item] = []
    size = vector_size(problem.n)
    for i, t in traces.items():
        if i == 0:
            continue
        for step, index, send in zip(t["tx_step"], t["tx_index"], t["tx_send_ns"], strict=True):
            items.append(_Item(int(send), event=EventRecord(i, int(step), int(index), int(send),
                                                            int(send), size)))
    for recv, msg in read_telemetry(d, problem, ts, []):
        items.append(_Item(int(recv), telemetry=msg))
    completed = {i: bool(t["meta"].get("completed")) for i, t in traces.items()}
    return Replay(str(meta.get("run_id", "replay")), problem, start, items, completed,
                  _verdict(d.path / "report.json"))


def _verdict(path: Path) -> tuple[str | None, str | None]:
    """The verdict of the run's report, if it has one that can be read."""
    if not (path.exists() or path.is_symlink()):
        return None, None
    try:        # bounded: a link to /dev/zero, a FIFO, JSON nested 100000 deep are no report
        report = read_report_json(path.parent)
    except SpecError:
        return None, None
    return report_verdict(report) if isinstance(report, dict) else (None, None)
