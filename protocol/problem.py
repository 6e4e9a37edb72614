r"""The numbers of one run, built once: :class:`Problem`.

A scenario file says what to run; a :class:`Problem` is what every consumer computes with — the
simulators, the per-agent reference, the bounds, the analysis, the agents' plan and the report.
It holds the leader :math:`\dot v = Sv` (eq. (1)) and its exact zero-order-hold discretisation

.. math:: E = e^{Sh}, \qquad \Phi = \int_0^h e^{S\tau}\,d\tau \qquad\text{(eq. (10))},

computed once, the gain :math:`\mu`, the gains :math:`d_i` of the modified observer (eq. (25);
:math:`d_i = 1` for the plain observer (2)), the digraph (:math:`A`, :math:`a_0`, hence
:math:`H`), the triggering functions :math:`f_i` of eq. (4), :math:`v(0)`, :math:`\eta(0)` and
the horizon. What derives from them is computed on first use and kept:
:math:`H_d = DH`, the error dynamics of eq. (26)

.. math:: F(\mu) = I_N\otimes E - \mu H_d\otimes\Phi, \qquad G(\mu) = \mu H_d\otimes\Phi ,

the spectra of :math:`S` and :math:`H_d` (Theorem 1), the exponential envelope (30) of the
triggers (Theorems 3-4) and a digest that names the model.

Its serialisation is the plan file an agent loads (:meth:`Problem.to_npz_bytes`,
:meth:`Problem.load`): plain numpy, no pickle, no scipy needed to read it, so an agent process
starts light. The digest covers the model (not the horizon, which comes with the start).
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from etswarm.protocol.archive import ArchiveError, NpzArchive, open_npz
from etswarm.protocol.errors import SpecError
from etswarm.protocol.faults import FaultPlan
from etswarm.protocol.graph import Topology
from etswarm.protocol.observer import FollowerObserver, LeaderGenerator
from etswarm.protocol.triggers import (
    TRIGGER_KINDS,
    ExponentialEnvelope,
    Trigger,
    exponential_envelope,
)
from etswarm.protocol.validate import as_matrix, as_vector

if TYPE_CHECKING:
    from etswarm.protocol.spectra import Spectra

__all__ = ["Problem", "PLAN_FORMAT", "STRUCTURED_MIN_N", "smallest_h", "SQRT_TINY"]

#: from this many followers on, the theory takes the sparse, structured path (``structured``):
#: no dense N x N or Nn x Nn matrix (docs/scale.md); below it, the dense path, unchanged
STRUCTURED_MIN_N = 100

#: the ``format`` entry of a plan file
PLAN_FORMAT = "etswarm-plan-2"
_KIND_CODE = {kind: code for code, kind in enumerate(TRIGGER_KINDS)}


#: :math:`\sqrt{\text{the smallest normal float64}}` = 1.49e-154: a number below it has a square
#: that underflows
SQRT_TINY = math.sqrt(float(np.finfo(float).tiny))


def smallest_h(topology: Topology, d: np.ndarray) -> float | None:
    r"""The smallest sampling period Theorem 1 can be computed with in float64 (``None``: not
    known, a graph too large for the eigenvalues when the M-matrix bound does not apply).

    Theorem 1 rests on :math:`\alpha_{i,q} = |\lambda_i|^2(U_q^2+V_q^2)/|\lambda_q|^2`
    (eq. (15); :math:`U_q, V_q` of eq. (6)), and :math:`(U_q^2+V_q^2)/h^2\to|\lambda_q|^2` as
    :math:`h\to0` (Lemma 1), so :math:`\alpha_{i,q}\approx(|\lambda_i|h)^2`. The roots (13)
    divide by it: below :math:`|\lambda_i|h = ` :data:`SQRT_TINY` it underflows (to a subnormal,
    then to 0, which reads as the aliasing of condition III). With :math:`|\lambda_i(DH)|\ge`
    :meth:`Topology.eigenvalue_floor`, every :math:`h \ge` ``SQRT_TINY / floor`` is safe.
    """
    floor = topology.eigenvalue_floor(d)
    return SQRT_TINY / floor if floor else None


def _check_computable_h(h: float, topology: Topology, d: np.ndarray) -> None:
    """:class:`SpecError` (field ``h``) for an ``h`` below :func:`smallest_h`."""
    h_min = smallest_h(topology, d)
    if h_min is not None and h < h_min:
        raise SpecError(
            f"h = {h:.3g} is too small to compute with: Theorem 1's alpha_(i,q) ~ "
            f"(|lambda_i(H)| h)^2 (eq. (15)) underflows in float64 below |lambda_i(H)| h = "
            f"{SQRT_TINY:.3g}; choose h >= {h_min:.3g}", field="h")


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Problem:
    """The numbers of one run (see the module docstring); build with :meth:`from_scenario`,
    :meth:`from_arrays` or :meth:`load`. Arrays are read-only."""

    name: str
    S: np.ndarray                 # (n, n)
    E: np.ndarray                 # e^{Sh}
    Phi: np.ndarray               # int_0^h e^{S tau} d tau
    h: float
    mu: float
    topology: Topology            # A (CSR), a0
    d: np.ndarray                 # (N,) gains d_i of eq. (25)
    triggers: tuple[Trigger, ...]
    v0: np.ndarray                # (n,)
    eta0: np.ndarray              # (N, n)
    steps: int
    bound_alpha: float | None = None   # rate of the envelope (30), if the scenario fixes one
    keepalive: int = 0            # broadcast at least every M steps (0: off; docs/faults.md)
    faults: FaultPlan = FaultPlan()   # injected faults of a run (docs/faults.md)

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_arrays(cls, S: object, topology: Any, *, h: float, mu: float, d: object = None,
                    triggers: Trigger | Sequence[Trigger], v0: object, eta0: object,
                    steps: int, name: str = "problem",
                    bound_alpha: float | None = None, keepalive: int = 0,
                    faults: FaultPlan | None = None) -> Problem:
        """Validate the arguments and discretise once.

        ``topology`` has ``A`` (N×N, dense or ``scipy.sparse``) and ``a0`` (N,), e.g. a
        :class:`~etswarm.protocol.graph.Topology`; ``triggers`` is one
        :class:`~etswarm.protocol.triggers.Trigger` or one per follower; ``eta0`` broadcasts to
        (N, n); ``d`` defaults to ones; ``keepalive`` (steps, 0: off) and ``faults`` are the
        run's keepalive and injected faults (``docs/faults.md``). Raises :class:`SpecError`
        naming the argument.
        """
        from etswarm.protocol.discretize import (
            zoh,  # scipy: only where a problem is built, not loaded
        )

        E, Phi = zoh(S, h)
        S = as_matrix(S, name="S", square=True)
        n = E.shape[0]
        if not isinstance(topology, Topology):
            a0_in = as_vector(getattr(topology, "a0", None), name="topology.a0")
            topology = Topology(getattr(topology, "A", None), a0_in)
        N = topology.followers
        if not (isinstance(mu, (int, float, np.number)) and np.isfinite(mu) and mu > 0):
            raise SpecError(f"must be a finite number > 0, got {mu!r}", field="mu")
        dv = np.ones(N) if d is None else as_vector(d, name="d", length=N)
        if np.any(dv <= 0):
            raise SpecError(f"gains d_i must be > 0, got {dv.tolist()}", field="d")
        if isinstance(triggers, Trigger):
            trs = (triggers,) * N
        else:
            trs = tuple(triggers)
            if len(trs) != N or not all(isinstance(t, Trigger) for t in trs):
                raise SpecError(f"expected one Trigger or {N} Triggers (one per follower)",
                                field="triggers")
        v = as_vector(v0, name="v0", length=n)
        try:
            X = np.array(np.broadcast_to(np.asarray(eta0, dtype=float), (N, n)))
        except (TypeError, ValueError):
            raise SpecError(f"must broadcast to shape ({N}, {n}), got shape "
                            f"{np.shape(np.asarray(eta0, dtype=object))}", field="eta0") from None
        if not np.all(np.isfinite(X)):
            raise SpecError("contains NaN or infinite entries; every entry must be finite",
                            field="eta0")
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise SpecError(f"must be an integer >= 0, got {steps!r}", field="steps")
        if isinstance(keepalive, bool) or not isinstance(keepalive, (int, np.integer)) \
                or keepalive < 0:
            raise SpecError(f"must be an integer number of steps >= 0 (0: off), got "
                            f"{keepalive!r}", field="keepalive")
        faults = faults or FaultPlan()
        faults.validate(N, int(steps))
        _check_computable_h(float(h), topology, dv)
        return cls(name=str(name), S=_frozen(S.copy()), E=_frozen(E), Phi=_frozen(Phi),
                   h=float(h), mu=float(mu), topology=topology, d=_frozen(dv.copy()),
                   triggers=trs, v0=_frozen(v.copy()), eta0=_frozen(X), steps=int(steps),
                   bound_alpha=None if bound_alpha is None else float(bound_alpha),
                   keepalive=int(keepalive), faults=faults)

    @classmethod
    def from_scenario(cls, scenario: Any, *, h: float | None = None, mu: float | None = None,
                      steps: int | None = None) -> Problem:
        """The problem of a validated :class:`~etswarm.protocol.spec.scenario.Scenario`, with the
        overrides applied (and validated, errors naming the field) where given."""
        if h is not None or mu is not None or steps is not None:
            scenario = scenario.with_overrides(h=h, mu=mu, steps=steps)
        return cls.from_arrays(scenario.S(), scenario.topology(), h=scenario.observer.h,
                               mu=scenario.observer.mu, d=scenario.gains(),
                               triggers=scenario.triggers(), v0=scenario.v0(),
                               eta0=scenario.eta0(), steps=scenario.run.steps,
                               name=scenario.name, bound_alpha=scenario.trigger.bound_alpha,
                               keepalive=scenario.trigger.keepalive or 0,
                               faults=scenario.fault_plan())

    def with_steps(self, steps: int) -> Problem:
        """The same model over another horizon (nothing is recomputed)."""
        if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
            raise SpecError(f"must be an integer >= 0, got {steps!r}", field="steps")
        return dataclasses.replace(self, steps=int(steps))

    def __repr__(self) -> str:
        """The name, sizes and key numbers (never the arrays)."""
        kinds = sorted({t.kind for t in self.triggers})
        trig = kinds[0] if len(kinds) == 1 else "/".join(kinds)
        extra = (f", keepalive={self.keepalive}" if self.keepalive else "") + \
            (", faults" if self.faults else "")
        return (f"Problem({self.name!r}, n={self.n}, N={self.N}, h={self.h:g}, mu={self.mu:g}, "
                f"steps={self.steps}, trigger={trig!r}{extra})")

    # -- sizes and per-agent views --------------------------------------------------------------
    @property
    def N(self) -> int:
        """Number of followers."""
        return self.topology.followers

    @property
    def n(self) -> int:
        """Dimension of the leader state."""
        return int(self.S.shape[0])

    @property
    def followers(self) -> int:
        return self.N

    @cached_property
    def smallest_h(self) -> float | None:
        """The smallest sampling period Theorem 1 can be computed with for this graph and these
        gains (:func:`smallest_h`)."""
        return smallest_h(self.topology, self.d)

    @property
    def gains(self) -> np.ndarray:
        r""":math:`\mu d_i`, shape (N,)."""
        return self.mu * self.d

    def in_neighbours(self, i: int) -> dict[int, float]:
        """Follower ``i``'s in-neighbours ``{j: a_ij}`` (0 = the leader)."""
        return self.topology.in_neighbours(i)

    def out_neighbours(self, j: int) -> list[int]:
        """Followers that listen to agent ``j`` (0 = the leader)."""
        return self.topology.out_neighbours(j)

    def follower(self, i: int) -> FollowerObserver:
        """Follower ``i``'s observer state machine (the one per-agent update rule), its
        predictors holding the t0 values of its in-neighbours, which the plan fixes (so the
        burst of t0 broadcasts, every follower at once, cannot make a step-0 update wrong)."""
        if not 1 <= i <= self.N:
            raise ValueError(f"follower ids are 1..{self.N}, got {i}")
        nbrs = self.in_neighbours(i)
        initial = {j: self.v0 if j == 0 else self.eta0[j - 1] for j in nbrs}
        return FollowerObserver(i, nbrs, E=self.E, Phi=self.Phi,
                                gain=float(self.gains[i - 1]), trigger=self.triggers[i - 1],
                                h=self.h, eta0=self.eta0[i - 1], initial=initial,
                                keepalive=self.keepalive)

    def leader(self) -> LeaderGenerator:
        return LeaderGenerator(self.E, self.v0)

    # -- derived, computed once -----------------------------------------------------------------
    @cached_property
    def H(self) -> np.ndarray:
        """The leader-following matrix :math:`H`, dense (N×N)."""
        return _frozen(self.topology.H)

    @cached_property
    def H_sparse(self) -> Any:
        """:math:`H` as a ``scipy.sparse.csr_array``."""
        return self.topology.H_sparse()

    @cached_property
    def Hd(self) -> np.ndarray:
        """:math:`DH` (eq. (26); :math:`H` itself when every :math:`d_i = 1`), dense."""
        return _frozen(self.d[:, None] * self.H)

    @property
    def structured(self) -> bool:
        """Whether the theory takes the sparse, structured path (``N >= STRUCTURED_MIN_N``)."""
        return self.N >= STRUCTURED_MIN_N

    @cached_property
    def Hd_sparse(self) -> Any:
        """:math:`DH` as a ``scipy.sparse.csr_array``."""
        from scipy import sparse

        return sparse.csr_array(sparse.diags_array(self.d) @ self.H_sparse)

    @cached_property
    def F(self) -> np.ndarray:
        r""":math:`F(\mu) = I_N\otimes E - \mu H_d\otimes\Phi` (eqs. (10), (26)), dense."""
        return _frozen(np.kron(np.eye(self.N), self.E) - self.G)

    @cached_property
    def G(self) -> np.ndarray:
        r""":math:`G(\mu) = \mu H_d\otimes\Phi` (eq. (10)), dense."""
        return _frozen(self.mu * np.kron(self.Hd, self.Phi))

    @cached_property
    def spectra(self) -> Spectra:
        """Eigenvalues of :math:`S` and :math:`H_d` for Theorem 1 / Corollary 3 (from the
        sparse :math:`H_d` when ``structured``: the same numbers, at the cost of the largest
        strongly connected block)."""
        from etswarm.protocol.spectra import Spectra

        if self.structured:
            return Spectra.of(self.S, self.Hd_sparse, keep_vectors=True)
        return Spectra.of(self.S, self.Hd)

    @cached_property
    def envelope(self) -> ExponentialEnvelope | None:
        """The exponential bounds (30) of the triggers over this horizon (``None``: periodic)."""
        return exponential_envelope(self.triggers, h=self.h, steps=self.steps,
                                    alpha=self.bound_alpha)

    @property
    def eta_tilde0_norm(self) -> float:
        r""":math:`\|\tilde\eta(t_0)\| = \|\eta(0) - \mathbf 1\otimes v(0)\|`."""
        return float(np.linalg.norm(self.eta0 - self.v0[None, :]))

    @cached_property
    def digest(self) -> int:
        """64-bit digest of the model (S, h, mu, graph, gains, triggers, v0, eta0, keepalive,
        faults); not steps."""
        hsh = hashlib.sha256()
        t = self.topology
        for arr in (self.S, np.array([self.h, self.mu]), t.indptr, t.indices, t.weights, t.a0,
                    self.d, self.v0, self.eta0):
            a = np.ascontiguousarray(arr)
            hsh.update(f"{a.dtype.str}{a.shape}".encode())
            hsh.update(a.tobytes())
        for tr in self.triggers:
            hsh.update(f"{tr.kind}:{float(tr.sigma)!r}:{float(tr.alpha)!r};".encode())
        if self.keepalive or self.faults:   # (absent: the digest of a plain run is unchanged)
            hsh.update(f"keepalive:{self.keepalive};faults:{self.faults.to_json()}".encode())
        return int.from_bytes(hsh.digest()[:8], "little")

    # -- the plan file ----------------------------------------------------------------------------
    def to_npz_bytes(self) -> bytes:
        """This problem as ``.npz`` bytes (format :data:`PLAN_FORMAT`; no pickle)."""
        t = self.topology
        arrays = {
            "format": np.array(PLAN_FORMAT), "name": np.array(self.name),
            "S": self.S, "E": self.E, "Phi": self.Phi, "h": np.array(self.h),
            "mu": np.array(self.mu), "indptr": t.indptr, "indices": t.indices,
            "weights": t.weights, "a0": t.a0, "d": self.d,
            "trigger_kind": np.array([_KIND_CODE[tr.kind] for tr in self.triggers], np.int64),
            "trigger_sigma": np.array([tr.sigma for tr in self.triggers], dtype=float),
            "trigger_alpha": np.array([tr.alpha for tr in self.triggers], dtype=float),
            "v0": self.v0, "eta0": self.eta0, "steps": np.array(self.steps),
            "bound_alpha": np.array(math.nan if self.bound_alpha is None else self.bound_alpha),
            "keepalive": np.array(self.keepalive),
            "faults": np.array(self.faults.to_json() if self.faults else ""),
        }
        buf = io.BytesIO()
        np.savez(buf, **arrays)  # type: ignore[arg-type]
        return buf.getvalue()

    def save(self, path: str | Path) -> None:
        Path(path).write_bytes(self.to_npz_bytes())

    @classmethod
    def load(cls, source: str | Path | bytes) -> Problem:
        """Read a plan file (path or bytes) written by :meth:`save` / :meth:`to_npz_bytes`.

        Every member's shape is checked against the plan's own size (n from ``S``, N from
        ``a0``) before its data is read (:mod:`etswarm.protocol.archive`), so a damaged or
        hostile plan costs no more than the plan it claims to be. Raises :class:`SpecError`
        naming the file and the member, or ``OSError`` when it cannot be opened."""
        where = "<bytes>" if isinstance(source, (bytes, bytearray)) else str(source)
        size = len(source) if isinstance(source, (bytes, bytearray)) else \
            os.stat(source).st_size
        try:
            with open_npz(source, max_bytes=plan_byte_limit(size)) as z:
                fmt = str(z.read("format")) if "format" in z and \
                    z.members["format"].dtype.kind == "U" else "?"
                if fmt != PLAN_FORMAT:
                    raise SpecError(f"not an etswarm plan of format {PLAN_FORMAT} (format "
                                    f"{fmt[:40]}); write it again with this version",
                                    source=where)
                _check_plan_members(z)
                a = {k: z.read(k) for k in _PLAN_SHAPES if k in z}
        except ArchiveError as exc:
            raise SpecError(f"{exc}", source=where,
                            field=None if exc.member is None else exc.member) from None
        try:
            trig = tuple(Trigger(TRIGGER_KINDS[int(k)], float(s), float(al)) for k, s, al in
                         zip(a["trigger_kind"], a["trigger_sigma"], a["trigger_alpha"],
                             strict=True))
            ba = float(a["bound_alpha"])
            return cls(name=str(a["name"]), S=_frozen(a["S"]), E=_frozen(a["E"]),
                       Phi=_frozen(a["Phi"]), h=float(a["h"]), mu=float(a["mu"]),
                       topology=Topology.from_csr(a["indptr"], a["indices"], a["weights"],
                                                  a["a0"]),
                       d=_frozen(a["d"]), triggers=trig, v0=_frozen(a["v0"]),
                       eta0=_frozen(a["eta0"]), steps=int(a["steps"]),
                       bound_alpha=None if math.isnan(ba) else ba,
                       keepalive=int(a["keepalive"]) if "keepalive" in a else 0,
                       faults=FaultPlan.from_json(str(a["faults"])) if str(a.get("faults", ""))
                       else FaultPlan())
        except (ValueError, TypeError, IndexError, KeyError) as exc:
            raise SpecError(f"its values are not a plan's ({exc}); write it again with this "
                            "version", source=where) from None


