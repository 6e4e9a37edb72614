r"""Scenario files: the TOML model, its validation, and the loader.

A scenario fixes everything one run of the distributed observer needs: the leader
:math:`\dot v = S v` (eq. (leader)), the digraph and its leader-following matrix :math:`H`
(Section 2.1, Assumption 1), the sampling period :math:`h` and gain :math:`\mu` of the
time-triggered observer (compensator)

.. math:: \dot\eta_i = S\eta_i + \mu\, d_i \sum_{j\in\mathcal N_i} (\hat\eta_j - \hat\eta_i),

with the optional gains :math:`d_i` of the modified observer (compensatorcancel, Corollary 3;
:math:`d_i = 1` otherwise), the triggering functions :math:`f_i` of (setrigger), the initial
states and the horizon. The reference of every key is ``docs/scenario-format.md``.

The models keep plain lists and floats (pydantic at the edge); numpy arrays come from methods
such as :meth:`Scenario.S` and :meth:`Scenario.topology`. Every problem, from a TOML syntax error
to a graph without a spanning tree, is raised as :class:`~protocol.errors.SpecError` whose text
reads ``source: field: message`` with ``field`` a dotted path (``graph.edges[3]``,
``trigger.agents[0].id``); only the first problem is reported.

Example
-------
>>> sc = parse_scenario('''
... name = "tiny"
... [system]
... S = [[0.0, 1.0], [-1.0, 0.0]]
... [graph]
... followers = 1
... edges = [[0, 1]]
... [observer]
... h = 0.01
... mu = 1.0
... [trigger]
... kind = "periodic"
... [initial]
... v = [1.0, 0.0]
... [run]
... steps = 10
... ''')
>>> sc.topology().H
array([[1.]])
>>> parse_scenario(sc.to_toml()) == sc
True
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
import types
import typing
from collections.abc import Sequence
from os import PathLike
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from .errors import SpecError
from .graph import Topology, topology_from_edges, topology_from_H
from .triggers import TRIGGER_KINDS, ExponentialEnvelope, Trigger, exponential_envelope
from .validate import as_matrix

__all__ = [
    "ETA_KEYWORDS",
    "SystemSpec",
    "GraphSpec",
    "ObserverSpec",
    "TriggerOverride",
    "TriggerSpec",
    "InitialSpec",
    "RunSpec",
    "Scenario",
    "parse_scenario",
    "load_scenario",
    "scenario_from_dict",
]

#: string values accepted by ``initial.eta``
ETA_KEYWORDS = ("zeros", "random")

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")

_CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

Positive = Annotated[float, Field(gt=0)]


class _InsideError(ValueError):
    """A validator's error at ``sub``, a location *inside* the field being validated."""

    def __init__(self, sub: tuple[int | str, ...], message: str):
        super().__init__(message)
        self.sub = sub
        self.message = message


def _is_number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _count(k: int, noun: str) -> str:
    """``"1 entry"``, ``"3 entries"``, ``"2 vectors"``."""
    if k == 1:
        return f"1 {noun}"
    return f"{k} {noun[:-1]}ies" if noun.endswith("y") else f"{k} {noun}s"


def _square_matrix(rows: list[list[float]], name: str) -> list[list[float]]:
    """Check that ``rows`` is a non-empty square matrix (ragged rows named), return it."""
    if not rows:
        raise SpecError("is empty; expected a non-empty square matrix [[...], ...]", field=name)
    for r, row in enumerate(rows[1:], start=1):
        if len(row) != len(rows[0]):
            raise SpecError(f"row {r} has {_count(len(row), 'entry')} but row 0 has "
                            f"{_count(len(rows[0]), 'entry')}; "
                            "every row must have the same length", field=name)
    as_matrix(rows, name=name, square=True)
    return rows


class SystemSpec(BaseModel):
    r"""``[system]``: the leader :math:`\dot v = S v`, :math:`v\in\mathbb R^n` (eq. (leader))."""

    model_config = _CONFIG

    S: list[list[float]] = Field(description="leader matrix, n×n",
                                 examples=[[[0.0, 1.0], [-1.0, 0.0]]])

    @field_validator("S")
    @classmethod
    def _check_S(cls, S: list[list[float]]) -> list[list[float]]:
        return _square_matrix(S, "system.S")


