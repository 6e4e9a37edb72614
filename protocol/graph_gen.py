r"""Generated digraphs: ``[graph] generate = "random" | "ring" | "line" | "star" | "tree" |
"complete"`` instead of a list of edges.

Vertex 0 is the leader, ``1..N`` the followers (as in :mod:`.graph`); an edge ``j -> i`` means
follower ``i`` receives from ``j`` (:math:`a_{ij} > 0`). The kinds, over the followers:

- ``line``: :math:`1\to2\to\dots\to N`;
- ``ring``: the line and :math:`N\to1` (one directed cycle);
- ``star``: :math:`1\to i` for every :math:`i = 2..N` (follower 1 is the hub);
- ``tree``: follower :math:`i\ge2` hears its parent :math:`\lfloor(i-2)/b\rfloor + 1`
  (a complete ``b``-ary tree in heap order rooted at follower 1; ``branching = b``);
- ``complete``: every :math:`j\to i`, :math:`i\ne j`;
- ``random``: each of the :math:`N(N-1)` directed edges between followers independently with
  probability ``p``. The draw walks the edges in the order of the flat index
  :math:`f = (i-1)(N-1) + c` (receiver ``i``, ``c``-th other follower), jumping from one edge
  to the next by geometric gaps (``numpy.random.Generator.geometric(p)``), which is exactly
  independent Bernoulli(p) per edge at a cost of the edges drawn, not :math:`N^2`. Draws are
  repeated from the same stream until the leader reaches every follower (Assumption 1), at most
  :data:`MAX_ATTEMPTS` times; then the error names ``graph.p`` and the fix.

The leader's links are ``leader_links``: a list of follower ids, or a count ``k`` meaning
followers ``1..k`` (default ``[1]``). ``weights`` is one number for every edge (default 1) or
``[lo, hi]``: each edge's weight uniform in ``[lo, hi]``, drawn after the structure, the
followers' edges in CSR order (by receiver, then sender) and then the leader's in id order.
Every random number comes from ``numpy.random.default_rng(seed)`` (``graph.seed``, default 0):
the same seed gives the same graph.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from etswarm.protocol.errors import SpecError
from etswarm.protocol.graph import Topology, unreachable_followers

__all__ = ["GENERATORS", "MAX_ATTEMPTS", "MAX_EDGES", "generate_topology", "leader_ids"]

GENERATORS = ("random", "ring", "line", "star", "tree", "complete")
#: draws of a random graph before giving up on Assumption 1
MAX_ATTEMPTS = 100
#: the most edges a generated graph may have (about 24 bytes each in CSR, several copies)
MAX_EDGES = 20_000_000


def leader_ids(leader_links: int | Sequence[int] | None, followers: int) -> np.ndarray:
    """The followers (1-based, sorted) that hear the leader; errors name
    ``graph.leader_links``."""
    field = "graph.leader_links"
    if leader_links is None:
        return np.array([1], dtype=np.int64)
    if isinstance(leader_links, int):
        if not 1 <= leader_links <= followers:
            raise SpecError(f"is {leader_links} but must be a count in 1..{followers} (the "
                            "leader then links to followers 1..k) or a list of follower ids",
                            field=field)
        return np.arange(1, leader_links + 1, dtype=np.int64)
    ids = list(leader_links)
    if not ids:
        raise SpecError("is empty; give at least one follower id (e.g. [1]) or a count",
                        field=field)
    for k, i in enumerate(ids):
        if not 1 <= i <= followers:
            raise SpecError(f"follower {i} does not exist; followers are 1..{followers}: give "
                            f"ids in 1..{followers}", field=f"{field}[{k}]")
    if len(set(ids)) != len(ids):
        dup = next(i for i in ids if ids.count(i) > 1)
        raise SpecError(f"follower {dup} is listed twice; list each follower once",
                        field=field)
    return np.array(sorted(ids), dtype=np.int64)


def _structured(kind: str, N: int, b: int) -> tuple[np.ndarray, np.ndarray]:
    """(receivers, senders), 0-based, of the deterministic kinds."""
    if kind == "line":
        return np.arange(1, N), np.arange(0, N - 1)
    if kind == "ring":
        if N == 1:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.arange(N), (np.arange(N) - 1) % N
    if kind == "star":
        return np.arange(1, N), np.zeros(N - 1, np.int64)
    if kind == "tree":
        i = np.arange(1, N)
        return i, (i - 1) // b
    # complete
    i = np.repeat(np.arange(N), N - 1)
    c = np.tile(np.arange(N - 1), N)
    return i, c + (c >= i)


def _random_edges(N: int, p: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Each of the N(N-1) directed follower edges with probability ``p`` (geometric gaps)."""
    total = N * (N - 1)
    if total == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    parts: list[np.ndarray] = []
    last = -1
    chunk = int(p * total * 1.05) + 64
    while last < total:
        gaps = rng.geometric(p, size=chunk)
        pos = last + np.cumsum(gaps)
        parts.append(pos)
        last = int(pos[-1])
    flat = np.concatenate(parts)
    flat = flat[flat < total]
    i, c = flat // (N - 1), flat % (N - 1)
    return i, c + (c >= i)


