"""Theorem 3's bound as plain numbers and back (a bound computed once, handed to another process).

``etswarm run`` computes the bound before its agents start; its dashboard, a separate process,
reads it instead of repeating the beta scan.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.theory.transient import TransientConstant

__all__ = ["bound_to_dict", "bound_from_dict"]


def _out(x: Any) -> Any:
    return "inf" if isinstance(x, float) and math.isinf(x) else x


def bound_to_dict(bound: InterEventBound) -> dict[str, Any]:
    """The bound's constants as plain numbers (JSON: ``inf`` kept as the string ``"inf"``)."""
    d = {f.name: _out(getattr(bound, f.name)) for f in dataclasses.fields(bound)
         if f.name != "beta_info"}
    info = bound.beta_info
    d["beta_info"] = None if info is None else {k: _out(v) for k, v in
                                                 dataclasses.asdict(info).items()}
    return d


def bound_from_dict(d: dict[str, Any]) -> InterEventBound:
    """Inverse of :func:`bound_to_dict` (validated like any bound)."""
    def num(x: Any) -> Any:
        return math.inf if x == "inf" else x

    info = d.get("beta_info")
    beta_info = None if info is None else TransientConstant(**{k: num(v)
                                                              for k, v in info.items()})
    return InterEventBound(**{k: num(v) for k, v in d.items() if k != "beta_info"},
                           beta_info=beta_info)