class GraphSpec(BaseModel):
    """``[graph]``: followers ``1..N`` and edges ``[from, to(, weight)]`` (0 = leader), or ``H``.

    Exactly one of ``edges`` and ``H`` is given; with ``edges``, ``followers`` is required, with
    ``H`` it is optional but must equal the size of ``H``. Assumption 1 (a spanning tree rooted
    at the leader) is checked either way.
    """

    model_config = _CONFIG

    followers: Annotated[int, Field(ge=1)] | None = Field(default=None, examples=[4])
    edges: list[list[int | float]] | None = Field(default=None, examples=[[[0, 1], [1, 2]]])
    H: list[list[float]] | None = Field(default=None, examples=[[[1.0, 0.0], [-1.0, 1.0]]])

    @field_validator("edges", mode="before")
    @classmethod
    def _check_edges(cls, edges: object) -> object:
        if not isinstance(edges, list):
            return edges  # pydantic reports the type
        out: list[list[int | float]] = []
        for e, edge in enumerate(edges):
            if not isinstance(edge, list) or len(edge) not in (2, 3):
                raise _InsideError((e,), "expected [from, to] or [from, to, weight], got "
                                         f"{edge!r}")
            for pos, what in ((0, "from"), (1, "to")):
                if not isinstance(edge[pos], int) or isinstance(edge[pos], bool):
                    raise _InsideError((e,), f"'{what}' must be an integer vertex id "
                                             f"(0 = leader, 1..N = followers), got {edge[pos]!r}")
            if len(edge) == 3:
                if not _is_number(edge[2]):
                    raise _InsideError((e,), f"weight must be a number > 0, got {edge[2]!r}")
                out.append([edge[0], edge[1], float(edge[2])])
            else:
                out.append([edge[0], edge[1]])
        return out

    @field_validator("H")
    @classmethod
    def _check_H(cls, H: list[list[float]] | None) -> list[list[float]] | None:
        return None if H is None else _square_matrix(H, "graph.H")

    @model_validator(mode="after")
    def _check_graph(self) -> GraphSpec:
        if self.edges is not None and self.H is not None:
            raise SpecError("give either 'edges' (with 'followers') or 'H', not both; remove one",
                            field="graph")
        if self.edges is None and self.H is None:
            raise SpecError("no graph given; add 'edges = [[0, 1], ...]' (with 'followers') or "
                            "'H = [[...]]'", field="graph")
        if self.H is not None and self.followers is not None and self.followers != len(self.H):
            raise SpecError(f"is {self.followers} but graph.H is {len(self.H)}×{len(self.H)}; "
                            "make them agree or drop 'followers'", field="graph.followers")
        self.topology()  # Assumption 1 and the edge checks of protocol.graph
        return self

    @property
    def N(self) -> int:
        """Number of followers."""
        return self.followers if self.followers is not None else len(self.H or ())

    def topology(self) -> Topology:
        """The :class:`~protocol.graph.Topology` (``A``, ``a0``, ``H``) of this graph."""
        if self.edges is not None:
            if self.followers is None:
                raise SpecError("required when the graph is given by 'edges'; add "
                                "'followers = N'", field="graph.followers")
            return topology_from_edges(self.followers, self.edges, field="graph.edges")
        return topology_from_H(self.H, field="graph.H")


class ObserverSpec(BaseModel):
    r"""``[observer]``: sampling period :math:`h>0`, gain :math:`\mu>0`, optional gains :math:`d_i`.

    ``D`` are the :math:`d_i > 0` of the modified observer (compensatorcancel), chosen so that
    :math:`DH` has real, positive, distinct eigenvalues (Corollary 3); one per follower.
    """

    model_config = _CONFIG

    h: Positive = Field(description="sampling period", examples=[0.001])
    mu: Positive = Field(description="observer gain", examples=[1.5])
    D: list[Positive] | None = Field(default=None, examples=[[1.0, 1.0, 4.0]])


def _valid_kind(kind: str | None) -> str | None:
    if kind is not None and kind not in TRIGGER_KINDS:
        raise ValueError(f"unknown trigger kind {kind!r}; expected one of "
                         f"{', '.join(TRIGGER_KINDS)}")
    return kind


