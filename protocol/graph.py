r"""The communication digraph and its leader-following matrix :math:`H`.

Vertex 0 is the leader, vertices :math:`1..N` the followers (Section II-A). An edge ``[j, i]``
(from ``j`` to ``i``) means follower ``i`` receives from ``j`` with weight :math:`a_{ij} > 0`.
With :math:`A = [a_{ij}]_{i,j=1}^N` and leader weights :math:`a_{i0}`,

.. math:: H = \mathrm{diag}(A\mathbf 1 + a_0) - A ,

so that :math:`\sum_{j\in\mathcal N_i}(\hat\eta_j - \hat\eta_i) = -[(H\otimes I_n)(\hat\eta -
\mathbf 1\otimes v)]_i` (eq. (8)). Assumption 1 (a spanning tree rooted at 0) holds iff every
follower is reachable from the leader, and then every eigenvalue of :math:`H` has a positive real
part (:math:`H` is a nonsingular M-matrix).

:class:`Topology` keeps :math:`A` in compressed sparse rows (plain numpy arrays: row ``i-1``
lists follower ``i``'s in-neighbours), so a graph of :math:`10^4` followers costs its edges, not
:math:`N^2`, and an agent that loads one needs no scipy. Dense and ``scipy.sparse`` views are
made on demand.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import cached_property
from typing import Any

import numpy as np

from etswarm.protocol.errors import AssumptionError, SpecError
from etswarm.protocol.validate import as_matrix

__all__ = ["Topology", "topology_from_edges", "topology_from_H", "unreachable_followers"]


class Topology:
    """The digraph: ``A`` (N×N, ``A[i-1, j-1] = a_ij``) as CSR arrays, leader weights ``a0`` (N,).

    ``Topology(A, a0)`` takes ``A`` dense or ``scipy.sparse``; :meth:`from_csr` takes the arrays.
    """

    def __init__(self, A: Any, a0: Any):
        a0 = np.array(a0, dtype=float).reshape(-1)
        N = a0.shape[0]
        if hasattr(A, "tocsr"):                       # scipy.sparse, without importing it
            C = A.tocsr(copy=True)
            C.sum_duplicates()
            C.sort_indices()
            if C.shape != (N, N):
                raise SpecError(f"has shape {C.shape} but should be ({N}, {N})",
                                field="topology.A")
            indptr, indices, data = C.indptr, C.indices, C.data
        else:
            D = as_matrix(A, name="topology.A", rows=N, cols=N) if N else np.zeros((0, 0))
            rows, cols = np.nonzero(D)
            indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=N))])
            indices, data = cols, D[rows, cols]
        keep = np.asarray(data) != 0
        self._init(np.asarray(indptr), np.asarray(indices), np.asarray(data, dtype=float), a0,
                   keep)

    def _init(self, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, a0: np.ndarray,
              keep: np.ndarray | None = None) -> None:
        if keep is not None and not keep.all():      # drop explicit zeros, keep CSR order
            row = np.repeat(np.arange(a0.shape[0]), np.diff(indptr))[keep]
            indptr = np.concatenate([[0], np.cumsum(np.bincount(row, minlength=a0.shape[0]))])
            indices, data = indices[keep], data[keep]
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self.weights = np.ascontiguousarray(data, dtype=float)
        self.a0 = np.ascontiguousarray(a0, dtype=float)
        for arr in (self.indptr, self.indices, self.weights, self.a0):
            arr.setflags(write=False)

    @classmethod
    def from_csr(cls, indptr: np.ndarray, indices: np.ndarray, weights: np.ndarray,
                 a0: np.ndarray) -> Topology:
        """From CSR arrays (column indices sorted within each row)."""
        t = cls.__new__(cls)
        t._init(np.asarray(indptr), np.asarray(indices), np.asarray(weights, dtype=float),
                np.asarray(a0, dtype=float))
        return t

    @property
    def followers(self) -> int:
        return int(self.a0.shape[0])

    def __repr__(self) -> str:
        return (f"Topology(N={self.followers}, edges={int(self.indices.shape[0])}, "
                f"leader_links={int(np.count_nonzero(self.a0))})")

    @property
    def edge_count(self) -> int:
        """Edges between followers plus edges from the leader."""
        return int(self.indices.shape[0] + np.count_nonzero(self.a0))

    @cached_property
    def A(self) -> np.ndarray:
        """Dense adjacency (N×N); for small graphs, tests and the dense theory."""
        N = self.followers
        out = np.zeros((N, N))
        out[np.repeat(np.arange(N), np.diff(self.indptr)), self.indices] = self.weights
        out.setflags(write=False)
        return out

    @cached_property
    def in_degree(self) -> np.ndarray:
        r""":math:`A\mathbf 1 + a_0`, the diagonal of :math:`H`."""
        rows = np.repeat(np.arange(self.followers), np.diff(self.indptr))
        return np.bincount(rows, weights=self.weights, minlength=self.followers) + self.a0

    @property
    def H(self) -> np.ndarray:
        """The leader-following matrix, dense (N×N)."""
        return np.diag(self.in_degree) - self.A

    def H_sparse(self) -> Any:
        """:math:`H` as a ``scipy.sparse.csr_array`` (imports scipy)."""
        from scipy import sparse

        N = self.followers
        A = sparse.csr_array((self.weights, self.indices, self.indptr), shape=(N, N))
        return sparse.csr_array(sparse.diags_array(self.in_degree) - A)

    def eigenvalue_floor(self, d: np.ndarray) -> float | None:
        r"""A lower bound of :math:`\min_i|\lambda_i(DH)|`, :math:`D = \mathrm{diag}(d)`, without
        the eigenvalues: under Assumption 1 (non-negative weights) :math:`DH` is a nonsingular
        M-matrix, so :math:`(DH)^{-1}\ge0` entrywise and every eigenvalue has
        :math:`|\lambda|\ge 1/\rho((DH)^{-1})\ge 1/\|(DH)^{-1}\|_\infty = 1/\max_i x_i`,
        :math:`x = (DH)^{-1}\mathbf 1` (one solve, dense up to 100 followers, with a 1 % margin
        for its error; within 16 % of the true minimum on the library's scenarios). Otherwise
        (``x`` not positive) the eigenvalues themselves, up to 2000 followers; ``None``
        beyond."""
        N = self.followers
        if N == 0:
            return None
        dv = np.asarray(d, dtype=float)
        with np.errstate(all="ignore"):
            if N <= _DENSE_FLOOR_MAX:       # a dense LU: exact, and faster than scipy's setup
                try:
                    x = np.linalg.solve(dv[:, None] * self.H, np.ones(N))
                except np.linalg.LinAlgError:
                    x = np.full(N, np.nan)
            else:
                x = self._solve_sparse(dv)
        if np.all(np.isfinite(x)) and np.all(x > 0):
            return 1.0 / (float(x.max()) * 1.01)      # a margin for the solve's error
        if N <= 2000:
            return float(np.abs(np.linalg.eigvals(dv[:, None] * self.H)).min())
        return None

    def _solve_sparse(self, d: np.ndarray) -> np.ndarray:
        r""":math:`(DH)^{-1}\mathbf 1` by BiCGSTAB (an LU when it does not converge)."""
        from scipy import sparse
        from scipy.sparse import linalg as sla

        N = self.followers
        M = sparse.csc_array(sparse.diags_array(d) @ self.H_sparse())
        x, info = sla.bicgstab(M, np.ones(N), rtol=1e-10, atol=0.0, maxiter=10 * N + 100)
        if info != 0 or not np.all(np.isfinite(x)):
            x = sla.splu(M, permc_spec="MMD_AT_PLUS_A").solve(np.ones(N))
        return np.asarray(x)

    def A_sparse(self) -> Any:
        """:math:`A` as a ``scipy.sparse.csr_array`` (imports scipy)."""
        from scipy import sparse

        N = self.followers
        return sparse.csr_array((self.weights, self.indices, self.indptr), shape=(N, N))

    def in_neighbours(self, i: int) -> dict[int, float]:
        """Follower ``i``'s in-neighbours ``{j: a_ij}`` (``j = 0`` is the leader), ``i`` in 1..N."""
        lo, hi = self.indptr[i - 1], self.indptr[i]
        out = {int(j) + 1: float(w) for j, w in zip(self.indices[lo:hi], self.weights[lo:hi],
                                                     strict=True)}
        if self.a0[i - 1] != 0:
            out = {0: float(self.a0[i - 1]), **out}
        return out

    @cached_property
    def _listeners(self) -> list[list[int]]:
        """``_listeners[j]``: followers that receive from vertex ``j`` (0 = leader), sorted."""
        N = self.followers
        rows = np.repeat(np.arange(1, N + 1), np.diff(self.indptr))
        order = np.lexsort((rows, self.indices))
        cols, rows = self.indices[order] + 1, rows[order]
        out: list[list[int]] = [[int(i) + 1 for i in np.flatnonzero(self.a0)]]
        bounds = np.searchsorted(cols, np.arange(1, N + 2))
        out += [rows[bounds[j]:bounds[j + 1]].tolist() for j in range(N)]
        return out

    def out_neighbours(self, j: int) -> list[int]:
        """Followers that listen to vertex ``j`` (``j = 0`` is the leader)."""
        return list(self._listeners[j])

    def edges(self) -> list[tuple[int, int]]:
        """All edges ``(from, to)``, leader edges first."""
        out = [(0, i) for i in self.out_neighbours(0)]
        rows = np.repeat(np.arange(1, self.followers + 1), np.diff(self.indptr))
        out += sorted(zip((self.indices + 1).tolist(), rows.tolist(), strict=True))
        return out


#: up to this many followers :meth:`Topology.eigenvalue_floor` solves densely
_DENSE_FLOOR_MAX = 100


def _reachable(indptr: np.ndarray, indices: np.ndarray, a0: np.ndarray) -> np.ndarray:
    """Followers reachable from the leader (a boolean mask), by a search over the out-edges."""
    N = a0.shape[0]
    rows = np.repeat(np.arange(N), np.diff(indptr))
    order = np.argsort(indices, kind="stable")
    dst, bounds = rows[order], np.searchsorted(indices[order], np.arange(N + 1))
    seen = np.zeros(N, dtype=bool)
    frontier = np.flatnonzero(a0 != 0)
    seen[frontier] = True
    while frontier.size:
        nxt = np.concatenate([dst[bounds[j]:bounds[j + 1]] for j in frontier])
        nxt = np.unique(nxt[~seen[nxt]])
        seen[nxt] = True
        frontier = nxt
    return seen


def unreachable_followers(A: Any, a0: np.ndarray) -> list[int]:
    """Followers (1-based) with no directed path from the leader (``A`` dense or sparse)."""
    t = A if isinstance(A, Topology) else Topology(A, a0)
    return [int(i) + 1 for i in np.flatnonzero(~_reachable(t.indptr, t.indices, t.a0))]


#: the largest edge weight: its square, and its products with estimates of up to 1e150 (the
#: wire's magnitude limit), stay within float64
MAX_WEIGHT = 1e150


def _check_assumption1(t: Topology, field: str) -> None:
    missing = unreachable_followers(t, t.a0)
    if missing:
        shown = ", ".join(map(str, missing[:20])) + (f" and {len(missing) - 20} more"
                                                     if len(missing) > 20 else "")
        raise AssumptionError(
            "no spanning tree rooted at the leader (Assumption 1): the leader cannot reach "
            f"follower(s) {shown}; add an edge into them from the leader "
            "or from a follower it reaches", field=field)


def topology_from_edges(followers: int, edges: Sequence[Sequence[float]],
                        *, field: str = "graph.edges") -> Topology:
    """Build the topology from ``[from, to]`` or ``[from, to, weight]`` edges; 0 is the leader."""
    if not isinstance(followers, int) or isinstance(followers, bool) or followers < 1:
        raise SpecError(f"must be an integer >= 1, got {followers!r}", field="graph.followers")
    a0 = np.zeros(followers)
    inner: dict[tuple[int, int], float] = {}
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
        if w > MAX_WEIGHT:
            raise SpecError(f"weight {w:g} is too large: H's entries are squared and multiplied "
                            f"(its eigenvalues, mu*h*H*eta), which overflow float64 beyond "
                            f"{MAX_WEIGHT:g}; rescale the weights (divide every one by the same "
                            "factor)", field=where)
        if j == 0:
            if a0[i - 1]:
                raise SpecError(f"duplicate edge [0, {i}]; remove one of them", field=where)
            a0[i - 1] = w
        else:
            if (i, j) in inner:
                raise SpecError(f"duplicate edge [{j}, {i}]; remove one of them", field=where)
            inner[(i, j)] = w
    keys = sorted(inner)
    rows = np.array([i - 1 for i, _ in keys], dtype=np.int64)
    cols = np.array([j - 1 for _, j in keys], dtype=np.int64)
    weights = np.array([inner[k] for k in keys], dtype=float)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=followers))])
    t = Topology.from_csr(indptr, cols, weights, a0)
    _check_assumption1(t, field)
    return t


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
                        "leader-following matrix has H_ij = -a_ij <= 0 off the diagonal; make it "
                        "<= 0",
                        field=field)
    a0 = H.sum(axis=1)
    tol = 1e-12 * max(1.0, float(np.abs(H).max()))
    if np.any(a0 < -tol):
        r = int(np.argmin(a0))
        raise SpecError(f"row {r} sums to {a0[r]:g} < 0; each row sum of H is the leader weight "
                        "a_i0 >= 0", field=field)
    a0 = np.where(np.abs(a0) <= tol, 0.0, a0)
    t = Topology(-off, a0)
    _check_assumption1(t, field)
    return t
