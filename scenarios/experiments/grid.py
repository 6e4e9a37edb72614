r"""The grid of an experiment: which scenario fields vary, over which values, and the seeds.

``--vary FIELD=SPEC`` names a scenario key as written in the file (``trigger.alpha``,
``observer.h``, ``graph.p``, ``initial.v[0]``, ``trigger.agents[0].sigma`` ...; see
``docs/scenario-format.md``) and its values:

* ``lo:hi:n`` — ``n`` values evenly spaced from ``lo`` to ``hi`` (``numpy.linspace``);
* ``log:lo:hi:n`` — ``n`` values evenly spaced in logarithm (``numpy.geomspace``, ``0 < lo``);
* ``a,b,c`` — a list (numbers, or words such as ``random`` for ``initial.eta``); one value sets
  the field for every point;
* ``optimal`` — for ``observer.mu`` only: the optimal gain :math:`\mu^*(h) = \arg\min_\mu
  \rho(F(\mu))` (Property 2) at each point's ``h``.

Two shorthands are not keys of the file: ``faults.drop=P`` adds a link fault that drops each
message with probability ``P`` on every link (``P = 0`` adds none), ``faults.delay=D`` one that
holds each message ``D`` steps (``docs/faults.md``).

The points are the Cartesian product of the axes, numbered with the axes that change the
discretisation or the graph (``system.*``, ``graph.*``, ``observer.*``) outermost, so that
consecutive points share :math:`E, \Phi, F(\mu)` and Theorem 3's :math:`\beta, \gamma`. Seed
``s`` of ``--seeds K`` (``s = 0..K-1``) adds ``s`` to the point's ``run.seed`` (the draw of
``initial.eta = "random"``), to ``graph.seed`` of a generated graph and to ``faults.seed`` when
there are faults: seed 0 is the point's scenario as written.
"""

from __future__ import annotations

import copy
import difflib
import itertools
import json
import math
import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import Scenario, scenario_from_dict

__all__ = ["Axis", "Grid", "parse_vary", "parse_values", "OPTIMAL", "MODEL_SECTIONS",
           "SHORTHANDS", "MAX_POINTS", "set_field", "point_data"]

#: ``observer.mu=optimal``
OPTIMAL = "optimal"
#: sections whose fields change the discretisation, F(mu) or the graph
MODEL_SECTIONS = ("system", "graph", "observer")
#: fields that are not keys of the file
SHORTHANDS = ("faults.drop", "faults.delay")
#: the most grid points x seeds one experiment may have
MAX_POINTS = 10_000_000
_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[\d+\])*)$")
_INT = re.compile(r"[+-]?\d+$")


@dataclass(frozen=True)
class Axis:
    """One varied field and its values (numbers, words, or :data:`OPTIMAL`)."""

    field: str
    values: tuple[Any, ...]
    spec: str

    @property
    def varied(self) -> bool:
        """More than one value (a single value only sets the field)."""
        return len(self.values) > 1

    @property
    def numeric(self) -> bool:
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)

    @property
    def model(self) -> bool:
        """Whether the field changes the discretisation, F(mu) or the graph."""
        return self.field.split(".")[0] in MODEL_SECTIONS

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "spec": self.spec, "values": list(self.values)}


def _number(token: str, where: str) -> float:
    try:
        x = float(token)
    except ValueError:
        raise SpecError(f"{token!r} is not a number; write lo:hi:n, log:lo:hi:n or a list "
                        "a,b,c (e.g. trigger.alpha=0.05:2:40)", field=where) from None
    if not math.isfinite(x):
        raise SpecError(f"{token!r} is not a finite number", field=where)
    return x


def _token(token: str) -> Any:
    """A list element: an integer, a float, ``true``/``false``, or a word."""
    t = token.strip().strip("'\"")
    if _INT.match(t):
        return int(t)
    if t in ("true", "false"):
        return t == "true"
    try:
        x = float(t)
    except ValueError:
        return t
    return x