class TriggerOverride(BaseModel):
    """``[[trigger.agents]]``: replaces ``kind``/``sigma``/``alpha`` for follower ``id``."""

    model_config = _CONFIG

    id: int = Field(description="follower 1..N", examples=[2])
    kind: str | None = Field(default=None, examples=["exponential"])
    sigma: Positive | None = Field(default=None, examples=[0.5])
    alpha: Annotated[float, Field(ge=0)] | None = Field(default=None, examples=[0.25])

    @field_validator("kind")
    @classmethod
    def _check_kind(cls, kind: str | None) -> str | None:
        return _valid_kind(kind)

    @model_validator(mode="after")
    def _check_nonempty(self) -> TriggerOverride:
        if self.kind is None and self.sigma is None and self.alpha is None:
            raise ValueError(f"the override for follower {self.id} changes nothing; give at "
                             "least one of kind, sigma, alpha")
        return self


class TriggerSpec(BaseModel):
    r"""``[trigger]``: the triggering function :math:`f_i(t_k)` of (setrigger) for every follower.

    ``exponential`` :math:`\sigma e^{-\alpha t}`, ``reciprocal`` :math:`\sigma/(\alpha t+1)`,
    ``log`` :math:`\sigma\ln(1+e^{-\alpha t})`, ``periodic`` (fire at every step, the purely
    time-triggered observer). ``bound_alpha`` is the rate of the exponential envelope
    (setriggerex) used by Theorems 3–4 (see :func:`protocol.triggers.exponential_envelope`).
    """

    model_config = _CONFIG

    kind: str = Field(examples=["exponential"])
    sigma: Positive = 1.0
    alpha: Annotated[float, Field(ge=0)] = 0.0
    bound_alpha: Annotated[float, Field(ge=0)] | None = Field(default=None, examples=[0.1])
    agents: list[TriggerOverride] = Field(default_factory=list)

    @field_validator("kind")
    @classmethod
    def _check_kind(cls, kind: str) -> str:
        _valid_kind(kind)
        return kind


class InitialSpec(BaseModel):
    """``[initial]``: leader state ``v`` (length n) and follower estimates ``eta``.

    ``eta`` is ``"zeros"`` (default), ``"random"`` (standard normal, seeded by ``run.seed``), or
    one vector of length n per follower.
    """

    model_config = _CONFIG

    v: list[float] = Field(examples=[[1.0, 0.0]])
    eta: str | list[list[float]] = Field(default="zeros", examples=["zeros"])

    @field_validator("eta", mode="before")
    @classmethod
    def _check_eta(cls, eta: object) -> object:
        if isinstance(eta, str):
            if eta not in ETA_KEYWORDS:
                raise ValueError(f"unknown value {eta!r}; expected "
                                 f"{' or '.join(map(repr, ETA_KEYWORDS))}, or a list with one "
                                 "vector per follower")
            return eta
        if not isinstance(eta, list):
            raise ValueError(f"expected {' or '.join(map(repr, ETA_KEYWORDS))}, or a list with "
                             f"one vector per follower, got {eta!r}")
        out = []
        for i, row in enumerate(eta):
            if not isinstance(row, list):
                raise _InsideError((i,), f"expected a vector [x1, ..., xn], got {row!r}")
            for q, x in enumerate(row):
                if not _is_number(x):
                    raise _InsideError((i, q), f"expected a number, got {x!r}")
                if not math.isfinite(x):
                    raise _InsideError((i, q), f"must be a finite number, got {x!r}; NaN and "
                                               "inf are not allowed")
            out.append([float(x) for x in row])
        return out


class RunSpec(BaseModel):
    """``[run]``: number of sampling steps and the seed of every random draw."""

    model_config = _CONFIG

    steps: Annotated[int, Field(ge=1)] = Field(examples=[20000])
    seed: Annotated[int, Field(ge=0)] = 0


