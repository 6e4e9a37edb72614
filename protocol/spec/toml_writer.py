"""TOML out: a scenario model written back as TOML that reads back to an equal scenario.

The scenario's shape is fixed (tables, arrays of tables, numbers, strings, lists), so a small
emitter suffices and adds no dependency; :func:`emit_toml` is what ``Scenario.to_toml`` calls.
"""

from __future__ import annotations

import math
import types
import typing
from typing import Annotated

from pydantic import BaseModel

__all__ = ["toml_str", "toml_value", "model_in", "emit_toml"]


def toml_str(s: str) -> str:
    out = []
    for ch in s:
        if ch in '"\\':
            out.append("\\" + ch)
        elif ch == "\n":
            out.append("\\n")
        elif (ord(ch) < 0x20 and ch != "\t") or ord(ch) == 0x7F:
            out.append(f"\\u{ord(ch):04X}")
        else:
            out.append(ch)
    return '"' + "".join(out) + '"'


def toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write non-finite float {value!r}")
        return repr(value)
    if isinstance(value, str):
        return toml_str(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def model_in(annotation: object) -> type[BaseModel] | None:
    """The model class inside ``annotation`` (``M``, ``M | None``, ``list[M]``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (list, typing.Union, types.UnionType, Annotated):
        for arg in typing.get_args(annotation):
            found = model_in(arg)
            if found is not None:
                return found
    return None


def _emit(model: BaseModel, path: str, lines: list[str]) -> None:
    tables: list[tuple[str, BaseModel]] = []
    arrays: list[tuple[str, list[BaseModel]]] = []
    for key, info in type(model).model_fields.items():
        value = getattr(model, key)
        if value is None or value == "" or (value == [] and model_in(info.annotation)):
            continue
        if isinstance(value, BaseModel):
            tables.append((key, value))
        elif isinstance(value, list) and value and isinstance(value[0], BaseModel):
            arrays.append((key, value))
        else:
            line = f"{info.alias or key} = {toml_value(value)}"
            if len(line) > 100 and isinstance(value, list):
                line = f"{key} = [\n" + "".join(f"    {toml_value(x)},\n" for x in value) + "]"
            lines.append(line)
    for key, sub in tables:
        full = f"{path}.{key}" if path else key
        lines += ["", f"[{full}]"]
        _emit(sub, full, lines)
    for key, items in arrays:
        full = f"{path}.{key}" if path else key
        for item in items:
            lines += ["", f"[[{full}]]"]
            _emit(item, full, lines)


def emit_toml(model: BaseModel) -> str:
    """``model`` (a scenario) as TOML text."""
    lines: list[str] = []
    _emit(model, "", lines)
    return "\n".join(lines).strip("\n") + "\n"