def _check_size(kind: str, N: int, p: float | None) -> None:
    edges = N * (N - 1) * (p if kind == "random" and p is not None else 1.0) \
        if kind in ("random", "complete") else float(N)
    if edges > MAX_EDGES:
        field = "graph.p" if kind == "random" else "graph.followers"
        fix = "a smaller p" if kind == "random" else "fewer followers or a sparser kind"
        raise SpecError(f"a {kind} graph of {N} followers has about {edges:.3g} edges, more than "
                        f"{MAX_EDGES:.3g} a generated graph may have; choose {fix}", field=field)


def _weights(weights: float | Sequence[float] | None, count: int,
             rng: np.random.Generator) -> np.ndarray:
    if weights is None:
        return np.ones(count)
    if isinstance(weights, (int, float)):
        return np.full(count, float(weights))
    lo, hi = (float(x) for x in weights)
    return rng.uniform(lo, hi, size=count)


def generate_topology(kind: str, followers: int, *, p: float | None = None,
                      branching: int | None = None,
                      leader_links: int | Sequence[int] | None = None,
                      weights: float | Sequence[float] | None = None,
                      seed: int = 0) -> Topology:
    """The topology of a generated graph (see the module docstring); errors name the
    ``graph.*`` field and the fix. The arguments are assumed type-checked (``GraphSpec``)."""
    if kind not in GENERATORS:
        raise SpecError(f"unknown kind {kind!r}; expected one of {', '.join(GENERATORS)}",
                        field="graph.generate")
    N = int(followers)
    _check_size(kind, N, p)
    a0_ids = leader_ids(leader_links, N) - 1
    rng = np.random.default_rng(seed)
    attempts = MAX_ATTEMPTS if kind == "random" else 1
    for _ in range(attempts):
        if kind == "random":
            assert p is not None
            rows, cols = _random_edges(N, p, rng)
        else:
            rows, cols = _structured(kind, N, branching or 2)
            order = np.lexsort((cols, rows))
            rows, cols = rows[order], cols[order]
        indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=N))])
        a0 = np.zeros(N)
        a0[a0_ids] = 1.0
        t = Topology.from_csr(indptr, cols, np.ones(cols.shape[0]), a0)
        missing = unreachable_followers(t, a0)
        if not missing:
            break
    if missing and kind != "random":
        raise SpecError(f"the leader cannot reach follower(s) {missing[:10]} of the {kind} "
                        "(no spanning tree rooted at the leader, Assumption 1); add follower 1 "
                        "to the leader's links (leader_links = [1])", field="graph.leader_links")
    if missing:
        hint = math.log(max(N, 2)) / max(N - 1, 1)
        raise SpecError(f"no spanning tree rooted at the leader (Assumption 1) in "
                        f"{MAX_ATTEMPTS} random draws with p = {p:g}; raise graph.p (about "
                        f"{hint:.3g} or more lets the leader reach every follower) or add "
                        "leader_links", field="graph.p")
    w = _weights(weights, cols.shape[0] + a0_ids.shape[0], rng)
    a0 = np.zeros(N)
    a0[a0_ids] = w[cols.shape[0]:]
    return Topology.from_csr(indptr, cols, w[:cols.shape[0]], a0)
