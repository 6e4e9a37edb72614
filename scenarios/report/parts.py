r"""The parts of a swarm run's report (:class:`~etswarm.scenarios.report.model.SwarmReport`).

Each is a :class:`~etswarm.scenarios.results.jsonout.JsonPart`: typed fields that are its JSON
keys (a contract: extend, never rename or drop). :mod:`.model` documents how they make the
report.
"""

from __future__ import annotations

from typing import Annotated, ClassVar, Literal

from pydantic import Field, StrictBool

from etswarm.scenarios.results.jsonout import JsonPart
from etswarm.scenarios.results.summary import FaultLine

__all__ = ["Timing", "Latency", "Jitter", "Comparison", "Difference",
           "EventsDifference", "EstimateDifference", "FinalDifference", "ReferenceInfo",
           "Broadcasts", "ErrorSeries", "Records", "Incident", "FaultEffect", "LinkEffect",
           "KillEffect", "TotalEffect", "RunInfo", "RejectCount", "Rejects", "Security",
           "Forcing"]


class Latency(JsonPart):
    """Publish to the receiver's Zenoh callback, µs, over ``count`` messages received."""

    p50: float | None
    p99: float | None
    max: float | None
    count: int


class Jitter(JsonPart):
    """Wake-up lateness of the agents' step timers, µs."""

    p50: float | None
    p99: float | None
    max: float | None


class Timing(JsonPart):
    """``deadline_misses``: broadcasts and leader samples applied after their step."""

    deadline_misses: int
    latency_us: Latency
    tick_jitter_us: Jitter


class EventsDifference(JsonPart):
    """Follower ``follower``'s event ``event_index`` (0 is its :math:`t_0` event) is at another
    step (``None``: it has no such event) in the swarm than in the reference."""

    what: Literal["events"]
    follower: int
    event_index: int
    step: int
    swarm_step: int | None
    reference_step: int | None


class EstimateDifference(JsonPart):
    r"""Follower ``follower``'s error :math:`\|\eta_i(t_k) - v(t_k)\|` at step ``step``."""

    what: Literal["estimate"]
    follower: int
    step: int
    swarm_error: float | None
    reference_error: float | None


class FinalDifference(JsonPart):
    """Follower ``follower``'s final estimate differs by ``difference`` (max abs)."""

    what: Literal["final estimate"]
    follower: int
    step: int
    difference: float | None


#: where the swarm first differs from a reference
Difference = Annotated[EventsDifference | EstimateDifference | FinalDifference,
                       Field(discriminator="what")]


class ReferenceInfo(JsonPart):
    """The reference: its simulator (per-agent or vectorised), its events after :math:`t_0`,
    the steps compared, the largest final difference and the tolerance."""

    max_final_eta_difference: float | None
    tolerance: float
    events: dict[str, int]
    simulator: str
    compared_steps: int


class Comparison(JsonPart):
    """The swarm against the exact simulator (``matches_reference``, ``first_difference``),
    against the replay of the deliveries it saw (``matches_replay``,
    ``replay_first_difference``; ``None`` when nothing was late or no replay can be made), over
    ``compared_steps`` (a ``partial`` run's: those every agent made), and the verdict in one
    word and one sentence (:mod:`.verdict`)."""

    # strict: a report.json saying "yes" or 1 is damaged, not a match
    matches_reference: StrictBool | None  # None: not checked (followers left out, no difference)
    first_difference: Difference | None
    matches_replay: StrictBool | None
    replay_first_difference: Difference | None
    reference: ReferenceInfo
    partial: str | None
    diverged_at_step: int | None
    compared_steps: int
    verdict: str | None = None
    verdict_reason: str | None = None


class Broadcasts(JsonPart):
    """``sent`` and ``periodic`` after :math:`t_0` (``initial``: the :math:`N` at
    :math:`t_0`; ``sent_with_t0``, ``periodic_with_t0`` with them), in bytes, the saving, the
    late ones, the messages received."""

    sent: int
    initial: int
    periodic: int
    bytes_sent: int
    bytes_periodic: int
    message_bytes: int
    saving: float | None
    deadline_misses_events: int
    deadline_misses_samples: int
    received: int
    sent_with_t0: int | None = None
    periodic_with_t0: int | None = None


