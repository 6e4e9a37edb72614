r"""Scenario files: the TOML model, its validation, and the loader.

A scenario fixes everything one run of the distributed observer needs: the leader
:math:`\dot v = S v` (eq. (1)), the digraph and its leader-following matrix :math:`H`
(Section II-A, Assumption 1), the sampling period :math:`h` and gain :math:`\mu` of the
time-triggered observer (eq. (2))

.. math:: \dot\eta_i = S\eta_i + \mu\, d_i \sum_{j\in\mathcal N_i} (\hat\eta_j - \hat\eta_i),

with the optional gains :math:`d_i` of the modified observer (eq. (25), Corollary 3;
:math:`d_i = 1` otherwise), the triggering functions :math:`f_i` of (4), the initial
states and the horizon. The reference of every key is ``docs/scenario-format.md``.

The models keep plain lists and floats (pydantic at the edge); numpy arrays come from methods
such as :meth:`Scenario.S` and :meth:`Scenario.topology`. Every problem, from a TOML syntax error
to a graph without a spanning tree, is raised as :class:`~etswarm.protocol.errors.SpecError`
whose text reads ``source: field: message`` with ``field`` a dotted path (``graph.edges[3]``,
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

import re
import tomllib
from os import PathLike
from pathlib import Path

import numpy as np
from pydantic import (
    BaseModel,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from etswarm.protocol.errors import SpecError
from etswarm.protocol.faults import FaultPlan
from etswarm.protocol.graph import Topology
from etswarm.protocol.spec.errors import describe, first_error, from_pydantic, with_source
from etswarm.protocol.spec.faults import FaultsSpec
from etswarm.protocol.spec.sections import (
    CONFIG,
    ETA_KEYWORDS,
    GraphSpec,
    InitialSpec,
    ObserverSpec,
    RunSpec,
    SystemSpec,
    TriggerOverride,
    TriggerSpec,
    count,
)
from etswarm.protocol.spec.toml_writer import emit_toml
from etswarm.protocol.triggers import ExponentialEnvelope, Trigger, exponential_envelope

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
    "MAX_H_NORM",
    "MAX_FILE_BYTES",
]

_NAME_RE = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
#: the largest h * ||S||_1 accepted: beyond it e^(Sh) (relative error ~ h ||S|| eps) and the
#: phases h Im(lambda_q) of Theorem 1 have lost their accuracy in float64
MAX_H_NORM = 1e6
#: the largest scenario file read (a file of 10^4 followers' edges is about 200 kB)
MAX_FILE_BYTES = 64 << 20


class Scenario(BaseModel):
    """A validated scenario: everything one run needs, with numpy views through methods.

    Build one with :func:`parse_scenario` or :func:`load_scenario`. Equality compares the
    content, not where it was loaded from.
    """

    model_config = CONFIG

    name: str = Field(examples=["paper-example-3"])
    description: str = ""
    system: SystemSpec
    graph: GraphSpec
    observer: ObserverSpec
    trigger: TriggerSpec
    initial: InitialSpec
    run: RunSpec
    faults: FaultsSpec | None = None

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
            raise SpecError(f"has {count(len(D), 'entry')} but there are "
                            f"{count(N, 'follower')}; give one gain d_i per follower",
                            field="observer.D")
        seen: dict[int, int] = {}
        for k, override in enumerate(self.trigger.agents):
            where = f"trigger.agents[{k}].id"
            if not 1 <= override.id <= N:
                raise SpecError(f"follower {override.id} does not exist; followers are "
                                f"1..{N}: give an id in 1..{N}", field=where)
            if override.id in seen:
                raise SpecError(f"duplicate override for follower {override.id} (already in "
                                f"trigger.agents[{seen[override.id]}]); merge them", field=where)
            seen[override.id] = k
        if len(self.initial.v) != n:
            raise SpecError(f"has length {len(self.initial.v)} but system.S is {n}×{n}; give "
                            f"{count(n, 'entry')}", field="initial.v")
        eta = self.initial.eta
        if isinstance(eta, list):
            if len(eta) != N:
                raise SpecError(f"has {count(len(eta), 'vector')} but there are "
                                f"{count(N, 'follower')}; give one vector per follower, or "
                                "\"zeros\" or \"random\"", field="initial.eta")
            for i, row in enumerate(eta):
                if len(row) != n:
                    raise SpecError(f"has length {len(row)} but system.S is {n}×{n}; give "
                                    f"{count(n, 'entry')}", field=f"initial.eta[{i}]")
        with np.errstate(over="ignore"):
            h_norm = self.observer.h * float(np.abs(self.S()).sum(axis=0).max())
        if not h_norm <= MAX_H_NORM:
            raise SpecError(f"h * ||S||_1 = {h_norm:.3g} is beyond {MAX_H_NORM:g}: e^(Sh) and the "
                            "phases h Im(lambda(S)) of Theorem 1 lose all accuracy in float64; "
                            f"choose h <= {MAX_H_NORM * self.observer.h / h_norm:.3g} (or "
                            "rescale time in S)", field="observer.h")
        self.triggers()
        self.fault_plan().validate(N, self.run.steps)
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
        r"""The gains :math:`d_i` of (25), shape (N,); ones if ``D`` is absent."""
        if self.observer.D is None:
            return np.ones(self.followers)
        return np.array(self.observer.D, dtype=float)

    def triggers(self) -> list[Trigger]:
        """One :class:`~etswarm.protocol.triggers.Trigger` per follower ``1..N``, overrides in."""
        base = self.trigger
        out = [Trigger(base.kind, base.sigma, base.alpha) for _ in range(self.followers)]
        for o in base.agents:
            t = out[o.id - 1]
            out[o.id - 1] = Trigger(o.kind if o.kind is not None else t.kind,
                                    o.sigma if o.sigma is not None else t.sigma,
                                    o.alpha if o.alpha is not None else t.alpha)
        return out

    def envelope(self) -> ExponentialEnvelope | None:
        """The exponential bounds (30) of :meth:`triggers` over this run's horizon.

        Uses ``trigger.bound_alpha`` as the rate when given; ``None`` for periodic triggering.
        """
        return exponential_envelope(self.triggers(), h=self.observer.h, steps=self.run.steps,
                                    alpha=self.trigger.bound_alpha)

    def fault_plan(self) -> FaultPlan:
        """The ``[faults]`` section as a :class:`~etswarm.protocol.faults.FaultPlan` (empty if
        there is none)."""
        return FaultPlan() if self.faults is None else self.faults.plan()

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
                       steps: int | None = None, seed: int | None = None,
                       keepalive: int | None = None,
                       faults: dict[str, object] | None = None) -> Scenario:
        """A validated copy with ``observer.h``, ``observer.mu``, ``run.steps``, ``run.seed``,
        ``trigger.keepalive`` replaced where given, and ``faults`` (a ``[faults]`` table: its
        ``links`` and ``kills`` are appended, its ``seed`` replaces) merged in; invalid values
        raise :class:`SpecError` naming the field."""
        if h is None and mu is None and steps is None and seed is None and keepalive is None \
                and not faults:
            return self
        data = self.model_dump(by_alias=True, exclude_none=True)
        for section, key, value in (("observer", "h", h), ("observer", "mu", mu),
                                    ("run", "steps", steps), ("run", "seed", seed),
                                    ("trigger", "keepalive", keepalive)):
            if value is not None:
                data[section][key] = value
        if faults:
            mine = data.setdefault("faults", {})
            for part in ("links", "kills"):
                mine[part] = [*mine.get(part, []), *faults.get(part, [])]  # type: ignore[misc]
            if "seed" in faults:
                mine["seed"] = faults["seed"]
        return _validate(data, self.source)

    def to_toml(self) -> str:
        """This scenario as TOML text that :func:`parse_scenario` reads back to an equal one."""
        return emit_toml(self)


def scenario_from_dict(data: object, source: str = "<dict>") -> Scenario:
    """Validate ``data`` (the dict :func:`tomllib.loads` would give) into a :class:`Scenario`.

    For building scenarios in code (sweeps, tests); errors are :class:`SpecError`, never
    ``pydantic.ValidationError``.
    """
    return _validate(data, source)


def _validate(data: object, source: str) -> Scenario:
    if not isinstance(data, dict):
        raise SpecError(f"expected a table of sections, got {describe(data)}", source=source)
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        err, missing = first_error([dict(e) for e in exc.errors()])
        raise from_pydantic(err, source, Scenario, missing) from None
    except SpecError as exc:  # raised outside pydantic's wrapping (defensive)
        raise with_source(exc, source) from None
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
    p = Path(path)
    try:
        if p.is_dir():
            raise SpecError("is a directory; give a scenario TOML file", source=source)
        if p.exists() and not p.is_file():
            raise SpecError("is not a regular file; give a scenario TOML file", source=source)
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise SpecError(f"is {size / 2**20:.0f} MiB, more than a scenario file may be "
                            f"({MAX_FILE_BYTES >> 20} MiB); give the scenario's TOML file",
                            source=source)
        raw = p.read_bytes()
    except OSError as exc:
        raise SpecError(f"cannot read the scenario file ({exc.strerror or exc}); check the path "
                        "and its permissions", source=source) from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise SpecError(f"is not UTF-8 text (byte {exc.start} is 0x{raw[exc.start]:02x}); give "
                        "a scenario TOML file", source=source) from None
    return parse_scenario(text, source=source)
