"""JSON output: one helper that makes any result JSON-ready (non-finite numbers become null), and
:class:`JsonPart`, the base of the typed ``--json`` objects (the swarm report, the simulation's
summary)."""

from __future__ import annotations

import json
import math
from typing import Any, ClassVar, get_args

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    SerializerFunctionWrapHandler,
    model_serializer,
    model_validator,
)

__all__ = ["json_safe", "dumps", "JsonPart"]


def json_safe(x: Any) -> Any:
    """``x`` with every non-finite float as ``None``, numpy scalars and arrays as Python values,
    tuples as lists; dict keys are kept (``--json`` keys are a contract)."""
    if isinstance(x, BaseModel):
        return json_safe(x.model_dump(mode="json"))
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


class JsonPart(BaseModel):
    """A part of a ``--json`` object, typed: its fields are its keys (a contract: extend, never
    rename or drop).

    Two class attributes shape the JSON without changing the Python object:

    * ``FLAT`` — fields holding a part whose keys sit at *this* object's level (the report's
      keys were flat before it had parts); ``None`` leaves them out;
    * ``OMIT_NONE`` — fields left out when ``None`` (keys present only where they apply).

    Keys a reader does not know are kept (``extra="allow"``): a newer file read by an older
    version loses nothing when written back.
    """

    model_config = ConfigDict(extra="allow", validate_assignment=True)

    FLAT: ClassVar[tuple[str, ...]] = ()
    OMIT_NONE: ClassVar[tuple[str, ...]] = ()

    @classmethod
    def json_keys(cls) -> set[str]:
        """The keys this part writes at its own level (its flat parts' keys included)."""
        out: set[str] = set()
        for name, f in cls.model_fields.items():
            if name in cls.FLAT:
                out |= _part_type(f.annotation).json_keys()
            else:
                out.add(f.alias or name)
        return out

    @model_validator(mode="before")
    @classmethod
    def _gather_flat_parts(cls, data: Any) -> Any:
        if not isinstance(data, dict) or not cls.FLAT:
            return data
        data = dict(data)
        for name in cls.FLAT:
            if name in data:
                continue
            keys = _part_type(cls.model_fields[name].annotation).json_keys()
            if any(k in data for k in keys):
                data[name] = {k: data.pop(k) for k in list(data) if k in keys}
        return data

    @model_serializer(mode="wrap")
    def _spread_flat_parts(self, handler: SerializerFunctionWrapHandler) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for k, v in handler(self).items():
            if k in self.FLAT:
                out.update(v or {})
            elif not (v is None and k in self.OMIT_NONE):
                out[k] = v
        return out

    def to_json(self) -> dict[str, Any]:
        """The JSON object (non-finite numbers as ``null``, :func:`json_safe`)."""
        return json_safe(self.model_dump(mode="json"))


def _part_type(annotation: Any) -> type[JsonPart]:
    """The :class:`JsonPart` class in ``annotation`` (``X`` or ``X | None``)."""
    for t in (annotation, *get_args(annotation)):
        if isinstance(t, type) and issubclass(t, JsonPart):
            return t
    raise TypeError(f"a FLAT field must hold a JsonPart, not {annotation!r}")