class Scenario(BaseModel):
    """A validated scenario: everything one run needs, with numpy views through methods.

    Build one with :func:`parse_scenario` or :func:`load_scenario`. Equality compares the
    content, not where it was loaded from.
    """

    model_config = _CONFIG

    name: str = Field(examples=["paper-example-3"])
    description: str = ""
    system: SystemSpec
    graph: GraphSpec
    observer: ObserverSpec
    trigger: TriggerSpec
    initial: InitialSpec
    run: RunSpec

    _source: str = PrivateAttr(default="<string>")

    @field_validator("name")
    @classmethod
    def _check_name(cls, name: str) -> str:
        if not _NAME_RE.fullmatch(name):
            raise ValueError(f"{name!r} is not a valid name; use letters, digits, '.', '_' and "
                             "'-', starting with a letter or digit (e.g. \"paper-example-3\")")
        return name

    @model_validator(mode="after")
    def _check_dimensions(self) -> Scenario:
        n, N = self.n, self.followers
        D = self.observer.D
        if D is not None and len(D) != N:
            raise SpecError(f"has {_count(len(D), 'entry')} but there are "
                            f"{_count(N, 'follower')}; give one gain d_i per follower",
                            field="observer.D")
        seen: dict[int, int] = {}
        for k, override in enumerate(self.trigger.agents):
            where = f"trigger.agents[{k}].id"
            if not 1 <= override.id <= N:
                raise SpecError(f"follower {override.id} does not exist; followers are 1..{N}",
                                field=where)
            if override.id in seen:
                raise SpecError(f"duplicate override for follower {override.id} (already in "
                                f"trigger.agents[{seen[override.id]}]); merge them", field=where)
            seen[override.id] = k
        if len(self.initial.v) != n:
            raise SpecError(f"has length {len(self.initial.v)} but system.S is {n}×{n}; give "
                            f"{_count(n, 'entry')}", field="initial.v")
        eta = self.initial.eta
        if isinstance(eta, list):
            if len(eta) != N:
                raise SpecError(f"has {_count(len(eta), 'vector')} but there are "
                                f"{_count(N, 'follower')}; give one vector per follower, or "
                                "\"zeros\" or \"random\"", field="initial.eta")
            for i, row in enumerate(eta):
                if len(row) != n:
                    raise SpecError(f"has length {len(row)} but system.S is {n}×{n}; give "
                                    f"{_count(n, 'entry')}", field=f"initial.eta[{i}]")
        self.triggers()
        return self

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        return self.model_dump() == other.model_dump()

    __hash__ = None  # type: ignore[assignment]  # lists inside; equality is by content

    # -- numpy views --------------------------------------------------------------------------

    @property
    def source(self) -> str:
        """Where this scenario came from (a file path or ``"<string>"``); prefixes errors."""
        return self._source

    @property
    def n(self) -> int:
        """Dimension of the leader state :math:`v`."""
        return len(self.system.S)

    @property
    def followers(self) -> int:
        """Number of followers :math:`N`."""
        return self.graph.N

    def S(self) -> np.ndarray:
        r"""The leader matrix :math:`S` (n×n) of :math:`\dot v = S v`."""
        return np.array(self.system.S, dtype=float)

    def topology(self) -> Topology:
        """The communication digraph; ``.H`` is the leader-following matrix :math:`H`."""
        return self.graph.topology()

    def gains(self) -> np.ndarray:
        r"""The gains :math:`d_i` of (compensatorcancel), shape (N,); ones if ``D`` is absent."""
        if self.observer.D is None:
            return np.ones(self.followers)
        return np.array(self.observer.D, dtype=float)

    def triggers(self) -> list[Trigger]:
        """One :class:`~protocol.triggers.Trigger` per follower ``1..N``, overrides applied."""
        base = self.trigger
        out = [Trigger(base.kind, base.sigma, base.alpha) for _ in range(self.followers)]
        for o in base.agents:
            t = out[o.id - 1]
            out[o.id - 1] = Trigger(o.kind if o.kind is not None else t.kind,
                                    o.sigma if o.sigma is not None else t.sigma,
                                    o.alpha if o.alpha is not None else t.alpha)
        return out

    def envelope(self) -> ExponentialEnvelope | None:
        """The exponential bounds (setriggerex) of :meth:`triggers` over this run's horizon.

        Uses ``trigger.bound_alpha`` as the rate when given; ``None`` for periodic triggering.
        """
        return exponential_envelope(self.triggers(), h=self.observer.h, steps=self.run.steps,
                                    alpha=self.trigger.bound_alpha)

    def v0(self) -> np.ndarray:
        """Initial leader state :math:`v(0)`, shape (n,)."""
        return np.array(self.initial.v, dtype=float)

    def eta0(self) -> np.ndarray:
        r"""Initial estimates :math:`\eta_i(0)`, shape (N, n), row ``i-1`` for follower ``i``.

        ``"random"`` draws standard normal entries from ``numpy.random.default_rng(run.seed)``,
        so the same seed gives the same estimates.
        """
        N, n = self.followers, self.n
        eta = self.initial.eta
        if eta == "zeros":
            return np.zeros((N, n))
        if eta == "random":
            return np.random.default_rng(self.run.seed).standard_normal((N, n))
        return np.array(eta, dtype=float)

    # -- copies and serialisation -------------------------------------------------------------

    def with_overrides(self, *, h: float | None = None, mu: float | None = None,
                       steps: int | None = None, seed: int | None = None) -> Scenario:
        """A validated copy with ``observer.h``, ``observer.mu``, ``run.steps``, ``run.seed``
        replaced where given; invalid values raise :class:`SpecError` naming the field."""
        data = self.model_dump()
        for section, key, value in (("observer", "h", h), ("observer", "mu", mu),
                                    ("run", "steps", steps), ("run", "seed", seed)):
            if value is not None:
                data[section][key] = value
        return _validate(data, self.source)

    def to_toml(self) -> str:
        """This scenario as TOML text that :func:`parse_scenario` reads back to an equal one."""
        lines: list[str] = []
        _emit(self, "", lines)
        return "\n".join(lines).strip("\n") + "\n"


