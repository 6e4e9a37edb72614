r"""The pace of a run, derived once: :class:`Pacing`.

A run steps at :math:`t_k = kh` in model time; on the wall clock each step lasts the *period*
:math:`h \cdot \text{time scale}` (the time scale is wall seconds per model second: 1 is real
time, 3 three times slower). The runner derives the period from ``h`` and ``--time-scale`` and
sends it in the start message (``period_ns``); an agent, the dashboard and the report derive the
time scale back from it and ``h``. Every one of them does so here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from etswarm.protocol.errors import SpecError

__all__ = ["Pacing"]


@dataclass(frozen=True)
class Pacing:
    """``h`` (model seconds per step) and the ``time_scale`` (wall seconds per model second)."""

    h: float
    time_scale: float = 1.0

    def __post_init__(self) -> None:
        for name in ("h", "time_scale"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise SpecError(f"must be a finite number > 0, got {v!r}", field=name)

    @classmethod
    def of_period(cls, h: float, period_ns: float) -> Pacing:
        """The pacing of a run whose start message says ``period_ns`` per step of ``h``."""
        return cls(h, float(period_ns) / (h * 1e9))

    @property
    def period_s(self) -> float:
        """Wall seconds per step: :math:`h \\cdot` time scale."""
        return self.h * self.time_scale

    @property
    def period_ns(self) -> float:
        """Wall nanoseconds per step (the start message's ``period_ns``)."""
        return self.h * self.time_scale * 1e9

    @property
    def period_ms(self) -> float:
        return self.h * self.time_scale * 1e3

    @property
    def period_us(self) -> float:
        return self.h * self.time_scale * 1e6

    def wall_seconds(self, steps: int) -> float:
        """How long ``steps`` steps last on the wall clock."""
        return float(steps) * self.h * self.time_scale

    def describe(self) -> str:
        """``h = 0.001 s × 2 (2 ms per step)``."""
        return f"h = {self.h:g} s × {self.time_scale:g} ({self.period_ms:.3g} ms per step)"
