"""What the live dashboard shows, as data: :class:`Snapshot`, built by :class:`DashboardModel`.

The model reads only what a run already puts on the wire — the event broadcasts, the agents'
telemetry (a few times a second) and their liveliness — through a
:class:`~etswarm.agents.runner.monitor.SwarmMonitor`, plus the run's
:class:`~etswarm.protocol.problem.Problem` (from the plan) and Theorem 3's bound. From those it
derives, per follower: events and their rate, the last and smallest inter-event step, the bound
:math:`s(k,h)` (eq. (34a)) now and the smallest margin :math:`s^i_l - s(k_{l+1},h)` over the
intervals it has seen (a violation is a margin :math:`\\le 0`), the error
:math:`\\|\\eta_i(t_k) - v(t_k)\\|` (with :math:`v(t_k) = e^{Shk}v(0)` computed here: the leader
is deterministic), the threshold :math:`f_i(t_k)`, deadline misses, delivery latency and the
messages it refused (its telemetry's ``rejects``; the run's total adds the leader's and what the
watching monitor refused itself), and how far it is from the swarm's normal (its *deviation*,
a robust z-score: :mod:`.outliers`). The snapshot is plain data; :mod:`.render` renders it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.protocol.pacing import Pacing
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.triggers import Trigger
from etswarm.protocol.wire.messages import vector_size
from etswarm.scenarios.dashboard.outliers import UNUSUAL, deviation

__all__ = ["FollowerRow", "Alert", "Snapshot", "DashboardModel", "TREND_POINTS",
           "report_verdict"]

#: samples kept for each trend (one per refresh)
TREND_POINTS = 240
#: recent event steps kept per follower for the event strip
RECENT_EVENTS = 64


@dataclass(frozen=True)
class FollowerRow:
    """One follower, as the dashboard shows it (``None``: not known yet)."""

    id: int
    events: int                    # after t0
    rate: float | None             # events per model second
    last_step: int | None          # the last inter-event step
    min_step: int | None           # the smallest inter-event step
    bound: float | None            # s(k, h) at the current step
    margin: float | None           # the smallest s - s(k_end, h) seen
    violations: int
    error: float | None            # ||eta_i(t_k) - v(t_k)||
    threshold: float | None        # f_i(t_k)
    misses: int
    lat_p50_us: float | None
    lat_p99_us: float | None
    state: str                     # "waiting", "ready", "running", "done", "dead"
    step: int                      # its own step
    recent: tuple[int, ...] = ()   # its recent event steps
    rejects: int = 0               # messages it refused (inbound filter), all reasons
    deviation: float = 0.0         # how far from the swarm's normal (.outliers: robust z)

    @property
    def unusual(self) -> bool:
        """Needs attention: a bound violation, dead, or unlike the rest of the swarm."""
        return bool(self.violations) or self.state == "dead" or self.deviation >= UNUSUAL


@dataclass(frozen=True)
class Alert:
    """A notable moment: ``level`` is ``"warning"`` or ``"critical"``; ``wall`` a Unix time."""

    wall: float
    level: str
    text: str


@dataclass(frozen=True)
class Snapshot:
    """Everything one frame of the dashboard shows."""

    scenario: str
    run_id: str
    source: str                    # "live", "watch", "replay x2" ...
    phase: str                     # starting, running, done, ended (the runner left)
    step: int                      # the slowest running agent's step
    steps: int
    h: float
    time_scale: float | None
    elapsed_s: float | None
    eta_s: float | None
    agents: int
    ready: int
    alive: int
    broadcasts: int                # event broadcasts after t0
    periodic: int                  # what periodic broadcasting would have sent by now
    message_bytes: int
    rows: tuple[FollowerRow, ...]
    violations: int
    misses: int
    dead: int
    error_trend: tuple[float, ...]
    broadcast_trend: tuple[int, ...]
    bound_note: str
    alerts: tuple[Alert, ...] = ()
    joined_at: int | None = None   # the step a late watcher joined at
    wall: float = field(default_factory=time.time)
    rejects: int = 0               # messages refused: every agent's, and the watcher's own
    fastest: int | None = None     # the fastest agent's step
    verdict: str | None = None     # the report's verdict, once the run is over and reported
    verdict_reason: str | None = None

    @property
    def saving(self) -> float | None:
        return 1.0 - self.broadcasts / self.periodic if self.periodic else None

    @property
    def max_error(self) -> float | None:
        errs = [r.error for r in self.rows if r.error is not None]
        return max(errs) if errs else None


class DashboardModel:
    """Turns a monitor's view of a run into :class:`Snapshot` s (call :meth:`snapshot` a few
    times a second; it consumes the broadcasts heard since the last call)."""

    def __init__(self, problem: Problem, monitor: SwarmMonitor, *, source: str = "live",
                 bound: InterEventBound | None = None, time_scale: float | None = None):
        self.problem, self.monitor, self.source = problem, monitor, source
        self.bound = bound
        self.bound_note = "Theorem 3: computing the bound ..."
        self.time_scale = time_scale
        N = problem.N
        self.last_event = np.full(N, -1, dtype=np.int64)
        self.events = np.zeros(N, dtype=np.int64)
        self.last_inter = np.zeros(N, dtype=np.int64)
        self.min_inter = np.zeros(N, dtype=np.int64)
        self.margin = np.full(N, np.inf)
        self.violations = np.zeros(N, dtype=np.int64)
        self.recent = [deque(maxlen=RECENT_EVENTS) for _ in range(N)]
        self._pending: list[tuple[int, int, int]] = []   # (follower, interval, end step)
        self.error_trend: deque[float] = deque(maxlen=TREND_POINTS)
        self.broadcast_trend: deque[int] = deque(maxlen=TREND_POINTS)
        self.alerts: deque[Alert] = deque(maxlen=50)
        self._v: dict[int, np.ndarray] = {}
        self._known_dead: set[int] = set()
        self._misses_seen = np.zeros(N + 1, dtype=np.int64)
        self._rejects_seen = np.zeros(N + 2, dtype=np.int64)   # agents 0..N, then the monitor
        self.joined_at: int | None = None
        self.phase = "starting"
        self._ended_ns: int | None = None
        groups: dict[Trigger, list[int]] = {}      # followers by trigger (equal ones together)
        for j, trig in enumerate(problem.triggers):
            groups.setdefault(trig, []).append(j)
        self._trigger_groups = {t: np.array(js) for t, js in groups.items()}
        self.verdict: str | None = None
        self.verdict_reason: str | None = None

    def set_bound(self, bound: InterEventBound | None, note: str) -> None:
        self.bound, self.bound_note = bound, note

    def clear_alerts(self) -> None:
        self.alerts.clear()

    # -- helpers ----------------------------------------------------------------------------------
    def _v_at(self, k: int) -> np.ndarray:
        v = self._v.get(k)
        if v is None:
            if len(self._v) > 4096:
                self._v.clear()
            v = self._v[k] = np.linalg.matrix_power(self.problem.E, k) @ self.problem.v0
        return v

    def _alert(self, level: str, text: str) -> None:
        self.alerts.appendleft(Alert(time.time(), level, text))

    def _rejects_alert(self, slot: int, count: int, who: str) -> None:
        """A warning at the first refused message of ``who``, then at each doubling."""
        if count and count >= 2 * self._rejects_seen[slot]:
            self._alert("warning", f"{who} refused {count} message(s) so far (forged, "
                                   "malformed or replayed)")
            self._rejects_seen[slot] = count

    def _take_events(self) -> None:
        for e in self.monitor.poll():
            i = e.sender - 1
            if not 0 <= i < self.problem.N:
                continue
            self.recent[i].append(e.step)
            last = int(self.last_event[i])
            if e.step > 0 and last >= 0 and e.step > last:
                s = e.step - last
                self.events[i] += 1
                self.last_inter[i] = s
                self.min_inter[i] = s if not self.min_inter[i] else min(self.min_inter[i], s)
                self._pending.append((i, s, e.step))
            elif e.step > 0 and last < 0:
                self.events[i] = max(self.events[i], int(e.index))
            self.last_event[i] = max(last, e.step)
        if self._pending and self.bound is not None:
            who, s, k = (np.array(x) for x in zip(*self._pending, strict=True))
            m = s - self.bound.s(k.astype(float))
            np.minimum.at(self.margin, who, m)
            for i, mi, ki in zip(who, m, k, strict=True):
                if not mi > 0:
                    self.violations[i] += 1
                    self._alert("critical", f"follower {i + 1}: inter-event step at k = {ki} "
                                            f"is not above Theorem 3's bound (margin {mi:.3g})")
            self._pending.clear()

    # -- the frame --------------------------------------------------------------------------------
    def finish(self, now_unix_ns: int | None = None) -> None:
        """The run is over (its runner left): the clock stops here, even if some agent never
        said it was done (then the phase is ``ended``)."""
        if self._ended_ns is None:
            self._ended_ns = time.time_ns() if now_unix_ns is None else now_unix_ns

    def set_verdict(self, verdict: str | None, reason: str | None) -> None:
        """The report's verdict (``verdict`` and ``verdict_reason`` of ``report.json``), shown
        once the run is over."""
        self.verdict, self.verdict_reason = verdict, reason

    def snapshot(self, now_unix_ns: int | None = None) -> Snapshot:
        """The frame at ``now_unix_ns`` (default: now): the broadcasts heard since the last call
        are taken in, then every follower's row, the alerts, the clock and the totals."""
        p, mon = self.problem, self.monitor
        self._take_events()
        now = time.time_ns() if now_unix_ns is None else now_unix_ns
        tel = mon.telemetry
        running = [t.step for t in tel.values() if not t.done]
        fastest = max((t.step for t in tel.values()), default=0)
        step = min(running) if running else fastest
        if self.joined_at is None and tel:
            self.joined_at = step
        rows = self._rows(step)
        self._row_alerts(rows)
        leader = tel.get(0)
        if leader is not None:
            self._rejects_alert(0, leader.rejects, "the leader")
        own = mon.rejects.total()
        self._rejects_alert(p.N + 1, own, "the watcher (this view)")
        broadcasts = int(self.events.sum())
        errs = [r.error for r in rows if r.error is not None]
        if errs and fastest > 0:
            self.error_trend.append(max(errs))
            self.broadcast_trend.append(broadcasts)
        done = bool(tel) and len(tel) == p.N + 1 and all(t.done for t in tel.values())
        if done:
            self.finish(now)
        phase = "done" if done else "ended" if self._ended_ns is not None else (
            "running" if fastest > 0 else self.phase)
        elapsed, eta = self._clock(now)
        start = mon.start
        pres = mon.presence
        return Snapshot(
            scenario=p.name, run_id=mon.run_id, source=self.source, phase=phase, step=step,
            steps=start.steps if start is not None else p.steps, h=p.h,
            time_scale=Pacing.of_period(p.h, start.period_ns).time_scale if start is not None else
            self.time_scale, elapsed_s=elapsed, eta_s=eta, agents=p.N + 1,
            ready=len([w for w in pres.members["ready"] if isinstance(w, int)]),
            alive=len([w for w in pres.members["alive"] if isinstance(w, int)]),
            broadcasts=broadcasts, periodic=p.N * step, message_bytes=vector_size(p.n),
            rows=tuple(rows), violations=int(self.violations.sum()),
            misses=sum(r.misses for r in rows) + (leader.late if leader else 0),
            dead=sum(1 for r in rows if r.state == "dead"),
            error_trend=tuple(self.error_trend), broadcast_trend=tuple(self.broadcast_trend),
            bound_note=self.bound_note, alerts=tuple(self.alerts), joined_at=self.joined_at,
            wall=now / 1e9, rejects=sum(r.rejects for r in rows) + own
            + (leader.rejects if leader else 0),
            fastest=fastest,
            verdict=self.verdict if phase in ("done", "ended") else None,
            verdict_reason=self.verdict_reason if phase in ("done", "ended") else None)

    def _clock(self, now: int) -> tuple[float | None, float | None]:
        """(elapsed, ETA) in seconds from the start's epoch; stopped when the run is over."""
        start = self.monitor.start
        if start is None:
            return None, None
        at = now if self._ended_ns is None else min(now, self._ended_ns)
        end = start.epoch_ns + (start.steps + 1) * start.period_ns
        return max(0.0, (at - start.epoch_ns) / 1e9), (
            0.0 if self._ended_ns is not None else max(0.0, (end - now) / 1e9))

    def _errors(self, ks: np.ndarray, states: list[tuple[float, ...]]) -> np.ndarray:
        """``||eta_i(t_k) - v(t_k)||`` for each follower (NaN: no state reported yet)."""
        err = np.full(len(ks), np.nan)
        have = [j for j, x in enumerate(states) if x]
        if have:
            eta = np.array([states[j] for j in have], dtype=float)
            v = np.array([self._v_at(int(ks[j])) for j in have])
            err[have] = np.linalg.norm(eta - v, axis=1)
        return err

    def _thresholds(self, ks: np.ndarray) -> np.ndarray:
        """``f_i(t_k)`` for each follower at its own step (one call per distinct trigger)."""
        p = self.problem
        thr = np.empty(len(ks))
        for trig, js in self._trigger_groups.items():
            thr[js] = trig.threshold(ks[js] * p.h)
        return thr

    def _rows(self, step: int) -> list[FollowerRow]:
        """Every follower's row: the model's event counts, its latest telemetry, liveliness."""
        p, tel, pres = self.problem, self.monitor.telemetry, self.monitor.presence
        N = p.N
        ts = [tel.get(i) for i in range(1, N + 1)]
        ks = np.array([t.step if t is not None else 0 for t in ts], dtype=np.int64)
        err = self._errors(ks, [t.state if t is not None else () for t in ts])
        thr = self._thresholds(ks)
        for j, t in enumerate(ts):
            if t is None:
                continue
            if t.events > self.events[j] + 1:          # joined late: trust its telemetry
                self.events[j] = t.events - 1
            if t.min_inter and not self.min_inter[j]:
                self.min_inter[j] = t.min_inter
        time_s = ks * p.h
        rate = np.where(time_s > 0, self.events / np.where(time_s > 0, time_s, 1.0), np.nan)
        misses = np.array([t.late if t is not None else 0 for t in ts], dtype=float)
        rejects = np.array([t.rejects if t is not None else 0 for t in ts], dtype=float)
        p99 = np.array([t.lat_p99_us if t is not None and t.lat_p99_us >= 0 else np.nan
                        for t in ts])
        dev = deviation(misses, p99, rejects, rate)
        b = self.bound
        s_now = float(b.s(float(step))) if b is not None and b.applicable else None
        left = pres.left["alive"]
        rows = []
        for j, t in enumerate(ts):
            i = j + 1
            done = t is not None and t.done
            dead = bool(left) and i in left and not pres.has("alive", i) and not done
            state = ("dead" if dead else "done" if done else
                     "running" if t is not None and t.step > 0 else
                     "ready" if pres.has("ready", i) else "waiting")
            known = t is not None and bool(t.state)
            m = float(self.margin[j])
            rows.append(FollowerRow(
                id=i, events=int(self.events[j]),
                rate=float(rate[j]) if math.isfinite(rate[j]) else None,
                last_step=int(self.last_inter[j]) or None,
                min_step=int(self.min_inter[j]) or None,
                bound=s_now, margin=m if math.isfinite(m) else None,
                violations=int(self.violations[j]),
                error=float(err[j]) if known else None,
                threshold=float(thr[j]) if known else None,
                misses=t.late if t is not None else 0,
                lat_p50_us=t.lat_p50_us if t is not None and t.lat_p50_us >= 0 else None,
                lat_p99_us=t.lat_p99_us if t is not None and t.lat_p99_us >= 0 else None,
                state=state, step=int(ks[j]), recent=tuple(self.recent[j]),
                rejects=t.rejects if t is not None else 0, deviation=float(dev[j])))
        return rows

    def _row_alerts(self, rows: list[FollowerRow]) -> None:
        """The alerts the rows call for: a follower newly dead, its first refused message and
        first deadline miss, then each doubling."""
        for r in rows:
            i = r.id
            if r.state == "dead" and i not in self._known_dead:
                self._known_dead.add(i)
                self._alert("critical", f"follower {i} left the swarm at step {r.step}")
            self._rejects_alert(i, r.rejects, f"follower {i}")
            if r.misses and r.misses >= 2 * self._misses_seen[i]:
                self._alert("warning", f"follower {i}: {r.misses} late message(s) so far")
                self._misses_seen[i] = r.misses


def report_verdict(report: dict[str, Any]) -> tuple[str | None, str | None]:
    """``(verdict, reason)`` of a report: its ``verdict`` and ``verdict_reason`` keys, or, for
    a report without them, what its ``matches_reference`` and ``matches_replay`` say, in the
    same words (``None``: nothing to say)."""
    verdict = report.get("verdict")
    if isinstance(verdict, str):
        reason = report.get("verdict_reason")
        return verdict, reason if isinstance(reason, str) else None
    match, replay = report.get("matches_reference"), report.get("matches_replay")
    if match is True:
        return "exact", "equals the exact simulator, event for event"
    if match is False and replay is True:
        return "exact given its late deliveries", (
            "differs from the ideal run; equals the replay of the deliveries it saw")
    if match is False:
        return "differs", "differs from the exact simulator and from the replay of its " \
                          "deliveries (see the report)"
    return None, None
