r"""What heavy work will cost, estimated before it starts, and the refusal of what will not fit.

Every command adds up the :class:`Cost` of its steps — the dense :math:`Nn\times Nn` matrices of
Theorem 3 (:math:`F = I_N\otimes E - \mu DH\otimes\Phi`, eq. (26)) and the scan for
:math:`\beta` (``theory/transient.py``), the spectra of :math:`H` (Theorem 1), the Fisher-Fuller
search for :math:`D` (Corollary 3), the grid of a sweep, the simulator's ``steps × N`` arrays,
a swarm's processes and traces — and :func:`refuse_unless_fits` compares the sum with the
:class:`Limits`: a share of the memory this machine has free and a time budget. What does not
fit is refused with a :class:`BudgetError` that gives the estimate and a way out (fewer steps,
a smaller sweep, ``--beta-steps``, ``--no-bound`` ...); the limits are arguments, so tests use
small artificial ones.

The constants are measured on the development machine (2 vCPUs, one BLAS thread; see
``docs/cli-errors.md``) and are meant to be right within a factor of about two: an estimate
decides what is hopeless, not what is fast. A size limit is always a function of the estimated
bytes and seconds, never a fixed cap on ``N``. Pure: sizes in, estimates out; the memory the
machine has and the environment's two overrides are given (:meth:`Limits.of_machine`: the
commands read them: ``etswarm.scenarios.results.limits``).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from etswarm.protocol.errors import SpecError
from etswarm.protocol.pacing import Pacing

__all__ = ["Limits", "Cost", "BudgetError", "refuse_unless_fits", "fmt_bytes", "fmt_seconds",
           "dense_theory", "beta_scan", "spectra", "similarity_bound", "structured_theory",
           "fisher_fuller", "sweep", "simulation",
           "figure", "swarm_processes", "traces", "run_duration", "listing",
           "MEMORY_ENV", "TIME_ENV", "DEFAULT_SECONDS", "MEMORY_FRACTION", "RUN_SECONDS_MAX"]

MEMORY_ENV = "ETSWARM_MEMORY_BUDGET"
TIME_ENV = "ETSWARM_TIME_BUDGET"
#: the default time budget of one command, in seconds
DEFAULT_SECONDS = 120.0
#: the share of the machine's available memory one command may use
MEMORY_FRACTION = 0.8
#: the longest swarm run (wall clock) accepted: a day
RUN_SECONDS_MAX = 86400.0

# -- measured constants (docs/cli-errors.md) ----------------------------------------------------
_DENSE_BYTES = 240.0          # bytes per entry of the d x d F: F, G, kron, Schur T, Q, V, P ...
_STACKS = 48e6                # the scan's power tables (16 MB each, three at a time)
_DENSE_S = 3e-8               # seconds per d^3: eigvals, Schur, eig, Sylvester, SVDs of F
_SCAN_S = 6e-10               # seconds per d^3 and power of the beta scan
_EIG_BYTES = 128.0            # bytes per entry of an eigen-decomposed block (complex copies)
_EIG_S3 = 3e-8                # seconds per b^3 of a block's eig with left and right vectors
_EIG_S4 = 1e-9                # seconds per b^4: one spectral projector's 2-norm per eigenvalue
_EIG_BIG_S3 = 1.5e-9          # seconds per b^3 of a block above spectra.LARGE_BLOCK (rank-one
                              # projector norms: 1.0 s for b = 1000 measured)
_LARGE_BLOCK = 64             # = spectra.LARGE_BLOCK (budget imports nothing numeric)
_SPARSE_BYTES = 200.0         # bytes per stored entry of a sparse H and its copies
_V_S3 = 1.6e-9                # similarity bound: eig with both vectors of H_d (if not reused)
_V_BYTES = 112.0              # ... bytes per N^2: dense H_d, complex V, the SVD's work arrays
_FF_S2, _FF_S4 = 1e-3, 8e-8   # Fisher-Fuller search: seconds per N^2 and per N^4
_SWEEP_BYTES = 250.0          # bytes per (grid point x eigen-pair)
_SWEEP_S = 6e-6               # seconds per (grid point x eigen-pair)
_SWEEP_OUT = 600.0            # bytes per point of the user's grid in the report (JSON, lists)
_SIM_S = 1e-8                 # seconds per (step x follower x n), vectorised at best
_PLOT_BYTES, _PLOT_S = 100.0, 2e-6   # per point drawn
_AGENT_BYTES = 60e6           # resident memory of one agent process (Python, numpy, Zenoh)
_AGENT_START_S = 0.2          # CPU seconds to start one agent


def _parse_size(text: str) -> float:
    t = text.strip().upper().removesuffix("B")
    scale = 1.0
    for k, unit in enumerate("KMGT", start=1):
        if t.endswith(unit):
            t, scale = t[:-1], 1024.0 ** k
            break
    x = float(t) * scale
    if not (math.isfinite(x) and x > 0):
        raise ValueError(text)
    return x


@dataclass(frozen=True)
class Limits:
    """What one command may use: ``memory_bytes``, ``seconds`` (the time budget) and the
    longest swarm run ``run_seconds``; the ``*_origin`` say where the numbers come from."""

    memory_bytes: float
    seconds: float
    run_seconds: float = RUN_SECONDS_MAX
    memory_origin: str = "given"
    time_origin: str = "given"

    @classmethod
    def of_machine(cls, available: tuple[float, str], env: Mapping[str, str]) -> Limits:
        """80 % of the ``available`` memory (bytes, and what the number is, e.g.
        ``"MemAvailable"``: the caller reads the machine) and a 120 s budget, or
        ``ETSWARM_MEMORY_BUDGET`` (bytes, or with K/M/G/T) and ``ETSWARM_TIME_BUDGET`` (seconds)
        when set in ``env``."""
        if env.get(MEMORY_ENV):
            try:
                mem = _parse_size(env[MEMORY_ENV])
            except ValueError:
                raise SpecError(f"expected a size such as 4G or 500M, got {env[MEMORY_ENV]!r}",
                                field=MEMORY_ENV) from None
            mem_origin = f"set by {MEMORY_ENV}"
        else:
            avail, what = available
            mem = MEMORY_FRACTION * avail
            mem_origin = f"{MEMORY_FRACTION:.0%} of {what}; {MEMORY_ENV} overrides"
        if env.get(TIME_ENV):
            try:
                sec = float(env[TIME_ENV])
                if not (math.isfinite(sec) and sec > 0):
                    raise ValueError
            except ValueError:
                raise SpecError(f"expected seconds > 0, got {env[TIME_ENV]!r}",
                                field=TIME_ENV) from None
            time_origin = f"set by {TIME_ENV}"
        else:
            sec = DEFAULT_SECONDS
            time_origin = f"{TIME_ENV} overrides"
        return cls(mem, sec, RUN_SECONDS_MAX, mem_origin, time_origin)


@dataclass(frozen=True)
class Cost:
    """The estimated memory and time of one step of a command.

    ``way_out`` says how to make it smaller; when the cost is proportional to a count the user
    chooses (``scale``: the number of steps, of sweep points, of powers), ``{fit}`` in
    ``way_out`` is replaced by the largest count that fits; ``field`` names the option or key
    that sets that count, for the error.
    """

    what: str
    bytes: float = 0.0
    seconds: float = 0.0
    way_out: str = ""
    scale: float | None = None
    field: str | None = None


class BudgetError(SpecError):
    """Heavy work that will not fit in memory or in the time budget (see :mod:`.budget`)."""

    def __init__(self, message: str, *, cost: Cost | None = None, field: str | None = None,
                 source: str | None = None):
        super().__init__(message, field=field, source=source)
        self.cost = cost


def fmt_bytes(x: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if x >= size:
            return f"{x / size:.3g} {unit}"
    return f"{x:.0f} B"


def fmt_seconds(x: float) -> str:
    if x >= 86400 * 365:
        return f"{x / (86400 * 365):.3g} years"
    for unit, size in (("days", 86400), ("h", 3600), ("min", 60)):
        if x >= size:
            return f"{x / size:.3g} {unit}"
    return f"{x:.3g} s"


def _fit(c: Cost, used: float, limit: float) -> str:
    """``c.way_out`` with ``{fit}``: the count that brings ``used`` (which grows about in
    proportion with it) under ``limit``."""
    if c.scale is None or "{fit}" not in c.way_out:
        return c.way_out
    fit = max(1, int(c.scale * limit / max(used, 1e-300) * 0.9))
    return c.way_out.replace("{fit}", f"{fit:d}")


def refuse_unless_fits(costs: Iterable[Cost], limits: Limits, *, field: str | None = None,
                       source: str | None = None) -> list[Cost]:
    """Raise :class:`BudgetError` unless the costs together fit in ``limits``; returns the
    costs. The error names the costliest step, its estimate, the limit and the way out."""
    costs = [c for c in costs if c.bytes or c.seconds]
    mem = sum(c.bytes for c in costs)
    sec = sum(c.seconds for c in costs)
    if mem > limits.memory_bytes:
        worst = max(costs, key=lambda c: c.bytes)
        raise BudgetError(
            f"needs about {fmt_bytes(mem)} of memory, {fmt_bytes(worst.bytes)} of it for "
            f"{worst.what}, more than the {fmt_bytes(limits.memory_bytes)} allowed "
            f"({limits.memory_origin}); {_fit(worst, mem, limits.memory_bytes)}",
            cost=worst, field=worst.field or field, source=source)
    if sec > limits.seconds:
        worst = max(costs, key=lambda c: c.seconds)
        raise BudgetError(
            f"would take about {fmt_seconds(sec)}, {fmt_seconds(worst.seconds)} of it for "
            f"{worst.what}, more than the time budget of {fmt_seconds(limits.seconds)} "
            f"({limits.time_origin}); {_fit(worst, sec, limits.seconds)}",
            cost=worst, field=worst.field or field, source=source)
    return costs


# -- estimators ------------------------------------------------------------------------------

def dense_theory(N: int, n: int, *, way_out: str = "skip Theorem 3's bound (--no-bound)"
                 ) -> Cost:
    r"""Theorem 3's dense :math:`F, G` (:math:`d = Nn`) and their one-off decompositions."""
    d = float(N) * n
    return Cost(f"Theorem 3's dense {N * n}x{N * n} F(mu) and G(mu) (eq. (26)) and their "
                "eigen/Schur decompositions", _DENSE_BYTES * d * d, _DENSE_S * d ** 3, way_out)