# -- TOML emitter (the fixed shape above; no dependency) -------------------------------------

def _toml_str(s: str) -> str:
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


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"cannot write non-finite float {value!r}")
        return repr(value)
    if isinstance(value, str):
        return _toml_str(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} as TOML")


def _model_in(annotation: object) -> type[BaseModel] | None:
    """The model class inside ``annotation`` (``M``, ``M | None``, ``list[M]``), if any."""
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation
    if typing.get_origin(annotation) in (list, typing.Union, types.UnionType, Annotated):
        for arg in typing.get_args(annotation):
            found = _model_in(arg)
            if found is not None:
                return found
    return None


def _emit(model: BaseModel, path: str, lines: list[str]) -> None:
    tables: list[tuple[str, BaseModel]] = []
    arrays: list[tuple[str, list[BaseModel]]] = []
    for key, info in type(model).model_fields.items():
        value = getattr(model, key)
        if value is None or value == "" or (value == [] and _model_in(info.annotation)):
            continue
        if isinstance(value, BaseModel):
            tables.append((key, value))
        elif isinstance(value, list) and value and isinstance(value[0], BaseModel):
            arrays.append((key, value))
        else:
            line = f"{key} = {_toml_value(value)}"
            if len(line) > 100 and isinstance(value, list):
                line = f"{key} = [\n" + "".join(f"    {_toml_value(x)},\n" for x in value) + "]"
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


# -- errors ------------------------------------------------------------------------------------

def _join(loc: Sequence[int | str]) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def _model_at(loc: Sequence[int | str]) -> type[BaseModel] | None:
    """The model class that validates the table at ``loc`` (``()`` is the whole file)."""
    cls: type[BaseModel] | None = Scenario
    for part in loc:
        if isinstance(part, int):
            continue
        if cls is None or part not in cls.model_fields:
            return None
        cls = _model_in(cls.model_fields[part].annotation)
    return cls


def _where(loc: Sequence[int | str]) -> str:
    if not loc:
        return "at the top level"
    return f"in {_join(loc)}" if any(isinstance(p, int) for p in loc) else f"in [{_join(loc)}]"


def _describe(x: object) -> str:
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


def _with_source(exc: SpecError, source: str) -> SpecError:
    return type(exc)(_raw_message(exc), field=exc.field, source=source)


