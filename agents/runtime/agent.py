"""The steps of the leader and of a follower, over an injected clock and transport.

These wrap :mod:`etswarm.protocol.observer` — the one per-agent update rule — and add only time and
messages. A step is two calls, made by the process's one timer
(:class:`~etswarm.agents.runtime.steps.StepLoop`, for all the agents of a packed host at once):
:meth:`FollowerAgent.at_tick` (1.) and :meth:`FollowerAgent.at_deadline` (2. and 3.); ``run`` is
that loop for one agent alone. A follower's step :math:`k` (schedule
:class:`~etswarm.agents.runtime.clock.StepSchedule`):

Decisions are made at :math:`t_0..t_K` and updates up to :math:`t_K`, as in
:func:`etswarm.protocol.sim.simulator.simulate`.

1. at ``tick(k)``: :meth:`FollowerObserver.decide` evaluates the trigger at :math:`t_k`
   and, on an event, the broadcast :math:`(i, k, l, \\eta_i(t_k))` is published — the only thing
   a follower ever puts on the data path;
2. at ``deadline(k)`` (the receive window; with ``window = 1`` it is the next tick, so a
   step costs one wake-up): apply every neighbour broadcast and leader sample received for
   steps :math:`\\le k` (:meth:`FollowerObserver.receive`; one of an earlier step is late: the
   observer rolls it forward with :math:`e^{Sh(k-m)}` and the trace counts a deadline miss),
   keeping those of later steps for later;
3. :meth:`FollowerObserver.update` to :math:`t_{k+1}`.

Injected link faults (:attr:`Problem.faults`, ``docs/faults.md``) act in step 2: a message is
dropped, or held until the update of step :math:`k + d`, by the same pure rule as the per-agent
reference simulator (:meth:`FaultPlan.fate`). An agent whose kill is planned at step :math:`k`
raises :class:`AgentKilledError` at the start of that step; a restarted one runs from its rejoin
step.

The leader publishes :math:`v(t_k)` at every tick. Messages arrive from any thread through
the sink :meth:`Inbox.sink_for` bound to the neighbour whose key they came on (an append to a
deque: no wake-up of the loop per message) of the process's
:class:`~etswarm.agents.runtime.intake.Intake` (one subscription per key and one decode per
publication, however many agents of a packed host listen); once per step the follower takes
from its :class:`~etswarm.agents.runtime.intake.Mailbox` what passed the intake's
:class:`~etswarm.protocol.wire.inbound.InboundFilter` — what it refuses is counted by reason
(the trace's ``rejects``) and never reaches the observer, so no input can make an agent raise.
``publish(payload, send_unix_ns)`` is the transport's send (the process puts
the send time in the publication's attachment).
"""

from __future__ import annotations

import bisect
import itertools
import logging
import math
import operator
from collections.abc import Callable, Iterable

import numpy as np

from etswarm.agents.records.trace import TraceRecorder
from etswarm.agents.runtime.clock import Clock, StepSchedule
from etswarm.agents.runtime.intake import Inbox, Intake, Mailbox, log_reject
from etswarm.agents.runtime.steps import StepLoop
from etswarm.protocol.faults import DROPPED, AgentKill, FaultPlan
from etswarm.protocol.observer import FollowerObserver, LeaderGenerator
from etswarm.protocol.wire.messages import TelemetryMessage, VectorMessage
from etswarm.protocol.wire.rejects import MAX_MAGNITUDE

__all__ = ["Inbox", "FollowerAgent", "LeaderAgent", "Publish", "AgentKilledError", "RX_DROPPED",
           "log_reject"]

log = logging.getLogger(__name__)

#: ``publish(payload, send_unix_ns)``
Publish = Callable[[bytes, int], None]
#: the latency percentiles of telemetry are over the last this many received messages (the last
#: half to whole of it: :class:`LatencySketch`)
LATENCY_WINDOW = 512
#: log-scale buckets of :class:`LatencySketch`: exact below 16 ns, then 8 per octave
_SUB = 8
_BUCKETS = (64 - 3) * _SUB