def parse_values(field: str, spec: str) -> tuple[Any, ...]:
    """The values of ``SPEC`` (see the module docstring); errors name ``--vary FIELD``."""
    where = f"--vary {field}"
    text = spec.strip()
    if not text:
        raise SpecError("has no values; write lo:hi:n, log:lo:hi:n or a list a,b,c",
                        field=where)
    if text == OPTIMAL:
        if field != "observer.mu":
            raise SpecError("'optimal' is for observer.mu only (mu* at each h); give numbers "
                            "for this field, e.g. 0.1:1:10", field=where)
        return (OPTIMAL,)
    if ":" in text:
        parts = text.split(":")
        log = parts[0] == "log"
        if log:
            parts = parts[1:]
        if len(parts) != 3:
            raise SpecError(f"expected lo:hi:n or log:lo:hi:n, got {text!r} (e.g. "
                            "0.05:2:40 or log:1e-4:1e-2:20)", field=where)
        lo, hi = _number(parts[0], where), _number(parts[1], where)
        if not _INT.match(parts[2].strip()) or int(parts[2]) < 2:
            raise SpecError(f"the number of values must be an integer >= 2, got {parts[2]!r}; "
                            "for one value write it alone", field=where)
        n = int(parts[2])
        if log and not (lo > 0 and hi > 0):
            raise SpecError(f"a log range needs 0 < lo and 0 < hi, got {text!r}; give e.g. "
                            "log:1e-3:1:10", field=where)
        vals = np.geomspace(lo, hi, n) if log else np.linspace(lo, hi, n)
        return tuple(float(v) for v in vals)
    tokens = [t for t in text.split(",")]
    if any(not t.strip() for t in tokens):
        raise SpecError(f"an empty entry in the list {text!r}; write a,b,c", field=where)
    return tuple(_token(t) for t in tokens)


def _path(field: str) -> list[str | int]:
    """``trigger.agents[0].sigma`` -> ``['trigger', 'agents', 0, 'sigma']``."""
    out: list[str | int] = []
    for seg in field.split("."):
        m = _SEGMENT.match(seg)
        if m is None:
            raise SpecError("is not a scenario field; write section.key as in the file, e.g. "
                            "trigger.alpha, observer.h, initial.v[0]", field=f"--vary {field}")
        out.append(m.group(1))
        out += [int(i) for i in re.findall(r"\[(\d+)\]", m.group(2))]
    return out


def _known_keys(section: str) -> list[str]:
    info = Scenario.model_fields.get(section)
    model = getattr(info, "annotation", None) if info else None
    for cand in (model, *getattr(model, "__args__", ())):
        if hasattr(cand, "model_fields"):
            fields = cand.model_fields
            return [f.alias or k for k, f in fields.items()]
    return []


def _check_field(field: str, base: dict[str, Any]) -> None:
    """The field exists in the scenario format (and, for an index, in the base scenario)."""
    where = f"--vary {field}"
    if field in SHORTHANDS:
        return
    path = _path(field)
    sections = [k for k in Scenario.model_fields if k not in ("name", "description")]
    head = path[0]
    if head not in sections or len(path) < 2:
        everything = [f"{s}.{k}" for s in sections for k in _known_keys(s)] + list(SHORTHANDS)
        close = difflib.get_close_matches(field, everything, n=1)
        guess = f"did you mean {close[0]}? " if close else ""
        raise SpecError(f"is not a scenario field; {guess}write section.key as in the file "
                        f"(sections: {', '.join(sections)}; docs/scenario-format.md)",
                        field=where)
    keys = _known_keys(str(head))
    if keys and path[1] not in keys:
        close = difflib.get_close_matches(str(path[1]), keys, n=1)
        guess = f"did you mean {head}.{close[0]}? " if close else ""
        raise SpecError(f"[{head}] has no key {path[1]!r}; {guess}its keys are "
                        f"{', '.join(keys)}", field=where)
    node: Any = base
    for k, step in enumerate(path):
        if isinstance(step, int):
            if not isinstance(node, list) or step >= len(node):
                have = len(node) if isinstance(node, list) else 0
                raise SpecError(f"index {step} is out of range: the scenario's "
                                f"{'.'.join(map(str, path[:k]))} has {have} entries; give an "
                                f"index below {have}", field=where)
            node = node[step]
        elif isinstance(node, dict):
            node = node.get(step)
        else:
            node = None