#: member -> (dtype kinds allowed, shape in terms of n, N and nnz; None: a scalar)
_PLAN_SHAPES: dict[str, tuple[str, tuple[str, ...]]] = {
    "format": ("U", ()), "name": ("U", ()), "S": ("f", ("n", "n")), "E": ("f", ("n", "n")),
    "Phi": ("f", ("n", "n")), "h": ("f", ()), "mu": ("f", ()), "indptr": ("iu", ("N+1",)),
    "indices": ("iu", ("nnz",)), "weights": ("f", ("nnz",)), "a0": ("f", ("N",)),
    "d": ("f", ("N",)), "trigger_kind": ("iu", ("N",)), "trigger_sigma": ("f", ("N",)),
    "trigger_alpha": ("f", ("N",)), "v0": ("f", ("n",)), "eta0": ("f", ("N", "n")),
    "steps": ("iu", ()), "bound_alpha": ("f", ()), "keepalive": ("iu", ()), "faults": ("U", ()),
}
_PLAN_OPTIONAL = frozenset({"keepalive", "faults"})
#: a plan's members may declare at most this many bytes, or 8 times the file's size
_PLAN_FREE_BYTES = 64 << 20
_PLAN_MAX_BYTES = 8 << 30


def plan_byte_limit(file_size: int) -> int:
    """What the members of a plan file of ``file_size`` bytes may declare in all: a plan is
    written stored (not compressed), so its arrays are about its size; beyond 64 MiB more than
    8 times the file is a decompression bomb, not a plan."""
    return min(_PLAN_MAX_BYTES, max(_PLAN_FREE_BYTES, 8 * int(file_size)))