def beta_scan(N: int, n: int, k_max: int) -> Cost:
    r"""The scan for :math:`\beta = \sup_k\|F^k\|/\gamma^k` over at most ``k_max`` powers."""
    d = float(N) * n
    return Cost(f"the scan for Theorem 3's beta over up to {k_max} powers of the {N * n}x{N * n} F",
                _STACKS, _SCAN_S * d ** 3 * k_max,
                "cap it with --beta-steps {fit} (beta is then a lower bound), or skip the bound "
                "(--no-bound)", scale=float(k_max))


def spectra(N: int, blocks: Iterable[int], *, what: str = "H", nnz: int | None = None
            ) -> Cost:
    """Eigenvalues of an N x N matrix whose strongly connected blocks have the given sizes
    (:func:`etswarm.protocol.spectra.robust_eigenvalues`); ``nnz``: the matrix is sparse with
    that many entries (the structured path), else dense."""
    b = [float(x) for x in blocks]
    big = max(b, default=0.0)
    held = 32.0 * N * N if nnz is None else _SPARSE_BYTES * (nnz + N)
    return Cost(f"the spectrum of the {N}x{N} {what} (Theorem 1; largest strongly connected "
                f"block {int(big)})", held + _EIG_BYTES * big * big,
                sum(_EIG_S3 * x ** 3 + _EIG_S4 * x ** 4 if x <= _LARGE_BLOCK else
                    _EIG_BIG_S3 * x ** 3 for x in b),
                "check Theorem 1 elsewhere and skip the check (--force)")