def set_field(data: dict[str, Any], field: str, value: Any) -> None:
    """Set ``field`` (a path of :func:`_path`, or a shorthand) in the scenario dict ``data``."""
    if field in SHORTHANDS:
        if value in (0, 0.0):
            return
        key = field.split(".")[1]
        faults = data.setdefault("faults", {})
        faults["links"] = [*faults.get("links", []), {key: value}]
        return
    path = _path(field)
    node: Any = data
    for step in path[:-1]:
        node = node[step] if isinstance(step, int) else node.setdefault(step, {})
    last = path[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        old = node.get(last)
        node[last] = float(value) if isinstance(old, float) and isinstance(value, int) \
            and not isinstance(value, bool) else value


def point_data(base: dict[str, Any], values: dict[str, Any], seed: int,
               mu_optimal: float | None = None) -> dict[str, Any]:
    """The scenario dict of one point and seed (see the module docstring for the seeds)."""
    data = copy.deepcopy(base)
    for field, value in values.items():
        if value == OPTIMAL:
            value = mu_optimal if mu_optimal is not None else data["observer"]["mu"]
        set_field(data, field, value)
    if seed:
        run = data.setdefault("run", {})
        run["seed"] = int(run.get("seed", 0)) + seed
        graph = data.get("graph", {})
        if graph.get("generate") is not None:
            graph["seed"] = int(graph.get("seed", 0)) + seed
        if data.get("faults"):
            data["faults"]["seed"] = int(data["faults"].get("seed", 0)) + seed
    return data


@dataclass(frozen=True)
class Grid:
    """The axes (in the order given), the number of seeds and the base scenario's dict."""

    axes: tuple[Axis, ...]
    seeds: int = 1

    def __post_init__(self) -> None:
        fields = [a.field for a in self.axes]
        dup = sorted({f for f in fields if fields.count(f) > 1})
        if dup:
            raise SpecError("is given twice; give each field once (a list a,b,c for several "
                            "values)", field=f"--vary {dup[0]}")
        if self.seeds < 1:
            raise SpecError(f"must be >= 1, got {self.seeds}", field="--seeds")
        if self.size * self.seeds > MAX_POINTS:
            raise SpecError(f"{self.size} points x {self.seeds} seeds is more than "
                            f"{MAX_POINTS:g} rows; give fewer values", field="--vary")

    @property
    def order(self) -> tuple[Axis, ...]:
        """The axes in enumeration order: model axes (outermost) first, then the rest."""
        return tuple(sorted(self.axes, key=lambda a: not a.model))

    @property
    def varied(self) -> tuple[Axis, ...]:
        return tuple(a for a in self.axes if a.varied)

    @property
    def size(self) -> int:
        return math.prod(len(a.values) for a in self.axes)

    @property
    def rows(self) -> int:
        return self.size * self.seeds

    def values(self, point: int) -> dict[str, Any]:
        """The values of point ``point`` (0-based), field -> value, in the axes' given order."""
        if not 0 <= point < self.size:
            raise IndexError(f"point {point} is not in 0..{self.size - 1}")
        out: dict[str, Any] = {}
        rest = point
        for a in reversed(self.order):
            rest, j = divmod(rest, len(a.values))
            out[a.field] = a.values[j]
        return {a.field: out[a.field] for a in self.axes}

    def jobs(self) -> Iterator[tuple[int, int]]:
        """Every ``(point, seed)``, point-major."""
        return itertools.product(range(self.size), range(self.seeds))

    def to_dict(self) -> dict[str, Any]:
        return {"axes": [a.to_dict() for a in self.axes], "seeds": self.seeds,
                "points": self.size, "rows": self.rows,
                "order": [a.field for a in self.order]}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Grid:
        return cls(tuple(Axis(a["field"], tuple(a["values"]), a["spec"]) for a in d["axes"]),
                   int(d["seeds"]))

    def digest(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)


def parse_vary(items: Sequence[str], base: Scenario, *, seeds: int = 1) -> Grid:
    """The grid of ``--vary FIELD=SPEC`` options over ``base``; each field is checked against
    the scenario format, and each value alone against the scenario's validation and the
    construction of its problem (the error names the option, the field and the fix)."""
    data = base.model_dump(by_alias=True, exclude_none=True)
    axes = []
    for item in items:
        if "=" not in item:
            raise SpecError(f"expected FIELD=SPEC such as trigger.alpha=0.05:2:40, got {item!r}",
                            field="--vary")
        field, spec = (s.strip() for s in item.split("=", 1))
        _check_field(field, data)
        vals = parse_values(field, spec)
        for v in vals:
            if v == OPTIMAL:
                continue
            try:
                Problem.from_scenario(scenario_from_dict(point_data(data, {field: v}, 0),
                                                         base.source))
            except SpecError as exc:
                raise SpecError(f"{v!r} is not valid here: {exc.message}",
                                field=f"--vary {field}") from None
        axes.append(Axis(field, vals, spec))
    return Grid(tuple(axes), seeds)
