r"""Triggering functions :math:`f_i(t_k)` of the event rule (4).

A follower fires at :math:`t_k` when :math:`\|\eta_i(t_k) - \hat\eta_i(t_k^-)\| > f_i(t_k)`
(strict). The paper requires :math:`f_i > 0`, bounded, :math:`f_i \to 0`; its examples are

* ``exponential``: :math:`\sigma e^{-\alpha t}` (Example 3),
* ``reciprocal``:  :math:`\sigma / (\alpha t + 1)`,
* ``log``:         :math:`\sigma \ln(1 + e^{-\alpha t})`,

and ``periodic`` is the purely time-triggered limit (fire at every step, :math:`s^i_l \equiv 1`),
represented by the threshold :math:`-\infty` so that one comparison serves every kind.

Theorems 3–4 need exponential bounds (30)
:math:`\sigma_m e^{-\alpha t_k} \le f_i(t_k) \le \sigma_M e^{-\alpha t_k}`;
:func:`exponential_envelope` returns such constants for a set of triggers.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from etswarm.protocol.errors import SpecError

__all__ = ["TRIGGER_KINDS", "Trigger", "ExponentialEnvelope", "exponential_envelope"]

TRIGGER_KINDS = ("exponential", "reciprocal", "log", "periodic")


@dataclass(frozen=True)
class Trigger:
    """One follower's triggering function ``f(t)``."""

    kind: str
    sigma: float = 1.0
    alpha: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in TRIGGER_KINDS:
            raise SpecError(f"unknown trigger kind {self.kind!r}; expected one of "
                            f"{', '.join(TRIGGER_KINDS)}", field="trigger.kind")
        if self.kind != "periodic":
            if not (math.isfinite(self.sigma) and self.sigma > 0):
                raise SpecError(f"must be a finite number > 0, got {self.sigma!r}",
                                field="trigger.sigma")
            if not (math.isfinite(self.alpha) and self.alpha >= 0):
                raise SpecError(f"must be a finite number >= 0, got {self.alpha!r}",
                                field="trigger.alpha")

    def threshold(self, t: np.ndarray | float) -> np.ndarray:
        """Return :math:`f(t)` elementwise (``-inf`` for ``periodic``)."""
        t = np.asarray(t, dtype=float)
        if self.kind == "exponential":
            return self.sigma * np.exp(-self.alpha * t)
        if self.kind == "reciprocal":
            return self.sigma / (self.alpha * t + 1.0)
        if self.kind == "log":
            return self.sigma * np.log1p(np.exp(-self.alpha * t))
        return np.full(t.shape, -np.inf)


@dataclass(frozen=True)
class ExponentialEnvelope:
    r"""Constants of (30): :math:`\sigma_m e^{-\alpha t}\le f_i\le\sigma_M e^{-\alpha t}`.

    ``valid_until`` is ``inf`` when the bounds hold for all :math:`t \ge 0`, else the last time
    (the horizon) up to which they were verified on the sampling grid.
    """

    sigma_m: float
    sigma_M: float
    alpha: float
    valid_until: float
    how: str


def exponential_envelope(triggers: Sequence[Trigger], *, h: float, steps: int,
                         alpha: float | None = None) -> ExponentialEnvelope | None:
    r"""Exponential bounds (30) for all ``triggers`` at once, or ``None`` (periodic).

    * all ``exponential`` with one :math:`\alpha`: :math:`\sigma_m = \min\sigma_i`,
      :math:`\sigma_M = \max\sigma_i`, valid for all :math:`t`;
    * ``log`` (and exponential) with one :math:`\alpha`:
      :math:`x\ln 2 \le \ln(1+x) \le x` on :math:`[0, 1]` gives
      :math:`\sigma\ln 2\, e^{-\alpha t} \le \sigma\ln(1+e^{-\alpha t}) \le \sigma e^{-\alpha t}`;
    * otherwise (``reciprocal`` or mixed rates) no global exponential bound exists; the
      constants are taken over the simulated horizon :math:`t_k = kh`, :math:`k \le` ``steps``,
      which is all Theorem 3's proof uses for events up to that step. The rate defaults to
      the smallest :math:`\alpha_i` of the exponential/log triggers, or 0.
    """
    if any(tr.kind == "periodic" for tr in triggers):
        return None
    kinds = {tr.kind for tr in triggers}
    alphas = {tr.alpha for tr in triggers}
    if alpha is None and kinds <= {"exponential", "log"} and len(alphas) == 1:
        a = alphas.pop()
        lo = min(tr.sigma * (math.log(2.0) if tr.kind == "log" else 1.0) for tr in triggers)
        hi = max(tr.sigma for tr in triggers)
        how = "exact exponential bounds" if kinds == {"exponential"} else \
            "log(1+x) in [x ln2, x] on [0,1]"
        return ExponentialEnvelope(lo, hi, a, math.inf, how)
    if alpha is None:
        rates = [tr.alpha for tr in triggers if tr.kind in ("exponential", "log")]
        alpha = min(rates) if rates else 0.0
    t = np.arange(steps + 1, dtype=float) * h
    g = np.array([tr.threshold(t) * np.exp(alpha * t) for tr in triggers])
    return ExponentialEnvelope(float(g.min()), float(g.max()), float(alpha), float(t[-1]),
                               f"bounds taken over the horizon t <= {t[-1]:g} with alpha={alpha:g}")