def similarity_bound(N: int) -> Cost:
    r"""The similarity bound :math:`\beta\le\kappa_2(V)\max_j\kappa_2(W_j)` of a large graph
    (``theory/structured.py``): the dense eigenvectors :math:`V` of :math:`H_d` and their SVD."""
    n = float(N)
    return Cost(f"the eigenvectors and SVD of the {N}x{N} H for Theorem 3's beta (similarity "
                "bound)", _V_BYTES * n * n, _V_S3 * n ** 3, "skip the bound (--no-bound)")


def structured_theory(N: int, n: int, nnz: int, *, seconds_max: float, bytes_max: float,
                      way_out: str = "skip the bound (--no-bound)") -> Cost:
    r"""Theorem 3 on the structured path: the N blocks :math:`E - \mu\lambda_j\Phi`, the
    sparse :math:`\|H_d\|_2`, and the similarity bound when it is within ``seconds_max`` and
    ``bytes_max`` (else it is skipped, and costs nothing)."""
    v = similarity_bound(N)
    fits = v.seconds <= seconds_max and v.bytes <= bytes_max
    per = 2e-5 * N * max(n, 1) ** 2 + 1e-6 * nnz * 50
    return Cost(f"Theorem 3's constants from the {N} blocks of F (structured)"
                + (" and the similarity bound" if fits else ""),
                (v.bytes if fits else 0.0) + _SPARSE_BYTES * (nnz + N) + 200.0 * N * n * n,
                (v.seconds if fits else 0.0) + per, way_out)


