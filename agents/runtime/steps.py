"""One timer for every agent of a process: :class:`StepLoop`.

An agent's step :math:`k` is three calls (:class:`Stepper`, implemented by
:class:`~etswarm.agents.runtime.agent.FollowerAgent` and
:class:`~etswarm.agents.runtime.agent.LeaderAgent`): ``at_tick(k, woke_ns)`` at :math:`t_k` (the
trigger is evaluated, a broadcast sent) and ``at_deadline(k)`` when the receive window of step
:math:`k` closes (what arrived is applied, the observer moves to :math:`t_{k+1}`), then, once
every agent of the loop made that call, ``settled(k)`` (the state at :math:`t_{k+1}` is recorded:
the process's followers are advanced together there, in their
:class:`~etswarm.protocol.observer.ObserverBank`). :class:`StepLoop`
makes those calls for every agent of the process that runs on the same schedule, in one task: per
step one wake-up at ``tick(k)`` and, if the window is shorter than a step, one at ``deadline(k)`` —
whatever the number of agents K (``docs/swarm.md``, packed hosts). K = 1 is the same code: a lone
agent is a loop of one.

Agents join a loop with :meth:`StepLoop.run` and wait there until their last step (or their
grace window, then :meth:`Stepper.finish`); an agent that joins after its first step (a slow
start) catches up at once, as a lone agent that woke late would. What one agent raises
(:class:`~etswarm.agents.runtime.agent.AgentKilledError`: an injected kill) ends only that agent's
``run``; an agent whose ``run`` is cancelled (its run was aborted) leaves the loop, the others go
on. ``PRE_ROLL`` ticks before the first step the loop wakes on the schedule and warms its agents
up (``warm(full)``; ``full`` for one agent per tick, round robin): a process woken from a long
idle is slow. At :math:`t_0` every follower broadcasts (the paper's first event, its initial
estimate): the loop spreads that burst over the pre-roll, a 1/``PRE_ROLL`` share of its agents
deciding step 0 at each pre-roll tick (the decision depends on the initial state only, so it is
the same; the broadcast of step 0 is applied at step 0's deadline as before).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from etswarm.agents.runtime.clock import Clock, StepSchedule

__all__ = ["Stepper", "StepLoop", "PRE_ROLL"]

#: ticks before t0 at which a process wakes (and warms its agents up) without sending
PRE_ROLL = 5


class Stepper(Protocol):
    """What the loop drives: one agent's step, split at the tick and the deadline."""

    id: int
    first_step: int          # the first step it decides at (> 0 for a rejoined agent)
    needs_deadline: bool     # False for the leader: its step is all at the tick

    def begin(self, schedule: StepSchedule, steps: int) -> None:
        """Before its first step: the schedule (its tick lateness is measured against it) and
        the run's length."""
        ...

    def at_tick(self, k: int, woke_ns: int) -> None: ...

    def at_deadline(self, k: int) -> None: ...

    def settled(self, k: int) -> None:
        """After every agent of the group made its ``at_deadline(k)`` (a packed host's
        followers are advanced together: :class:`~etswarm.protocol.observer.ObserverBank`)."""
        ...

    def complete(self) -> None: ...

    def finish(self, steps: int) -> None: ...


def _at_deadline(a: Stepper, k: int) -> None:
    a.at_deadline(k)


def _settled(a: Stepper, k: int) -> None:
    a.settled(k)


@dataclass(eq=False)
class _Member:
    agent: Stepper
    future: asyncio.Future[None]
    warm: Callable[[bool], None] | None
    k: int                   # the next step to tick
    active: bool = True      # False once it left (done, failed or cancelled)