class LatencySketch:
    """Streaming p50 / p99 of the latest delivery latencies (ns) for telemetry: a histogram of
    log-scale buckets (8 per octave, so a quantile is within 1/16 = 6 % of the sample's; exact
    below 16 ns) over the last ``window / 2`` to ``window`` values — two halves, the full one
    replacing the older. :meth:`append` is a few integer operations per received message;
    :meth:`quantiles` one pass over the buckets (no numpy, no sort of the window). A negative
    latency (clocks of two machines apart) is left out."""

    __slots__ = ("half", "_cur", "_old", "_all", "_n")

    def __init__(self, window: int = LATENCY_WINDOW):
        self.half = max(1, window // 2)
        self._cur, self._old = [0] * _BUCKETS, [0] * _BUCKETS
        self._all = [0] * _BUCKETS        # _cur + _old
        self._n = 0

    @staticmethod
    def bucket(ns: int) -> int:
        if ns < 2 * _SUB:
            return ns
        shift = ns.bit_length() - 4               # ns >> shift is in [8, 16)
        return min(shift * _SUB + (ns >> shift), _BUCKETS - 1)

    @staticmethod
    def middle(b: int) -> float:
        """The value a bucket stands for: the middle of its range."""
        if b < 2 * _SUB:
            return float(b)
        shift, m = b // _SUB - 1, _SUB + b % _SUB
        return (m + 0.5) * (1 << shift)

    def append(self, ns: int) -> None:
        if ns < 2 * _SUB:                  # bucket(ns), inlined: once per received message
            if ns < 0:
                return
            b = ns
        else:
            shift = ns.bit_length() - 4
            b = shift * _SUB + (ns >> shift)
            if b >= _BUCKETS:
                b = _BUCKETS - 1
        self._cur[b] += 1
        self._all[b] += 1
        self._n += 1
        if self._n >= self.half:           # the older half goes
            self._all = list(map(operator.sub, self._all, self._old))
            self._old, self._cur, self._n = self._cur, [0] * _BUCKETS, 0

    def extend(self, values: Iterable[int]) -> None:
        for v in values:
            self.append(v)

    def __len__(self) -> int:
        return self._n + sum(self._old)

    def quantiles(self, qs: tuple[float, ...]) -> tuple[float, ...] | None:
        """The ``qs`` quantiles (in [0, 1]; ns), ``None`` before any value: the middle of
        the bucket that holds the value of rank ``q * (count - 1)``."""
        cum = list(itertools.accumulate(self._all))
        total = cum[-1]
        if not total:
            return None
        return tuple(self.middle(bisect.bisect_right(cum, q * (total - 1))) for q in qs)
#: ``rx_applied_step`` of a message an injected link fault dropped
RX_DROPPED = -2


class AgentKilledError(Exception):
    """An injected kill (:class:`~etswarm.protocol.faults.AgentKill`) is due at ``step``."""

    def __init__(self, step: int):
        super().__init__(f"killed by an injected fault at step {step}")
        self.step = step


class _Agent:
    def __init__(self, agent_id: int, *, publish: Publish, clock: Clock, trace: TraceRecorder,
                 kill: AgentKill | None = None):
        self.id = agent_id
        self.kill = kill
        self._publish = publish
        self.clock = clock
        self.trace = trace
        self.step = 0          # steps completed
        self.done = False
        self.min_inter = 0     # smallest inter-event step so far (0: none)
        self.latencies = LatencySketch(LATENCY_WINDOW)
        self._schedule: StepSchedule | None = None
        self._end = 0

    first_step: int          # its first decision (> 0 for a restarted agent)
    needs_deadline: bool     # whether its step has a part at the deadline

    def begin(self, schedule: StepSchedule, steps: int) -> None:
        raise NotImplementedError

    def at_tick(self, k: int, woke_ns: int) -> None:
        raise NotImplementedError

    def at_deadline(self, k: int) -> None:
        raise NotImplementedError

    def settled(self, k: int) -> None:
        raise NotImplementedError

    def _tick(self, k: int, woke: int) -> None:
        assert self._schedule is not None
        self.trace.tick_late_ns[k] = max(0, woke - self._schedule.tick(k))

    async def run(self, schedule: StepSchedule, steps: int) -> None:
        """Every step to ``steps`` on ``schedule``, alone on its own
        :class:`~etswarm.agents.runtime.steps.StepLoop` (a process steps its agents on one loop:
        :meth:`AgentProcess.run_steps <etswarm.agents.runtime.process.AgentProcess.run_steps>`)."""
        await StepLoop(self.clock).run(self, schedule, steps)

    def complete(self) -> None:
        """The last step is done."""
        self.trace.steps_done = self.step
        self.trace.completed = True

    def _check_kill(self, k: int) -> None:
        if self.kill is not None and k == self.kill.step:
            raise AgentKilledError(k)

    def _send(self, msg: VectorMessage, forced: bool = False) -> None:
        t = self.clock.unix_now_ns()
        self._publish(msg.encode(), t)
        tx = self.trace.tx
        if tx and self.id > 0:
            s = msg.step - tx[-1][0]
            self.min_inter = s if not self.min_inter else min(self.min_inter, s)
        self.trace.record_tx(msg.step, msg.index, t, forced=forced)

    def _state(self) -> np.ndarray:
        return self.trace.states[self.step]

    def finish(self, steps: int) -> None:
        """The run is over for this agent (after the last window): telemetry says ``done``."""
        self.done = True

    def telemetry(self) -> TelemetryMessage:
        """What a live view shows of this agent (built off the step loop, a few times a
        second): progress, broadcasts, misses, latency percentiles, the current state."""
        tx = self.trace.tx
        q = self.latencies.quantiles((0.5, 0.99))
        p50, p99 = (q[0] / 1e3, q[1] / 1e3) if q is not None else (-1.0, -1.0)
        x = self._state().tolist()
        return TelemetryMessage(self.id, self.step, len(tx), self.trace.late, self.done,
                                tx[-1][0] if tx else 0, self.min_inter, p50, p99,
                                tuple(x) if all(map(math.isfinite, x)) else (),
                                self.trace.rejects.total())


class LeaderAgent(_Agent):
    """Agent 0: :math:`v(t_k) = e^{Sh} v(t_{k-1})`, published at every tick."""

    def __init__(self, generator: LeaderGenerator, *, publish: Publish, clock: Clock,
                 trace: TraceRecorder, kill: AgentKill | None = None):
        super().__init__(0, publish=publish, clock=clock, trace=trace, kill=kill)
        self.gen = generator
        self.step = self.first_step = generator.k
        trace.states[generator.k] = generator.v

    needs_deadline = False

    def begin(self, schedule: StepSchedule, steps: int) -> None:
        self._schedule, self._end = schedule, steps

    def at_tick(self, k: int, woke_ns: int) -> None:
        """Step ``k`` (all of it, at :math:`t_k`): publish :math:`v(t_k)`, advance."""
        if k >= self._end:
            return
        self._check_kill(k)
        self._tick(k, woke_ns)
        msg = VectorMessage.sendable(self.gen.sample())
        if msg is not None:                  # None: beyond MAX_MAGNITUDE (an unstable S)
            self._send(msg)
        elif "diverged_at_step" not in self.trace.meta:
            self.trace.meta["diverged_at_step"] = k
        self.gen.advance()
        self.trace.states[k + 1] = self.gen.v
        self.step = self.trace.steps_done = k + 1

    def at_deadline(self, k: int) -> None:
        pass

    def settled(self, k: int) -> None:
        pass


class FollowerAgent(_Agent):
    """Follower ``i``: the :class:`~etswarm.protocol.observer.FollowerObserver` on a schedule."""

    def __init__(self, observer: FollowerObserver, *, max_sender: int, publish: Publish,
                 clock: Clock, trace: TraceRecorder, mailbox: Mailbox | None = None,
                 faults: FaultPlan | None = None, kill: AgentKill | None = None):
        super().__init__(observer.id, publish=publish, clock=clock, trace=trace, kill=kill)
        self.obs = observer
        self.n = observer.E.shape[0]
        self.max_sender = max_sender
        if mailbox is None:      # alone: an intake of its own, every sender's messages to it
            intake = Intake(n=self.n, max_sender=max_sender, who=f"follower {self.id}")
            mailbox = Mailbox(self.id, trace.rejects, intake)
            intake.listen(None, mailbox)
        #: its share of the process's :class:`~etswarm.agents.runtime.intake.Intake`
        self.mailbox = mailbox
        self.faults = faults if faults is not None and faults.has_link_faults else None
        # accepted, not yet applied: (message, step of the update that applies it, send, recv)
        self._pending: list[tuple[VectorMessage, int, int, int]] = []
        self.step = observer.k
        self.first_step = observer.k   # > 0 for a restarted follower (its rejoin step)
        trace.states[observer.k] = observer.eta

    @property
    def inbox(self) -> Inbox:
        """Where the transport's sinks put what arrives (the intake's, shared in a host)."""
        return self.mailbox.intake.inbox

    def _collect(self) -> None:
        items = self.mailbox.take()           # decoded and filtered once, due at their step
        if self.faults is None:
            self._pending.extend(items)
            return
        for msg, due, send_ns, recv_ns in items:
            d = self.faults.fate(msg.sender, self.id, msg.step)
            if d == DROPPED:
                self.trace.record_rx(msg.sender, msg.step, msg.index, send_ns, recv_ns,
                                     RX_DROPPED, late=False)
                continue
            self._pending.append((msg, due + d, send_ns, recv_ns))

    def _apply(self, k: int) -> None:
        """Apply every collected message due by step ``k`` (oldest step first, then by sender),
        keep the rest; one applied after the step it was due at is late (a deadline miss)."""
        self._collect()
        pending = self._pending
        if not pending:                       # the quiet step: nothing arrived
            return
        now: list[tuple[VectorMessage, int, int, int]] = []
        later: list[tuple[VectorMessage, int, int, int]] = []
        for item in pending:
            (now if item[1] <= k else later).append(item)
        self._pending = later
        if len(now) > 1:
            now.sort(key=lambda it: (it[0].step, it[0].sender))
        receive, record, first = self.obs.receive_values, self.trace.record_rx, self.first_step
        for msg, due, send_ns, recv_ns in now:
            receive(msg.sender, msg.step, msg.values)
            # what a restarted follower catches up on at its rejoin step is not late
            record(msg.sender, msg.step, msg.index, send_ns, recv_ns, k,
                   late=k > due and k > first)
            if send_ns:
                self.latencies.append(recv_ns - send_ns)

    needs_deadline = True

    def begin(self, schedule: StepSchedule, steps: int) -> None:
        self._schedule, self._end = schedule, steps
        self.mailbox.intake.set_steps(steps)   # from now on a step beyond K is refused

    def at_tick(self, k: int, woke_ns: int) -> None:
        """Step ``k`` at :math:`t_k`: evaluate the trigger, publish the broadcast on an event
        (at :math:`t_K` only the decision: updates go up to :math:`t_K`, as
        protocol.simulator)."""
        if self.kill is not None:
            self._check_kill(k)
        sch = self._schedule
        assert sch is not None                  # begin() came first
        self.trace.tick_late_ns[k] = max(0, woke_ns - sch.tick(k))
        obs = self.obs
        b = obs.decide()
        if b is not None:
            msg = VectorMessage.sendable(b)           # None for NaN / inf / beyond the limit
            if msg is not None:
                self._send(msg, forced=b.forced)
            elif "diverged_at_step" not in self.trace.meta:
                # a divergent run (a pathological h or mu, forced): nothing valid to send
                self.trace.meta["diverged_at_step"] = k
                log.warning("follower %d: its estimate is beyond %g at step %d; it sends "
                            "nothing more", self.id, MAX_MAGNITUDE, k)
        if k == self._end:
            self.trace.extra["eta_hat"] = obs.own_prediction

    def at_deadline(self, k: int) -> None:
        """The receive window of step ``k`` closed: apply what is due, update to
        :math:`t_{k+1}` (the arithmetic is done with the other followers of the process, in
        their observers' bank: :meth:`settled`)."""
        mb = self.mailbox
        if self._pending or mb.items or mb.intake.inbox._q:    # else: the quiet step
            self._apply(k)
        self.obs.update()

    def settled(self, k: int) -> None:
        r"""Every agent of the loop has updated from step ``k``: record :math:`\eta_i(t_{k+1})`
        (the first read advances the whole bank at once)."""
        self.trace.states[k + 1] = self.obs.eta
        self.step = self.trace.steps_done = k + 1

    def finish(self, steps: int) -> None:
        """Record what was never applied (call after a grace period): a message of a step
        ``< steps`` arrived after the last update (a deadline miss); later ones (the decisions at
        :math:`t_K`) have no update to feed and are recorded as unused, not late."""
        self.done = True
        self._collect()
        for msg, due, send_ns, recv_ns in self._pending:
            self.trace.record_rx(msg.sender, msg.step, msg.index, send_ns, recv_ns, -1,
                                 late=due < steps)
        self._pending = []