def fisher_fuller(N: int) -> Cost:
    """The Fisher-Fuller search for a diagonal D (Corollary 3) of N followers."""
    n = float(N)
    return Cost(f"the Fisher-Fuller search for D over {N} followers (Corollary 3)",
                _EIG_BYTES * n * n, _FF_S2 * n * n + _FF_S4 * n ** 4,
                "skip the comparison with a scaling D (--no-scaling)")


def sweep(grid_points: int, user_points: int, pairs: int, *, passes: int = 2) -> Cost:
    """A sweep of Theorem 1 over ``grid_points`` (the dense internal grid) and the user's
    ``user_points``, ``pairs`` eigen-pairs, ``passes`` times (with and without D)."""
    pts = float(passes) * (grid_points + user_points) + user_points
    return Cost(f"a sweep of {grid_points + user_points} sampling periods x {pairs} eigen-pairs",
                _SWEEP_BYTES * pts * pairs + _SWEEP_OUT * user_points, _SWEEP_S * pts * pairs,
                "a smaller sweep: --sweep H0:H1:{fit}", scale=float(user_points))


def simulation(N: int, n: int, steps: int, *, periodic: bool, record_errors: bool = True,
               way_out: str = "fewer steps: --steps {fit}") -> Cost:
    """The exact simulator over ``steps``: the error norms (steps+1) x N, the event steps (every
    follower at every step when ``periodic``), at least the vectorised work."""
    k = float(steps) + 1
    per = (8.0 if record_errors else 0.0) + (24.0 if periodic else 0.0)
    return Cost(f"the simulation of {N} followers over {steps} steps", per * k * N + 8.0 * N * n,
                _SIM_S * k * N * n, way_out, scale=float(steps))


def figure(points: float, *, way_out: str = "fewer steps: --steps {fit}",
           scale: float | None = None) -> Cost:
    """A figure of ``points`` plotted points."""
    return Cost(f"a figure of {points:.3g} points", _PLOT_BYTES * points, _PLOT_S * points,
                way_out, scale=scale)


def swarm_processes(agents: int) -> Cost:
    """One process per agent (leader and followers)."""
    return Cost(f"{agents} agent processes", _AGENT_BYTES * agents, 0.0,
                "fewer followers per host: start some with 'etswarm agent' on other hosts "
                "(--remote)")


def traces(N: int, n: int, steps: int) -> Cost:
    """The agents' traces over ``steps`` (each follower's estimates, every tick's lateness),
    held by the agents and again by the runner."""
    k = float(steps) + 1
    return Cost(f"the traces of {N + 1} agents over {steps} steps",
                2.0 * k * ((N + 1) * (8.0 * n + 8.0)), 0.0, "fewer steps: --steps {fit}",
                scale=float(steps))


def run_duration(steps: int, h: float, time_scale: float, agents: int, limits: Limits, *,
                 field: str | None = None, source: str | None = None) -> float:
    """The wall-clock length of a swarm run; refused beyond ``limits.run_seconds``."""
    wall = Pacing(h, time_scale).wall_seconds(steps) + _AGENT_START_S * agents
    if not wall <= limits.run_seconds:
        fit = max(1, int(steps * limits.run_seconds / max(wall, 1e-300) * 0.9))
        raise BudgetError(f"the run would last about {fmt_seconds(wall)} ({steps} steps of "
                          f"h = {h:g} s x time scale {time_scale:g}), longer than "
                          f"{fmt_seconds(limits.run_seconds)}; use fewer steps (--steps {fit}) "
                          "or a smaller --time-scale", field=field, source=source)
    return wall


def listing(count: float, what: str, way_out: str) -> Cost:
    """A report listing ``count`` items (intervals, points): its Python objects and text."""
    return Cost(what, 200.0 * count, 2e-6 * count, way_out)
