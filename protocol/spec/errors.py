"""Scenario errors as one line each: ``source: field: message``, the field as the user wrote it.

:func:`from_pydantic` turns pydantic's first error (:func:`first_error`: an unknown key before
the missing one it was a typo of) into a :class:`~etswarm.protocol.errors.
SpecError` whose field is a dotted path (``graph.edges[3]``, ``trigger.agents[0].id``) and
whose message says what was wrong and how to fix it: a missing key gets an example, an unknown
key the closest allowed one, a wrong type the type wanted. Validators raise :class:`InsideError`
to point at a location inside the field they check.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from typing import Any

from pydantic import BaseModel

from etswarm.protocol.errors import SpecError
from etswarm.protocol.spec.toml_writer import model_in, toml_value

__all__ = ["InsideError", "from_pydantic", "first_error", "with_source", "describe"]


class InsideError(ValueError):
    """A validator's error at ``sub``, a location *inside* the field being validated."""

    def __init__(self, sub: tuple[int | str, ...], message: str):
        super().__init__(message)
        self.sub = sub
        self.message = message


def _join(loc: Sequence[int | str]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _model_at(root: type[BaseModel], loc: Sequence[int | str]) -> type[BaseModel] | None:
    """The model class that validates the table at ``loc`` (``()`` is the whole file)."""
    cls: type[BaseModel] | None = root
    for part in loc:
        if isinstance(part, int):
            continue
        if cls is None or part not in cls.model_fields:
            return None
        cls = model_in(cls.model_fields[part].annotation)
    return cls


def _where(loc: Sequence[int | str]) -> str:
    if not loc:
        return "at the top level"
    return f"in {_join(loc)}" if any(isinstance(p, int) for p in loc) else f"in [{_join(loc)}]"


def describe(x: object) -> str:
    if isinstance(x, dict):
        return "a table"
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, list):
        return f"the list {x!r}" if len(repr(x)) <= 60 else "a list"
    return repr(x)


def _raw_message(exc: SpecError) -> str:
    """The message of ``exc`` without the ``source: field: `` prefix."""
    text = getattr(exc, "message", None) or str(exc)
    for prefix in (exc.source, exc.field):
        if prefix and text.startswith(f"{prefix}: "):
            text = text[len(prefix) + 2:]
    return text


def with_source(exc: SpecError, source: str) -> SpecError:
    return type(exc)(_raw_message(exc), field=exc.field, source=source)


def first_error(errors: Sequence[dict[str, Any]]) -> tuple[dict[str, Any], list[str]]:
    """The error to report of pydantic's ``errors``, and the keys missing beside it.

    A typo (``hh = 0.1`` for ``h``, a ``[triger]`` section) makes two errors: the key it
    should have been is missing, the one written is unknown. The unknown one is reported — it
    is what was typed, and the missing key is the likely fix — else the first error."""
    missing: dict[tuple[Any, ...], list[str]] = {}
    for e in errors:
        if e["type"] == "missing" and e["loc"]:
            missing.setdefault(tuple(e["loc"][:-1]), []).append(str(e["loc"][-1]))
    for e in errors:
        if e["type"] == "extra_forbidden" and tuple(e["loc"][:-1]) in missing:
            return e, missing[tuple(e["loc"][:-1])]
    return errors[0], []


def _unknown(loc: tuple[Any, ...], given: Any, source: str, root: type[BaseModel],
             missing: Sequence[str]) -> SpecError:
    """An unknown key (or section: a table) with the likely name: a missing key like it first,
    else the closest allowed one (:mod:`difflib`)."""
    parent, key = loc[:-1], str(loc[-1])
    cls = _model_at(root, parent)
    fields = cls.model_fields if cls is not None else {}
    names = [f.alias or k for k, f in fields.items()]
    close = (difflib.get_close_matches(key, list(missing), n=1, cutoff=0.5)
             or difflib.get_close_matches(key, names, n=1))
    field = _join(loc)
    tables = [f.alias or k for k, f in fields.items() if model_in(f.annotation) is not None]
    if isinstance(given, dict) and not parent:
        guess = f"did you mean [{close[0]}]? " if close else "remove it or rename it: "
        others = [n for n in names if n not in tables]
        return SpecError(f"unknown key '{key}' at the top level (the section [{key}]); "
                         f"{guess}sections are "
                         + ", ".join(f"[{n}]" for n in tables)
                         + (f" (and the keys {', '.join(others)})" if others else ""),
                         field=field, source=source)
    guess = f"did you mean '{close[0]}'? " if close else ""
    return SpecError(f"unknown key '{key}' {_where(parent)}; {guess}allowed keys are "
                     f"{', '.join(names)}", field=field, source=source)


def from_pydantic(err: dict[str, Any], source: str, root: type[BaseModel],
                  missing: Sequence[str] = ()) -> SpecError:
    """Turn a pydantic error (:func:`first_error`'s) into a :class:`SpecError` with a dotted
    field; ``missing``: the keys missing beside an unknown one (its likely name)."""
    kind, loc, given = err["type"], tuple(err["loc"]), err.get("input")
    ctx = err.get("ctx") or {}
    cause = ctx.get("error")
    if isinstance(cause, SpecError):
        return with_source(cause, source)
    if isinstance(cause, InsideError):
        return SpecError(cause.message, field=_join(loc + cause.sub), source=source)
    field = _join(loc)
    if kind == "missing":
        parent, key = loc[:-1], loc[-1]
        cls = _model_at(root, parent)
        info = cls.model_fields.get(str(key)) if cls is not None else None
        if info is not None and model_in(info.annotation) is not None:
            return SpecError(f"required section [{field}] is missing; add it "
                             "(see docs/scenario-format.md)", field=field, source=source)
        hint = ""
        if info is not None and info.examples:
            hint = f", e.g. {key} = {toml_value(info.examples[0])}"
        return SpecError(f"required key '{key}' is missing {_where(parent)}; add it{hint}",
                         field=field, source=source)
    if kind == "extra_forbidden":
        return _unknown(loc, given, source, root, missing)
    messages = {
        "model_type": f"expected a table ([{field}] section), got {describe(given)}",
        "model_attributes_type": f"expected a table ([{field}] section), got {describe(given)}",
        "float_type": f"expected a number, got {describe(given)}",
        "int_type": f"expected an integer, got {describe(given)}",
        "string_type": f"expected a string in double quotes, got {describe(given)}",
        "list_type": f"expected a list [...], got {describe(given)}",
        "finite_number": f"must be a finite number, got {describe(given)}; NaN and inf are "
                         "not allowed",
        "greater_than": f"must be > {ctx.get('gt', 0):g}, got {describe(given)}",
        "greater_than_equal": f"must be >= {ctx.get('ge', 0):g}, got {describe(given)}",
    }
    if kind in messages:
        return SpecError(messages[kind], field=field, source=source)
    message = str(cause) if cause is not None else err["msg"]
    return SpecError(message, field=field or None, source=source)
