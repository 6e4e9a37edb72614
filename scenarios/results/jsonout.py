"""JSON output: one helper that makes any result JSON-ready (non-finite numbers become null)."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

__all__ = ["json_safe", "dumps"]


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float as ``None``, numpy scalars and arrays as Python values,
    tuples as lists; dict keys are kept (``--json`` keys are a contract)."""
    if isinstance(x, dict):
        return {k: json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return float(x) if math.isfinite(x) else None
    return x


def dumps(x: Any, *, indent: int | None = None) -> str:
    """``json.dumps`` of :func:`json_safe` (strict JSON: no NaN, no Infinity)."""
    return json.dumps(json_safe(x), indent=indent, allow_nan=False)