def _check_plan_members(z: NpzArchive) -> None:
    """Each member's dtype and shape against the plan's size: n from ``S``, N from ``a0``,
    nnz from ``indices`` (:data:`_PLAN_SHAPES`); raises :class:`ArchiveError` naming the
    member."""
    missing = [k for k in _PLAN_SHAPES if k not in z and k not in _PLAN_OPTIONAL]
    if missing:
        raise ArchiveError(f"lacks the member(s) {', '.join(missing)} of a plan",
                           missing[0])
    m = z.members
    dims = {"n": m["S"].shape[0] if m["S"].shape else -1,
            "N": m["a0"].shape[0] if m["a0"].shape else -1,
            "nnz": m["indices"].shape[0] if m["indices"].shape else -1}
    dims["N+1"] = dims["N"] + 1
    if dims["n"] < 1 or dims["N"] < 1:
        raise ArchiveError(f"S has shape {m['S'].shape} and a0 {m['a0'].shape}: a plan has "
                           "n >= 1 and N >= 1", "S" if dims["n"] < 1 else "a0")
    for k, (kinds, shape) in _PLAN_SHAPES.items():
        if k not in m:
            continue
        want = tuple(dims[s] for s in shape)
        if m[k].dtype.kind not in kinds or m[k].shape != want:
            raise ArchiveError(f"member {k!r} is {m[k].dtype} of shape {m[k].shape}; a plan of "
                               f"n = {dims['n']}, N = {dims['N']} has shape {want}", k)