class ErrorSeries(JsonPart):
    r""":math:`\max_i\|\eta_i - v\|` at about ten steps of the run."""

    step: list[int]
    t: list[float]
    max: list[float | None]


class Incident(JsonPart):
    """One agent's death as the runner saw it
    (:class:`~etswarm.agents.runner.casualties.Incident`)."""

    agent: int
    planned: bool
    step: int
    cause: str
    detected_unix_ns: int | None = None
    log_line: str = ""
    restart_planned: int | None = None
    restarted: bool = False
    detection_ms: float | None = None
    pid: int | None = None
    process_agents: list[int] = Field(default_factory=list)


class Records(JsonPart):
    """Each agent's steps done, the deaths (``incidents``; ``dead_agents``: those that did not
    complete), where each trace came from (reply, file or wire), and the followers left out for
    want of a usable record."""

    steps_done: dict[str, int]
    incidents: list[Incident]
    dead_agents: list[int]
    trace_sources: dict[str, str]
    #: by follower id: why it has no usable record (not compared)
    left_out: dict[str, str] = Field(default_factory=dict)
    #: by agent id: each record refused (:mod:`etswarm.agents.records.validate`), also when
    #: another one of that agent's was used
    records_refused: dict[str, str] = Field(default_factory=dict)


class LinkEffect(JsonPart):
    messages: int
    dropped: int
    delayed: int
    mean_delay_steps: float


class FollowerKillEffect(JsonPart):
    error_at_death: float | None
    error_at_rejoin: float | None
    final_error: float | None


class KillEffect(JsonPart):
    FLAT: ClassVar[tuple[str, ...]] = ("follower",)

    died_at_step: int | None
    noticed_after_ms: float | None
    rejoined_at_step: int | None
    restart_planned: int | None
    follower: FollowerKillEffect | None = None


class TotalEffect(JsonPart):
    final_error_without_faults: float | None


class LinkFaultEffect(FaultLine):
    kind: Literal["link"]
    effect: LinkEffect


class KillFaultEffect(FaultLine):
    kind: Literal["kill"]
    effect: KillEffect


class TotalFaultEffect(FaultLine):
    kind: Literal["total"]
    effect: TotalEffect


#: one injected fault next to its effect (``docs/faults.md``)
FaultEffect = Annotated[LinkFaultEffect | KillFaultEffect | TotalFaultEffect,
                        Field(discriminator="kind")]


class RunInfo(JsonPart):
    """The run's id and directory, its pacing, its timings (s), the messages it refused as
    invalid, (``secure``, in a run's own report) its security mode, and how its agents ran:
    ``mode`` ``"processes"`` or ``"in-process"`` (tasks of one process over the in-memory
    network: ``etswarm.run(..., in_process=True)``), ``virtual_time`` whether its clock was
    virtual (``period_ms`` is then of virtual time, not of the wall clock); both absent when
    not known (a report rebuilt from the files of a run, or of an earlier version)."""

    OMIT_NONE: ClassVar[tuple[str, ...]] = ("secure", "mode", "virtual_time")

    run_id: str
    run_dir: str
    time_scale: float
    window: float
    period_ms: float
    timings_s: dict[str, float]
    invalid_messages: int
    secure: str | None = None
    mode: Literal["processes", "in-process"] | None = None
    virtual_time: bool | None = None

    @property
    def pacing_text(self) -> str:
        """How the steps were paced, in words: the period of a step, of the wall clock or of
        virtual time (a run of thousands of steps then takes milliseconds)."""
        clock = " of virtual time" if self.virtual_time else ""
        return f"{self.period_ms:.3g} ms{clock} per step"


class RejectCount(JsonPart):
    total: int
    by_reason: dict[str, int]


class Rejects(RejectCount):
    """What the agents and the runner refused (:mod:`etswarm.protocol.wire.inbound`)."""

    per_agent: dict[str, RejectCount]
    runner: RejectCount


class Security(JsonPart):
    rejects: Rejects


class Forcing(JsonPart):
    """The problem was refused (Theorem 1) and ran with ``--force``, for these reasons."""

    forced: bool
    forced_reasons: list[str]