@dataclass(eq=False)
class _Group:
    """The agents of one schedule and one length, stepped by one task."""

    clock: Clock
    schedule: StepSchedule
    steps: int
    grace: bool
    pre_roll: int
    members: list[_Member] = field(default_factory=list)
    task: asyncio.Task[None] | None = None

    def add(self, agent: Stepper, warm: Callable[[bool], None] | None) -> _Member:
        m = _Member(agent, asyncio.get_running_loop().create_future(), warm, agent.first_step)
        self.members.append(m)
        if self.task is None:
            self.task = asyncio.get_running_loop().create_task(self._run())
        return m

    def discard(self, m: _Member) -> None:
        if m.active:
            m.active = False
            self.members.remove(m)

    def _fail(self, m: _Member, exc: BaseException) -> None:
        self.discard(m)
        if not m.future.done():
            m.future.set_exception(exc)

    def _tick(self, m: _Member, k: int, woke: int) -> bool:
        """Step ``k``'s decision of ``m`` (after catching up on missed steps); False: it
        left."""
        a = m.agent
        try:
            while m.k < k:           # joined late: the steps it missed, at once
                a.at_tick(m.k, self.clock.now_ns())
                if m.k < self.steps:
                    a.at_deadline(m.k)
                    a.settled(m.k)
                m.k += 1
            if a.first_step <= k and m.k == k:     # (step 0 may be decided in the pre-roll)
                a.at_tick(k, max(woke, self.clock.now_ns()))
                m.k = k + 1
        except Exception as exc:  # noqa: BLE001 - an injected kill (or a bug) ends that agent
            self._fail(m, exc)
            return False
        return True

    def _each(self, ticked: list[_Member], k: int, call: Callable[[Stepper, int], None]
              ) -> None:
        """``call(agent, k)`` for each member that ticked step ``k`` and is still in."""
        for m in ticked:
            if m.k == k + 1 and m.active:
                try:
                    call(m.agent, k)
                except Exception as exc:  # noqa: BLE001 - as in _tick
                    self._fail(m, exc)

    async def _run(self) -> None:
        clock, sch, steps = self.clock, self.schedule, self.steps
        await asyncio.sleep(0)       # the agents that start together have all joined
        first = min((m.k for m in self.members), default=0)
        for j in range(self.pre_roll, 0, -1):
            woke = await clock.wait_until(sch.tick(first - j))
            ms = list(self.members)
            for idx, m in enumerate(ms):
                if m.warm is not None:
                    m.warm(idx == (self.pre_roll - j) % len(ms))
                # the t0 burst, spread: every follower broadcasts at t0, and what it sends
                # there depends on its initial state only, so a 1/pre_roll share of the agents
                # makes step 0's decision at each pre-roll tick (its tick is not late)
                if m.k == 0 == m.agent.first_step and idx % self.pre_roll == self.pre_roll - j:
                    self._tick(m, 0, max(woke, sch.tick(0)))
        for k in range(first, steps + 1):
            woke = await clock.wait_until(sch.tick(k))
            ticked = [m for m in list(self.members) if self._tick(m, k, woke)]
            if k == steps or not self.members:
                break
            if any(m.agent.needs_deadline for m in ticked):
                await clock.wait_until(sch.deadline(k))
            self._each(ticked, k, _at_deadline)
            self._each(ticked, k, _settled)
        for m in self.members:
            m.agent.complete()
        if self.grace and self.members:   # one more window for the last broadcasts
            await clock.wait_until(sch.deadline(steps))
            for m in self.members:
                m.agent.finish(steps)
        for m in self.members:
            m.active = False
            if not m.future.done():
                m.future.set_result(None)
        self.members.clear()


class StepLoop:
    """The one timer of a process: every agent that :meth:`run`\\ s on the same schedule is
    stepped by the same task."""

    def __init__(self, clock: Clock):
        self.clock = clock
        self._groups: dict[tuple[int, float, float, int, bool], _Group] = {}

    async def run(self, agent: Stepper, schedule: StepSchedule, steps: int, *,
                  warm: Callable[[bool], None] | None = None, grace: bool = False,
                  pre_roll: int = 0) -> None:
        """Step ``agent`` from its first step to ``steps`` (decisions at :math:`t_0..t_K`,
        updates up to :math:`t_K`); ``grace``: then wait one more window and call its
        :meth:`~Stepper.finish`. Raises what the agent's step raised."""
        agent.begin(schedule, steps)
        gid = (schedule.start_ns, schedule.period_ns, schedule.window, steps, grace)
        g = self._groups.get(gid)
        if g is None or g.task is None or g.task.done():
            g = self._groups[gid] = _Group(self.clock, schedule, steps, grace, pre_roll)
        m = g.add(agent, warm)
        try:
            await m.future
        finally:
            g.discard(m)

    @property
    def agents(self) -> int:
        """Agents stepping now."""
        return sum(len(g.members) for g in self._groups.values())
