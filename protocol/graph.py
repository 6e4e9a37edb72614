r"""The communication digraph and its leader-following matrix :math:`H`.

Vertex 0 is the leader, vertices :math:`1..N` the followers. An edge ``[j, i]`` (from ``j`` to
``i``) means follower ``i`` receives from ``j`` with weight :math:`a_{ij} > 0`. With
:math:`A = [a_{ij}]_{i,j=1}^N` and leader weights :math:`a_{i0}`,

.. math:: H = \mathrm{diag}(A\mathbf 1 + a_0) - A ,

so that :math:`\sum_{j\in\mathcal N_i}(\hat\eta_j - \hat\eta_i) = -[(H\otimes I_n)(\hat\eta -
\mathbf 1\otimes v)]_i` (eq. (relaH)). Assumption 1 (a spanning tree rooted at 0) holds iff every
follower is reachable from the leader, and then every eigenvalue of :math:`H` has a positive real
part (:math:`H` is a nonsingular M-matrix).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .errors import AssumptionError, SpecError
from .validate import as_matrix

__all__ = ["Topology", "topology_from_edges", "topology_from_H", "unreachable_followers"]


@dataclass(frozen=True)
class Topology:
    """Adjacency ``A`` (N×N, ``A[i-1, j-1] = a_ij``), leader weights ``a0`` (N,), and ``H``."""

    A: np.ndarray
    a0: np.ndarray

    @property
    def followers(self) -> int:
        return int(self.a0.shape[0])

    @property
    def H(self) -> np.ndarray:
        return np.diag(self.A.sum(axis=1) + self.a0) - self.A

    def in_neighbours(self, i: int) -> dict[int, float]:
        """Follower ``i``'s in-neighbours ``{j: a_ij}`` (``j = 0`` is the leader), ``i`` in 1..N."""
        row = self.A[i - 1]
        out = {int(j) + 1: float(row[j]) for j in np.flatnonzero(row)}
        if self.a0[i - 1] != 0:
            out = {0: float(self.a0[i - 1]), **out}
        return out

    def out_neighbours(self, j: int) -> list[int]:
        """Followers that listen to vertex ``j`` (``j = 0`` is the leader)."""
        col = self.a0 if j == 0 else self.A[:, j - 1]
        return [int(i) + 1 for i in np.flatnonzero(col)]

    def edges(self) -> list[tuple[int, int]]:
        """All edges ``(from, to)``, leader edges first."""
        out = [(0, i) for i in self.out_neighbours(0)]
        rows, cols = np.nonzero(self.A)
        out += sorted((int(c) + 1, int(r) + 1) for r, c in zip(rows, cols, strict=True))
        return out


def unreachable_followers(A: np.ndarray, a0: np.ndarray) -> list[int]:
    """Followers (1-based) with no directed path from the leader."""
    N = a0.shape[0]
    seen = np.zeros(N, dtype=bool)
    frontier = [int(i) for i in np.flatnonzero(a0 != 0)]
    seen[frontier] = True
    while frontier:
        j = frontier.pop()
        for i in np.flatnonzero(A[:, j] != 0):
            if not seen[i]:
                seen[i] = True
                frontier.append(int(i))
    return [int(i) + 1 for i in np.flatnonzero(~seen)]


def _check_assumption1(A: np.ndarray, a0: np.ndarray, field: str) -> None:
    missing = unreachable_followers(A, a0)
    if missing:
        raise AssumptionError(
            "no spanning tree rooted at the leader (Assumption 1): the leader cannot reach "
            f"follower(s) {', '.join(map(str, missing))}; add an edge into them from the leader "
            "or from a follower it reaches", field=field)


def topology_from_edges(followers: int, edges: Sequence[Sequence[float]],
                        *, field: str = "graph.edges") -> Topology:
    """Build the topology from ``[from, to]`` or ``[from, to, weight]`` edges; 0 is the leader."""
    if not isinstance(followers, int) or followers < 1:
        raise SpecError(f"must be an integer >= 1, got {followers!r}", field="graph.followers")
    A = np.zeros((followers, followers))
    a0 = np.zeros(followers)
    for e, edge in enumerate(edges):
        where = f"{field}[{e}]"
        if len(edge) not in (2, 3):
            raise SpecError(f"expected [from, to] or [from, to, weight], got {list(edge)!r}",
                            field=where)
        j, i = edge[0], edge[1]
        w = float(edge[2]) if len(edge) == 3 else 1.0
        for name, v in (("from", j), ("to", i)):
            if not float(v).is_integer():
                raise SpecError(f"'{name}' must be an integer vertex id, got {v!r}", field=where)
        j, i = int(j), int(i)
        if not 0 <= j <= followers:
            raise SpecError(f"edge from vertex {j}, but vertices are 0 (leader) .. {followers}; "
                            "raise graph.followers or fix the edge", field=where)
        if not 1 <= i <= followers:
            raise SpecError(f"edge into vertex {i}, but followers are 1 .. {followers} "
                            "(the leader 0 receives nothing); fix the edge", field=where)
        if i == j:
            raise SpecError(f"self-loop on follower {i}; remove it", field=where)
        if not (np.isfinite(w) and w > 0):
            raise SpecError(f"weight must be a finite number > 0, got {w!r}", field=where)
        if j == 0:
            if a0[i - 1]:
                raise SpecError(f"duplicate edge [0, {i}]", field=where)
            a0[i - 1] = w
        else:
            if A[i - 1, j - 1]:
                raise SpecError(f"duplicate edge [{j}, {i}]", field=where)
            A[i - 1, j - 1] = w
    _check_assumption1(A, a0, field)
    return Topology(A, a0)


def topology_from_H(H: object, *, field: str = "graph.H") -> Topology:
    """Recover ``A`` and ``a0`` from a leader-following matrix ``H`` given directly.

    Off-diagonal entries must be ``<= 0`` (``-a_ij``) and each row sum ``a_i0 = \\sum_j H_ij``
    must be ``>= 0``.
    """
    H = as_matrix(H, name=field, square=True)
    off = H - np.diag(np.diag(H))
    if np.any(off > 0):
        r, c = np.argwhere(off > 0)[0]
        raise SpecError(f"off-diagonal entry H[{r}][{c}] = {H[r, c]:g} is positive; a "
                        "leader-following matrix has H_ij = -a_ij <= 0 off the diagonal",
                        field=field)
    a0 = H.sum(axis=1)
    tol = 1e-12 * max(1.0, float(np.abs(H).max()))
    if np.any(a0 < -tol):
        r = int(np.argmin(a0))
        raise SpecError(f"row {r} sums to {a0[r]:g} < 0; each row sum of H is the leader weight "
                        "a_i0 >= 0", field=field)
    a0 = np.where(np.abs(a0) <= tol, 0.0, a0)
    A = -off
    _check_assumption1(A, a0, field)
    return Topology(A, a0)
