r"""Injected faults of a run as pure data, and the one rule that decides each message's fate.

A :class:`FaultPlan` is part of a :class:`~etswarm.protocol.problem.Problem` (scenario section
``[faults]``, or ``etswarm run --drop/--delay/--kill``; ``docs/faults.md``). It is applied the
same way by the swarm's agents and by the per-agent reference simulator
(:func:`etswarm.protocol.sim.reference.simulate_agents`), so a run with faults is still checked
against an exact reference:

* **Link faults** act at the receiving follower ``dst`` on what sender ``src`` (0: the leader)
  published at step :math:`k`: the message is dropped with probability ``drop``, else held for
  ``delay`` steps (an integer drawn uniformly from ``[lo, hi]``) and applied at the update of
  step :math:`k + d`, rolled forward with :math:`E^d` like any late broadcast. The draws are a
  pure function of ``(seed, rule, src, dst, k)`` (:meth:`FaultPlan.fate`), not of timing; every
  rule that matches a link applies (drops independently, delays add).
* **Agent kills**: agent ``agent`` dies at the start of step ``step`` (before its decision; its
  trace is checkpointed first, so nothing it computed is lost) and, if ``restart`` is given,
  rejoins at that step (:meth:`etswarm.protocol.observer.FollowerObserver.resume`).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from typing import Any

from etswarm.protocol.errors import SpecError

__all__ = ["LinkFault", "AgentKill", "FaultPlan", "DROPPED"]

#: :meth:`FaultPlan.fate` of a dropped message
DROPPED = -1
_M64 = (1 << 64) - 1


def _mix(x: int) -> int:
    """splitmix64's finaliser: a bijective scramble of a 64-bit integer."""
    x = (x + 0x9E3779B97F4A7C15) & _M64
    x = ((x ^ (x >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    x = ((x ^ (x >> 27)) * 0x94D049BB133111EB) & _M64
    return x ^ (x >> 31)


def _uniform(*parts: int) -> float:
    """A uniform number in [0, 1), a pure function of the integer ``parts``."""
    h = 0
    for p in parts:
        h = _mix(h ^ (p & _M64))
    return (h >> 11) / float(1 << 53)


@dataclass(frozen=True)
class LinkFault:
    """Drop and delay on the links ``src -> dst`` (``None``: every sender / every follower)."""

    src: int | None = None
    dst: int | None = None
    drop: float = 0.0
    delay: tuple[int, int] = (0, 0)

    def matches(self, src: int, dst: int) -> bool:
        return (self.src is None or self.src == src) and (self.dst is None or self.dst == dst)

    def describe(self) -> str:
        a = "*" if self.src is None else str(self.src)
        b = "*" if self.dst is None else str(self.dst)
        parts = []
        if self.drop:
            parts.append(f"drop {self.drop:g}")
        lo, hi = self.delay
        if hi:
            parts.append(f"delay {lo} steps" if lo == hi else f"delay {lo}..{hi} steps")
        return f"link {a} -> {b}: {', '.join(parts) or 'nothing'}"


@dataclass(frozen=True)
class AgentKill:
    """Agent ``agent`` dies at the start of step ``step``; rejoins at ``restart`` if given."""

    agent: int
    step: int
    restart: int | None = None

    def describe(self) -> str:
        back = f", restarted at step {self.restart}" if self.restart is not None else ""
        return f"agent {self.agent} killed at step {self.step}{back}"

    def dead_at(self, k: int) -> bool:
        """Is the agent dead at step ``k`` (planned: before a late rejoin is known)?"""
        return self.step <= k and (self.restart is None or k < self.restart)


@dataclass(frozen=True)
class FaultPlan:
    """The faults of one run (module docstring); empty by default (falsy)."""

    links: tuple[LinkFault, ...] = ()
    kills: tuple[AgentKill, ...] = ()
    seed: int = 0

    def __bool__(self) -> bool:
        return bool(self.links or self.kills)

    @property
    def has_link_faults(self) -> bool:
        return any(f.drop > 0 or f.delay[1] > 0 for f in self.links)

    def fate(self, src: int, dst: int, step: int) -> int:
        """:data:`DROPPED`, or the delay in steps (0: on time) of what ``src`` published at
        ``step``, as received by follower ``dst``."""
        delay = 0
        for r, f in enumerate(self.links):
            if f.matches(src, dst):
                d = self.rule_fate(r, src, dst, step)
                if d == DROPPED:
                    return DROPPED
                delay += d
        return delay

    def rule_fate(self, rule: int, src: int, dst: int, step: int) -> int:
        """What rule ``rule`` alone (if it matches) does to that message: :data:`DROPPED` or
        its delay in steps."""
        f = self.links[rule]
        if not f.matches(src, dst):
            return 0
        if f.drop > 0 and _uniform(self.seed, rule, src, dst, step, 1) < f.drop:
            return DROPPED
        lo, hi = f.delay
        if hi > 0:
            return lo + int(_uniform(self.seed, rule, src, dst, step, 2) * (hi - lo + 1))
        return 0

    def kill_of(self, agent: int) -> AgentKill | None:
        for k in self.kills:
            if k.agent == agent:
                return k
        return None

    def describe(self) -> list[str]:
        return [f.describe() for f in self.links] + [k.describe() for k in self.kills]

    # -- checks and serialisation ------------------------------------------------------------
    def validate(self, N: int, steps: int | None = None, *, where: str = "faults") -> None:
        """Raise :class:`SpecError` (naming the field) for ids out of range or bad steps."""
        for r, f in enumerate(self.links):
            fld = f"{where}.links[{r}]"
            if f.src is not None and not 0 <= f.src <= N:
                raise SpecError(f"'from' must be 0 (the leader) .. {N}, got {f.src}", field=fld)
            if f.dst is not None and not 1 <= f.dst <= N:
                raise SpecError(f"'to' must be a follower 1..{N}, got {f.dst}", field=fld)
            if not 0.0 <= f.drop < 1.0:
                raise SpecError(f"'drop' is a probability in [0, 1), got {f.drop}", field=fld)
            lo, hi = f.delay
            if not 0 <= lo <= hi:
                raise SpecError(f"'delay' must be steps >= 0 or [lo, hi] with 0 <= lo <= hi, "
                                f"got {list(f.delay)}", field=fld)
        seen: set[int] = set()
        for r, k in enumerate(self.kills):
            fld = f"{where}.kills[{r}]"
            if not 0 <= k.agent <= N:
                raise SpecError(f"'agent' must be 0..{N}, got {k.agent}", field=fld)
            if k.agent in seen:
                raise SpecError(f"agent {k.agent} is killed twice; one kill per agent",
                                field=fld)
            seen.add(k.agent)
            if k.step < 1 or (steps is not None and k.step > steps):
                raise SpecError(f"'step' must be in 1..{steps if steps is not None else 'K'}, "
                                f"got {k.step}", field=fld)
            if k.restart is not None and (k.restart <= k.step or
                                          (steps is not None and k.restart > steps)):
                raise SpecError(f"'restart' must be a step after {k.step} (and <= the run's "
                                f"steps), got {k.restart}", field=fld)

    def to_dict(self) -> dict[str, Any]:
        return {"seed": self.seed,
                "links": [{**asdict(f), "delay": list(f.delay)} for f in self.links],
                "kills": [asdict(k) for k in self.kills]}

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FaultPlan:
        return cls(links=tuple(LinkFault(f.get("src"), f.get("dst"), float(f.get("drop", 0.0)),
                                         _pair(f.get("delay", (0, 0))))
                               for f in d.get("links", ())),
                   kills=tuple(AgentKill(int(k["agent"]), int(k["step"]),
                                         None if k.get("restart") is None else int(k["restart"]))
                               for k in d.get("kills", ())),
                   seed=int(d.get("seed", 0)))

    @classmethod
    def from_json(cls, text: str) -> FaultPlan:
        return cls.from_dict(json.loads(text)) if text else cls()

    def with_restart(self, agent: int, step: int) -> FaultPlan:
        """The same plan with ``agent``'s rejoin at ``step`` (the step it really rejoined)."""
        return FaultPlan(self.links, tuple(AgentKill(k.agent, k.step, step) if k.agent == agent
                                           else k for k in self.kills), self.seed)


def _pair(x: Any) -> tuple[int, int]:
    lo, hi = (int(v) for v in x)
    return lo, hi
