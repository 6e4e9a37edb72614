"""The ``[faults]`` section of a scenario file: injected link faults and agent kills.

Pure data for :class:`~etswarm.protocol.faults.FaultPlan` (its docstring and ``docs/faults.md``
give the semantics)::

    [faults]
    seed = 1                  # of the drop and delay draws (default 0)

    [[faults.links]]          # 'from' and 'to' absent: every link
    from = 0                  # the sender (0 = the leader); absent: every sender
    to = 2                    # the receiving follower; absent: every follower
    drop = 0.2                # probability that a message is lost
    delay = 3                 # steps, or [1, 5] for a whole number drawn in 1..5

    [[faults.kills]]
    agent = 2                 # dies at the start of step 1500 ...
    step = 1500
    restart = 2500            # ... and rejoins at step 2500 (absent: stays dead)
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator

from etswarm.protocol.faults import AgentKill, FaultPlan, LinkFault

__all__ = ["LinkFaultSpec", "KillSpec", "FaultsSpec"]

_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True,
                     populate_by_name=True)

Steps = Annotated[int, Field(ge=0)]


class LinkFaultSpec(BaseModel):
    """``[[faults.links]]``: drop probability and delay (steps) on the links ``from -> to``."""

    model_config = _CONFIG

    src: Annotated[int, Field(ge=0)] | None = Field(default=None, alias="from", examples=[0])
    dst: Annotated[int, Field(ge=1)] | None = Field(default=None, alias="to", examples=[2])
    drop: Annotated[float, Field(ge=0, lt=1)] = Field(default=0.0, examples=[0.2])
    delay: Steps | list[Steps] = Field(default=0, examples=[3, [1, 5]])

    @field_validator("delay")
    @classmethod
    def _check_delay(cls, delay: int | list[int]) -> int | list[int]:
        if isinstance(delay, list) and (len(delay) != 2 or delay[0] > delay[1]):
            raise ValueError(f"expected steps >= 0 or [lo, hi] with lo <= hi, got {delay!r}")
        return delay

    def fault(self) -> LinkFault:
        lo, hi = (self.delay, self.delay) if isinstance(self.delay, int) else self.delay
        return LinkFault(self.src, self.dst, float(self.drop), (int(lo), int(hi)))


class KillSpec(BaseModel):
    """``[[faults.kills]]``: agent ``agent`` dies at step ``step``, rejoins at ``restart``."""

    model_config = _CONFIG

    agent: Annotated[int, Field(ge=0)] = Field(examples=[2])
    step: Annotated[int, Field(ge=1)] = Field(examples=[1500])
    restart: Annotated[int, Field(ge=1)] | None = Field(default=None, examples=[2500])

    def kill(self) -> AgentKill:
        return AgentKill(self.agent, self.step, self.restart)


class FaultsSpec(BaseModel):
    """``[faults]``: the seed of the draws, link faults and agent kills."""

    model_config = _CONFIG

    seed: Annotated[int, Field(ge=0)] = 0
    links: list[LinkFaultSpec] = Field(default_factory=list)
    kills: list[KillSpec] = Field(default_factory=list)

    def plan(self) -> FaultPlan:
        return FaultPlan(tuple(f.fault() for f in self.links),
                         tuple(k.kill() for k in self.kills), self.seed)