def _from_pydantic(err: dict[str, Any], source: str) -> SpecError:
    """Turn the first pydantic error into a :class:`SpecError` with a dotted field."""
    kind, loc, given = err["type"], tuple(err["loc"]), err.get("input")
    ctx = err.get("ctx") or {}
    cause = ctx.get("error")
    if isinstance(cause, SpecError):
        return _with_source(cause, source)
    if isinstance(cause, _InsideError):
        return SpecError(cause.message, field=_join(loc + cause.sub), source=source)
    field = _join(loc)
    if kind == "missing":
        parent, key = loc[:-1], loc[-1]
        cls = _model_at(parent)
        info = cls.model_fields.get(str(key)) if cls is not None else None
        if info is not None and _model_in(info.annotation) is not None:
            return SpecError(f"required section [{field}] is missing; add it "
                             "(see docs/scenario-format.md)", field=field, source=source)
        hint = ""
        if info is not None and info.examples:
            hint = f", e.g. {key} = {_toml_value(info.examples[0])}"
        return SpecError(f"required key '{key}' is missing {_where(parent)}; add it{hint}",
                         field=field, source=source)
    if kind == "extra_forbidden":
        parent, key = loc[:-1], loc[-1]
        cls = _model_at(parent)
        names = list(cls.model_fields) if cls is not None else []
        close = difflib.get_close_matches(str(key), names, n=1)
        guess = f"did you mean '{close[0]}'? " if close else ""
        return SpecError(f"unknown key '{key}' {_where(parent)}; {guess}allowed keys are "
                         f"{', '.join(names)}", field=field, source=source)
    messages = {
        "model_type": f"expected a table ([{field}] section), got {_describe(given)}",
        "model_attributes_type": f"expected a table ([{field}] section), got {_describe(given)}",
        "float_type": f"expected a number, got {_describe(given)}",
        "int_type": f"expected an integer, got {_describe(given)}",
        "string_type": f"expected a string in double quotes, got {_describe(given)}",
        "list_type": f"expected a list [...], got {_describe(given)}",
        "finite_number": f"must be a finite number, got {_describe(given)}; NaN and inf are "
                         "not allowed",
        "greater_than": f"must be > {ctx.get('gt', 0):g}, got {_describe(given)}",
        "greater_than_equal": f"must be >= {ctx.get('ge', 0):g}, got {_describe(given)}",
    }
    if kind in messages:
        return SpecError(messages[kind], field=field, source=source)
    message = str(cause) if cause is not None else err["msg"]
    return SpecError(message, field=field or None, source=source)


def scenario_from_dict(data: object, source: str = "<dict>") -> Scenario:
    """Validate ``data`` (the dict :func:`tomllib.loads` would give) into a :class:`Scenario`.

    For building scenarios in code (sweeps, tests); errors are :class:`SpecError`, never
    ``pydantic.ValidationError``.
    """
    return _validate(data, source)


def _validate(data: object, source: str) -> Scenario:
    if not isinstance(data, dict):
        raise SpecError(f"expected a table of sections, got {_describe(data)}", source=source)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise _from_pydantic(dict(exc.errors()[0]), source) from None
    except SpecError as exc:  # raised outside pydantic's wrapping (defensive)
        raise _with_source(exc, source) from None
    scenario._source = source
    return scenario


_TOML_POS = re.compile(r"\s*\(at line (\d+), column (\d+)\)$|\s*\(at end of document\)$")


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate scenario TOML ``text``; errors name ``source`` and the field.

    Raises
    ------
    SpecError
        For a TOML syntax error (naming the line) or the first invalid value.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        msg = str(exc)
        m = _TOML_POS.search(msg)
        if m is None:
            where, detail = "", msg
        elif m.group(1) is None:
            where, detail = " at the end of the file", msg[:m.start()]
        else:
            where, detail = f" at line {m.group(1)}, column {m.group(2)}", msg[:m.start()]
        raise SpecError(f"TOML syntax error{where}: {detail}; fix the syntax (see "
                        "docs/scenario-format.md)", source=source) from None
    return _validate(data, source)


def load_scenario(path: str | PathLike[str]) -> Scenario:
    """Read and validate the scenario file at ``path`` (errors name the path)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise SpecError(f"cannot read the scenario file ({exc})", source=source) from None
    return parse_scenario(text, source=source)
