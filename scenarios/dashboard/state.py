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
watching monitor refused itself). The snapshot is plain data; :mod:`.dashboard` renders it.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from etswarm.agents.runner.monitor import SwarmMonitor
from etswarm.protocol.pacing import Pacing
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.wire.messages import StartMessage, vector_size

__all__ = ["FollowerRow", "Alert", "Snapshot", "DashboardModel", "TREND_POINTS"]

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
    phase: str                     # starting, running, collecting, done, lost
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
    def snapshot(self, now_unix_ns: int | None = None) -> Snapshot:
        p, mon = self.problem, self.monitor
        self._take_events()
        now = time.time_ns() if now_unix_ns is None else now_unix_ns
        start: StartMessage | None = mon.start
        tel = mon.telemetry
        pres = mon.presence
        N = p.N
        steps_run = [t.step for i, t in tel.items() if not t.done]
        step = min(steps_run) if steps_run else max((t.step for t in tel.values()), default=0)
        if self.joined_at is None and tel:
            self.joined_at = step
        rows = []
        b = self.bound
        s_now = float(b.s(float(step))) if b is not None and b.applicable else None
        for i in range(1, N + 1):
            t = tel.get(i)
            k = t.step if t is not None else 0
            err = thr = None
            if t is not None and t.state:
                err = float(np.linalg.norm(np.asarray(t.state) - self._v_at(k)))
                thr = float(p.triggers[i - 1].threshold(k * p.h))
            if t is not None and t.events > self.events[i - 1] + 1:   # joined late: trust it
                self.events[i - 1] = t.events - 1
            if t is not None and t.min_inter and not self.min_inter[i - 1]:
                self.min_inter[i - 1] = t.min_inter
            dead = pres.left["alive"] and i in pres.left["alive"] and not pres.has("alive", i) \
                and not (t is not None and t.done)
            state = ("dead" if dead else "done" if t is not None and t.done else
                     "running" if t is not None and t.step > 0 else
                     "ready" if pres.has("ready", i) else "waiting")
            if dead and i not in self._known_dead:
                self._known_dead.add(i)
                self._alert("critical", f"follower {i} left the swarm at step {k}")
            rejects = t.rejects if t is not None else 0
            self._rejects_alert(i, rejects, f"follower {i}")
            misses = t.late if t is not None else 0
            if misses and misses >= 2 * self._misses_seen[i]:    # the first, then doublings
                self._alert("warning", f"follower {i}: {misses} late message(s) so far")
                self._misses_seen[i] = misses
            time_s = k * p.h
            rows.append(FollowerRow(
                id=i, events=int(self.events[i - 1]),
                rate=(self.events[i - 1] / time_s) if time_s > 0 else None,
                last_step=int(self.last_inter[i - 1]) or None,
                min_step=int(self.min_inter[i - 1]) or None,
                bound=s_now, margin=float(self.margin[i - 1])
                if math.isfinite(self.margin[i - 1]) else None,
                violations=int(self.violations[i - 1]), error=err, threshold=thr,
                misses=misses,
                lat_p50_us=t.lat_p50_us if t is not None and t.lat_p50_us >= 0 else None,
                lat_p99_us=t.lat_p99_us if t is not None and t.lat_p99_us >= 0 else None,
                state=state, step=k, recent=tuple(self.recent[i - 1]), rejects=rejects))
        broadcasts = int(self.events.sum())
        errs = [r.error for r in rows if r.error is not None]
        if errs and step > 0:
            self.error_trend.append(max(errs))
            self.broadcast_trend.append(broadcasts)
        elapsed = eta = None
        if start is not None:
            elapsed = max(0.0, (now - start.epoch_ns) / 1e9)
            end = start.epoch_ns + (start.steps + 1) * start.period_ns
            eta = max(0.0, (end - now) / 1e9)
        leader = tel.get(0)
        if leader is not None:
            self._rejects_alert(0, leader.rejects, "the leader")
        own = mon.rejects.total()
        self._rejects_alert(N + 1, own, "the watcher (this view)")
        alive = len([w for w in pres.members["alive"] if isinstance(w, int)])
        done = bool(tel) and all(t.done for t in tel.values()) and len(tel) == N + 1
        phase = "done" if done else ("running" if step > 0 else self.phase)
        return Snapshot(
            scenario=p.name, run_id=mon.run_id, source=self.source, phase=phase, step=step,
            steps=start.steps if start is not None else p.steps, h=p.h,
            time_scale=Pacing.of_period(p.h, start.period_ns).time_scale if start is not None else
            self.time_scale, elapsed_s=elapsed, eta_s=eta, agents=N + 1,
            ready=len([w for w in pres.members["ready"] if isinstance(w, int)]), alive=alive,
            broadcasts=broadcasts, periodic=N * step, message_bytes=vector_size(p.n),
            rows=tuple(rows), violations=int(self.violations.sum()),
            misses=sum(r.misses for r in rows) + (leader.late if leader else 0),
            dead=sum(1 for r in rows if r.state == "dead"),
            error_trend=tuple(self.error_trend), broadcast_trend=tuple(self.broadcast_trend),
            bound_note=self.bound_note, alerts=tuple(self.alerts), joined_at=self.joined_at,
            wall=now / 1e9, rejects=sum(r.rejects for r in rows) + own
            + (leader.rejects if leader else 0))
