r"""The sections of a scenario file: ``[system]``, ``[graph]``, ``[observer]``, ``[trigger]``,
``[initial]``, ``[run]`` — each a strict pydantic model (no unknown keys, no NaN, no type
coercion) whose validators check the section on its own; :class:`~etswarm.protocol.spec.scenario.
Scenario` checks what spans sections (sizes that must agree).
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, field_validator, model_validator

from etswarm.protocol.errors import SpecError
from etswarm.protocol.graph import Topology, topology_from_edges, topology_from_H
from etswarm.protocol.graph_gen import GENERATORS, generate_topology
from etswarm.protocol.spec.errors import InsideError
from etswarm.protocol.triggers import TRIGGER_KINDS
from etswarm.protocol.validate import as_matrix

__all__ = ["ETA_KEYWORDS", "CONFIG", "SystemSpec", "GraphSpec", "ObserverSpec",
           "TriggerOverride", "TriggerSpec", "InitialSpec", "RunSpec", "count", "is_number"]

#: string values accepted by ``initial.eta``
ETA_KEYWORDS = ("zeros", "random")

CONFIG = ConfigDict(extra="forbid", strict=True, allow_inf_nan=False, frozen=True)

Positive = Annotated[float, Field(gt=0)]


def is_number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def count(k: int, noun: str) -> str:
    """``"1 entry"``, ``"3 entries"``, ``"2 vectors"``."""
    if k == 1:
        return f"1 {noun}"
    return f"{k} {noun[:-1]}ies" if noun.endswith("y") else f"{k} {noun}s"


def square_matrix(rows: list[list[float]], name: str) -> list[list[float]]:
    """Check that ``rows`` is a non-empty square matrix (ragged rows named), return it."""
    if not rows:
        raise SpecError("is empty; expected a non-empty square matrix [[...], ...]", field=name)
    for r, row in enumerate(rows[1:], start=1):
        if len(row) != len(rows[0]):
            raise SpecError(f"row {r} has {count(len(row), 'entry')} but row 0 has "
                            f"{count(len(rows[0]), 'entry')}; "
                            "every row must have the same length", field=name)
    as_matrix(rows, name=name, square=True)
    return rows


class SystemSpec(BaseModel):
    r"""``[system]``: the leader :math:`\dot v = S v`, :math:`v\in\mathbb R^n` (eq. (1))."""

    model_config = CONFIG

    S: list[list[float]] = Field(description="leader matrix, n×n",
                                 examples=[[[0.0, 1.0], [-1.0, 0.0]]])

    @field_validator("S")
    @classmethod
    def _check_S(cls, S: list[list[float]]) -> list[list[float]]:
        return square_matrix(S, "system.S")


class GraphSpec(BaseModel):
    """``[graph]``: followers ``1..N`` and edges ``[from, to(, weight)]`` (0 = leader), or ``H``,
    or ``generate`` (a generated digraph, :mod:`~etswarm.protocol.graph_gen`).

    Exactly one of ``edges``, ``H`` and ``generate`` is given; with ``edges`` or ``generate``,
    ``followers`` is required, with ``H`` it is optional but must equal the size of ``H``.
    ``p`` (random), ``branching`` (tree), ``leader_links``, ``weights`` and ``seed`` go with
    ``generate`` only. Assumption 1 (a spanning tree rooted at the leader) is checked every way.
    """

    model_config = CONFIG

    followers: Annotated[int, Field(ge=1)] | None = Field(default=None, examples=[4])
    edges: list[list[int | float]] | None = Field(default=None, examples=[[[0, 1], [1, 2]]])
    H: list[list[float]] | None = Field(default=None, examples=[[[1.0, 0.0], [-1.0, 1.0]]])
    generate: str | None = Field(default=None, examples=["random"])
    p: float | None = Field(default=None, examples=[0.01])
    branching: Annotated[int, Field(ge=1)] | None = Field(default=None, examples=[2])
    leader_links: Annotated[int, Field(ge=1)] | list[int] | None = Field(default=None,
                                                                          examples=[[1, 2]])
    weights: float | list[float] | None = Field(default=None, examples=[[0.5, 1.5]])
    seed: Annotated[int, Field(ge=0)] | None = Field(default=None, examples=[0])

    _topology: Topology | None = PrivateAttr(default=None)

    @field_validator("generate")
    @classmethod
    def _check_generate(cls, kind: str | None) -> str | None:
        if kind is not None and kind not in GENERATORS:
            raise ValueError(f"unknown kind {kind!r}; expected one of {', '.join(GENERATORS)}")
        return kind

    @field_validator("p")
    @classmethod
    def _check_p(cls, p: float | None) -> float | None:
        if p is not None and not 0 < p <= 1:
            raise ValueError(f"is {p!r} but must be a probability in (0, 1]; e.g. p = 0.01")
        return p

    @field_validator("weights")
    @classmethod
    def _check_weights(cls, w: float | list[float] | None) -> float | list[float] | None:
        if w is None:
            return w
        if isinstance(w, list):
            if len(w) != 2 or not 0 < w[0] <= w[1]:
                raise ValueError(f"expected one weight > 0 or a range [lo, hi] with "
                                 f"0 < lo <= hi, got {w!r}")
        elif not w > 0:
            raise ValueError(f"must be > 0, got {w!r}; give one weight > 0 or [lo, hi]")
        return w

    @field_validator("edges", mode="before")
    @classmethod
    def _check_edges(cls, edges: object) -> object:
        if not isinstance(edges, list):
            return edges  # pydantic reports the type
        out: list[list[int | float]] = []
        for e, edge in enumerate(edges):
            if not isinstance(edge, list) or len(edge) not in (2, 3):
                raise InsideError((e,), "expected [from, to] or [from, to, weight], got "
                                         f"{edge!r}")
            for pos, what in ((0, "from"), (1, "to")):
                if not isinstance(edge[pos], int) or isinstance(edge[pos], bool):
                    raise InsideError((e,), f"'{what}' must be an integer vertex id "
                                             f"(0 = leader, 1..N = followers), got {edge[pos]!r}")
            if len(edge) == 3:
                if not is_number(edge[2]) or not math.isfinite(edge[2]):
                    raise InsideError((e,), f"weight must be a finite number > 0, got "
                                             f"{edge[2]!r}")
                out.append([edge[0], edge[1], float(edge[2])])
            else:
                out.append([edge[0], edge[1]])
        return out

    @field_validator("H")
    @classmethod
    def _check_H(cls, H: list[list[float]] | None) -> list[list[float]] | None:
        return None if H is None else square_matrix(H, "graph.H")

    def _check_generated(self) -> None:
        """The keys that go with ``generate`` (and only with it)."""
        extra = [k for k in ("p", "branching", "leader_links", "weights", "seed")
                 if getattr(self, k) is not None]
        if self.generate is None:
            if extra:
                raise SpecError("goes with 'generate' only (a generated graph); remove it or "
                                "add generate = \"random\" (or ring, line, star, tree, "
                                "complete)", field=f"graph.{extra[0]}")
            return
        if self.followers is None:
            raise SpecError("required when the graph is generated; add 'followers = N'",
                            field="graph.followers")
        if self.generate == "random" and self.p is None:
            raise SpecError("required for generate = \"random\": each directed edge's "
                            "probability; add e.g. p = 0.01", field="graph.p")
        if self.generate != "random" and self.p is not None:
            raise SpecError(f"goes with generate = \"random\" only, not {self.generate!r}; "
                            "remove it", field="graph.p")
        if self.generate != "tree" and self.branching is not None:
            raise SpecError(f"goes with generate = \"tree\" only, not {self.generate!r}; "
                            "remove it", field="graph.branching")

    @model_validator(mode="after")
    def _check_graph(self) -> GraphSpec:
        given = [k for k in ("edges", "H", "generate") if getattr(self, k) is not None]
        if given == ["edges", "H"]:
            raise SpecError("give either 'edges' (with 'followers') or 'H', not both; remove one",
                            field="graph")
        if len(given) > 1:
            raise SpecError(f"give one of 'edges', 'H' or 'generate', not {' and '.join(given)};"
                            " remove all but one", field="graph")
        if not given:
            raise SpecError("no graph given; add 'edges = [[0, 1], ...]' (with 'followers'), "
                            "'H = [[...]]' or 'generate = \"random\"' (with 'followers')",
                            field="graph")
        self._check_generated()
        if self.H is not None and self.followers is not None and self.followers != len(self.H):
            raise SpecError(f"is {self.followers} but graph.H is {len(self.H)}×{len(self.H)}; "
                            "make them agree or drop 'followers'", field="graph.followers")
        if self.edges is not None and self.followers is not None \
                and self.followers > len(self.edges):
            edges = count(len(self.edges), "edge")
            raise SpecError(f"is {self.followers} but there are only {edges}: "
                            "under Assumption 1 every follower needs an edge into it; give "
                            "the edges of every follower or fewer followers",
                            field="graph.followers")
        self.topology()  # Assumption 1 and the edge checks of protocol.graph
        return self

    @property
    def N(self) -> int:
        """Number of followers."""
        return self.followers if self.followers is not None else len(self.H or ())

    def topology(self) -> Topology:
        """The :class:`~etswarm.protocol.graph.Topology` (``A``, ``a0``, ``H``) of this graph
        (built once: a generated graph is drawn once per validated scenario)."""
        if self._topology is None:
            self._topology = self._build()
        return self._topology

    def _build(self) -> Topology:
        if self.generate is not None:
            assert self.followers is not None
            return generate_topology(self.generate, self.followers, p=self.p,
                                     branching=self.branching, leader_links=self.leader_links,
                                     weights=self.weights, seed=self.seed or 0)
        if self.edges is not None:
            if self.followers is None:
                raise SpecError("required when the graph is given by 'edges'; add "
                                "'followers = N'", field="graph.followers")
            return topology_from_edges(self.followers, self.edges, field="graph.edges")
        return topology_from_H(self.H, field="graph.H")


class ObserverSpec(BaseModel):
    r"""``[observer]``: sampling period :math:`h>0`, gain :math:`\mu>0`, optional gains :math:`d_i`.

    ``D`` are the :math:`d_i > 0` of the modified observer (25), chosen so that
    :math:`DH` has real, positive, distinct eigenvalues (Corollary 3); one per follower.
    """

    model_config = CONFIG

    h: Positive = Field(description="sampling period", examples=[0.001])
    mu: Positive = Field(description="observer gain", examples=[1.5])
    D: list[Positive] | None = Field(default=None, examples=[[1.0, 1.0, 4.0]])


def valid_kind(kind: str | None) -> str | None:
    if kind is not None and kind not in TRIGGER_KINDS:
        raise ValueError(f"unknown trigger kind {kind!r}; expected one of "
                         f"{', '.join(TRIGGER_KINDS)}")
    return kind


class TriggerOverride(BaseModel):
    """``[[trigger.agents]]``: replaces ``kind``/``sigma``/``alpha`` for follower ``id``."""

    model_config = CONFIG

    id: int = Field(description="follower 1..N", examples=[2])
    kind: str | None = Field(default=None, examples=["exponential"])
    sigma: Positive | None = Field(default=None, examples=[0.5])
    alpha: Annotated[float, Field(ge=0)] | None = Field(default=None, examples=[0.25])

    @field_validator("kind")
    @classmethod
    def _check_kind(cls, kind: str | None) -> str | None:
        return valid_kind(kind)

    @model_validator(mode="after")
    def _check_nonempty(self) -> TriggerOverride:
        if self.kind is None and self.sigma is None and self.alpha is None:
            raise ValueError(f"the override for follower {self.id} changes nothing; give at "
                             "least one of kind, sigma, alpha")
        return self


class TriggerSpec(BaseModel):
    r"""``[trigger]``: the triggering function :math:`f_i(t_k)` of (4) for every follower.

    ``exponential`` :math:`\sigma e^{-\alpha t}`, ``reciprocal`` :math:`\sigma/(\alpha t+1)`,
    ``log`` :math:`\sigma\ln(1+e^{-\alpha t})`, ``periodic`` (fire at every step, the purely
    time-triggered observer). ``bound_alpha`` is the rate of the exponential envelope
    (30) used by Theorems 3–4 (see :func:`etswarm.protocol.triggers.exponential_envelope`).
    ``keepalive = M``: broadcast at least every ``M`` steps, event or not (``docs/faults.md``;
    not in the paper).
    """

    model_config = CONFIG

    kind: str = Field(examples=["exponential"])
    sigma: Positive = 1.0
    alpha: Annotated[float, Field(ge=0)] = 0.0
    bound_alpha: Annotated[float, Field(ge=0)] | None = Field(default=None, examples=[0.1])
    keepalive: Annotated[int, Field(ge=1)] | None = Field(default=None, examples=[200])
    agents: list[TriggerOverride] = Field(default_factory=list)

    @field_validator("kind")
    @classmethod
    def _check_kind(cls, kind: str) -> str:
        valid_kind(kind)
        return kind


class InitialSpec(BaseModel):
    """``[initial]``: leader state ``v`` (length n) and follower estimates ``eta``.

    ``eta`` is ``"zeros"`` (default), ``"random"`` (standard normal, seeded by ``run.seed``), or
    one vector of length n per follower.
    """

    model_config = CONFIG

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
                raise InsideError((i,), f"expected a vector [x1, ..., xn], got {row!r}")
            for q, x in enumerate(row):
                if not is_number(x):
                    raise InsideError((i, q), f"expected a number, got {x!r}")
                if not math.isfinite(x):
                    raise InsideError((i, q), f"must be a finite number, got {x!r}; NaN and "
                                               "inf are not allowed")
            out.append([float(x) for x in row])
        return out


class RunSpec(BaseModel):
    """``[run]``: number of sampling steps and the seed of every random draw."""

    model_config = CONFIG

    steps: Annotated[int, Field(ge=1)] = Field(examples=[20000])
    seed: Annotated[int, Field(ge=0)] = 0
