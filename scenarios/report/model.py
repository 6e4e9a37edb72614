r"""The report of a swarm run as one typed object: :class:`SwarmReport`.

It is built once (:func:`~etswarm.scenarios.report.build.build_report`), written to
``report.json`` (:meth:`~etswarm.scenarios.results.jsonout.JsonPart.to_json`), read back by
``etswarm report`` (:meth:`SwarmReport.read`) and printed from its attributes
(:func:`~etswarm.scenarios.report.render.render_report`). Its parts (:mod:`.parts`):

* what every run has (:class:`~etswarm.scenarios.results.summary.RunSummary`, the ``simulate
  --json`` keys): the events (``counts``), Theorem 3's check (``theorem3``), one row per
  follower (``per_follower``);
* ``timing`` (:class:`~.parts.Timing`): deadline misses, delivery latency, tick jitter;
* ``comparison`` (:class:`~.parts.Comparison`): the exact simulator against the swarm, the
  replay of the deliveries it saw, and the one verdict (:mod:`.verdict`);
* ``broadcasts`` (:class:`~.parts.Broadcasts`), ``error`` (:class:`~.parts.ErrorSeries`);
* ``records`` (:class:`~.parts.Records`): the agents' steps, deaths and trace sources;
  ``faults``: each injected fault next to its effect;
* ``run`` (:class:`~.parts.RunInfo`): ids, pacing (:class:`~etswarm.protocol.pacing.Pacing`),
  timings, security mode;
* ``security`` (:class:`~.parts.Security`): the messages refused; ``forcing``
  (:class:`~.parts.Forcing`): a run of a refused problem with ``--force``.

The JSON keys are those the report always had (a contract: extend, never rename or drop;
``tests/scenarios/test_report_contract.py``): the parts' keys sit where they sat, most at the
top level (:class:`~etswarm.scenarios.results.jsonout.JsonPart`'s ``FLAT``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import ClassVar

from pydantic import ValidationError, model_validator

from etswarm.protocol.errors import SpecError
from etswarm.scenarios.report.parts import (
    Broadcasts,
    Comparison,
    ErrorSeries,
    FaultEffect,
    Forcing,
    Records,
    RunInfo,
    Security,
    Timing,
)
from etswarm.scenarios.report.verdict import VERDICTS, judge, pace_hint
from etswarm.scenarios.results.summary import RunSummary

__all__ = ["SwarmReport", "VERDICTS"]


class SwarmReport(RunSummary):
    """Everything measured in one swarm run, against the theory (module docstring)."""

    FLAT: ClassVar[tuple[str, ...]] = (*RunSummary.FLAT, "timing", "comparison", "records",
                                       "security", "forcing")

    agents: int
    timing: Timing
    comparison: Comparison
    broadcasts: Broadcasts
    error: ErrorSeries
    records: Records
    faults: list[FaultEffect]  # type: ignore[assignment]  # each fault with its effect
    run: RunInfo
    security: Security
    forcing: Forcing | None = None

    @model_validator(mode="after")
    def _judged(self) -> SwarmReport:
        """A report written before it had a verdict gets one, from what it holds."""
        if self.comparison.verdict is None:
            self.comparison.verdict, self.comparison.verdict_reason = judge(self)
        return self

    def __repr__(self) -> str:
        how = f", {self.run.mode}" if self.run.mode else ""
        return (f"SwarmReport({self.scenario!r}{how}, agents={self.agents}, steps={self.steps}, "
                f"total_events={self.counts.total_events}, verdict={self.verdict!r})")

    __str__ = __repr__

    @property
    def verdict(self) -> str:
        """One of :data:`VERDICTS` (:mod:`.verdict`)."""
        return self.comparison.verdict or "not checked"

    @property
    def verdict_reason(self) -> str:
        return self.comparison.verdict_reason or ""

    @property
    def late(self) -> int:
        """Messages applied after their step (broadcasts and leader samples)."""
        return self.timing.deadline_misses

    def pace_hint(self) -> str | None:
        """What to change when late messages made the run differ (:func:`.verdict.pace_hint`)."""
        return pace_hint(self)

    @classmethod
    def read(cls, path: Path) -> SwarmReport:
        """``report.json`` at ``path``; :class:`SpecError` naming the file and the first wrong
        key when it is not a report of this version."""
        try:
            data = json.loads(path.read_text())
        except (OSError, ValueError) as exc:
            raise SpecError(f"report.json is unreadable ({exc})", source=str(path)) from None
        return cls.from_json(data, source=str(path))

    @classmethod
    def from_json(cls, data: object, *, source: str = "report.json") -> SwarmReport:
        try:
            return cls.model_validate(data)
        except ValidationError as exc:
            e = exc.errors()[0]
            where = ".".join(str(x) for x in e["loc"]) or "the object"
            raise SpecError(f"report.json is not a report of a run of this version ({where}: "
                            f"{e['msg'].lower()})", source=source) from None
