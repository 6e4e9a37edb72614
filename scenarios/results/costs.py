"""What each command will cost, from the estimators of :mod:`etswarm.protocol.budget`.

Each ``*_costs`` function lists the :class:`~etswarm.protocol.budget.Cost` of a command's heavy
steps for one problem and the options given; the command passes them to
:func:`~etswarm.protocol.budget.refuse_unless_fits` before it starts any of them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from etswarm.protocol import budget
from etswarm.protocol.budget import Cost
from etswarm.protocol.problem import Problem
from etswarm.protocol.theory.structured import BETA_BYTES_MAX, BETA_SECONDS_MAX
from etswarm.protocol.theory.sweep import grid_points
from etswarm.protocol.theory.transient import default_scan_steps

__all__ = ["CHECK_WAY_OUT", "NO_WAY_OUT", "FF_SECONDS_MAX", "scaling_skipped", "block_sizes",
           "spectra_costs", "bound_costs",
           "analyze_costs", "sweep_costs", "simulate_costs", "run_costs", "pairs_estimate"]


#: the way out of a Theorem 1 check (simulate, run) that will not fit
CHECK_WAY_OUT = ("skip the check of Theorem 1 (--force: the report then says it was not "
                 "checked)")
#: when Theorem 1 itself is the work (analyze, plot)
NO_WAY_OUT = (f"raise the budget to wait for it ({budget.TIME_ENV}=SECONDS, "
              f"{budget.MEMORY_ENV}=SIZE)")
#: the Fisher-Fuller comparison (Corollary 3) is skipped, with its reason, above this estimate
FF_SECONDS_MAX = 10.0


def scaling_skipped(problem: Problem) -> str | None:
    """Why the Fisher-Fuller ``D`` is not searched for this problem (its O(N^4) search would
    take more than :data:`FF_SECONDS_MAX`), or ``None``; never when the scenario has its own
    ``D`` (nothing to search)."""
    if not np.all(problem.d == 1.0):
        return None
    c = budget.fisher_fuller(problem.N)
    if c.seconds <= FF_SECONDS_MAX:
        return None
    return (f"not computed: the Fisher-Fuller search for D over {problem.N} followers costs "
            f"O(N^4), about {budget.fmt_seconds(c.seconds)} (more than {FF_SECONDS_MAX:g} s); "
            "give a D of your own in observer.D to compare")


def block_sizes(problem: Problem) -> list[int]:
    """Sizes of the strongly connected blocks of the graph (the blocks
    :func:`~etswarm.protocol.spectra.robust_eigenvalues` decomposes), from the sparse topology."""
    from scipy.sparse.csgraph import connected_components

    ncomp, labels = connected_components(problem.topology.A_sparse(), directed=True,
                                         connection="strong")
    return [int(x) for x in np.bincount(labels, minlength=ncomp)]


def spectra_costs(problem: Problem, *, way_out: str | None = None) -> list[Cost]:
    """The spectra of ``H`` (or ``DH``) and ``S`` of Theorem 1."""
    nnz = int(problem.topology.indices.shape[0]) if problem.structured else None
    c = budget.spectra(problem.N, block_sizes(problem), nnz=nnz)
    if way_out is not None:
        c = Cost(c.what, c.bytes, c.seconds, way_out)
    return [c, budget.spectra(problem.n, [problem.n], what="S")]


def pairs_estimate(problem: Problem) -> int:
    """The eigen-pairs of Theorem 1: the computed ones if the spectra are known, else N n."""
    cached = problem.__dict__.get("spectra")
    return int(cached.pairs.shape[0]) if cached is not None else problem.N * problem.n


def bound_costs(problem: Problem, beta_max_steps: int | None, *, scan: bool = True,
                way_out: str | None = None, spectra_counted: bool = False) -> list[Cost]:
    """Theorem 3's bound: nothing for a periodic trigger, else the dense F, G and (``scan``:
    F may be Schur) the beta scan; ``way_out`` of the dense part (default ``--no-bound``)."""
    if problem.envelope is None:
        return []
    N, n = problem.N, problem.n
    if problem.structured:
        c = budget.structured_theory(N, n, int(problem.topology.indices.shape[0]),
                                     seconds_max=BETA_SECONDS_MAX, bytes_max=BETA_BYTES_MAX)
        out = [c if way_out is None else dataclasses.replace(c, way_out=way_out)]
        if "spectra" not in problem.__dict__ and not spectra_counted:   # gamma needs them
            out += spectra_costs(problem, way_out=out[0].way_out)[:1]
        return out
    k = beta_max_steps if beta_max_steps is not None else default_scan_steps(N * n)
    out = [budget.dense_theory(N, n) if way_out is None else
           budget.dense_theory(N, n, way_out=way_out)]
    if scan:
        c = budget.beta_scan(N, n, k)
        if way_out is not None:      # no --no-bound here: only the cap
            c = dataclasses.replace(c, way_out="cap it with --beta-steps {fit} (beta is then a "
                                                "lower bound)")
        out.append(c)
    return out


def _corollary2(problem: Problem) -> list[Cost]:
    """The listing of Corollary 2's intervals up to 4h (purely imaginary spectrum of S)."""
    w = float(np.linalg.norm(problem.S, 1))
    count = 4 * problem.h * w / (2 * math.pi) + 1
    return [budget.listing(count, f"Corollary 2's {count:.3g} intervals of h up to 4 h",
                           "a smaller h")]


def analyze_costs(problem: Problem, *, bound: bool, scaling: bool,
                  beta_max_steps: int | None = None) -> list[Cost]:
    """``etswarm analyze`` at one h: spectra (with and without D), the Fisher-Fuller D,
    Theorem 3, Corollary 2's listing."""
    # the spectra of H (Theorem 1) and again for the listing of eig(H), and the same for DH
    scaling = scaling and scaling_skipped(problem) is None
    twice = scaling or not np.all(problem.d == 1.0)
    # dense: eig(H) is computed again for its listing; structured: listed from the spectra
    per = 1 if problem.structured else 2
    out = spectra_costs(problem, way_out=NO_WAY_OUT) * (2 * per if twice else per)
    if scaling and np.all(problem.d == 1.0):
        out.append(budget.fisher_fuller(problem.N))
    if bound:
        out += bound_costs(problem, beta_max_steps, spectra_counted=True)
    return out + _corollary2(problem)


def sweep_costs(problem: Problem, h0: float, h1: float, n: int, *, scaling: bool) -> list[Cost]:
    """``etswarm analyze --sweep H0:H1:N`` (the spectra must be known: the grid depends on
    them): the grids with and without D, the user's points in the report."""
    m, _ = grid_points(problem.spectra, h0, h1, n)
    out = [dataclasses.replace(budget.sweep(m, n, pairs_estimate(problem)), field="--sweep")]
    if scaling and np.all(problem.d == 1.0) and scaling_skipped(problem) is None:
        out.append(budget.fisher_fuller(problem.N))
    return out


def simulate_costs(problem: Problem, *, bound: bool, beta_max_steps: int | None,
                   figure: bool, steps_field: str = "run.steps") -> list[Cost]:
    """``etswarm simulate``: the simulator's arrays, Theorem 3 (``bound``), the figure;
    ``steps_field`` is where the number of steps came from (``--steps`` or ``run.steps``)."""
    periodic = problem.envelope is None
    sim = budget.simulation(problem.N, problem.n, problem.steps, periodic=periodic,
                            way_out="fewer steps: --steps {fit}")
    out = [dataclasses.replace(sim, field=steps_field)]
    if bound:
        out += bound_costs(problem, beta_max_steps)
    if figure:
        fig = budget.figure(float(problem.steps + 1) * problem.N,
                            way_out="fewer steps: --steps {fit}", scale=float(problem.steps))
        out.append(dataclasses.replace(fig, field=steps_field))
    return out


def run_costs(problem: Problem, *, bound: bool, beta_max_steps: int | None,
              local_agents: int, steps_field: str = "run.steps", check: bool = True
              ) -> list[Cost]:
    """``etswarm run``: Theorem 1's check (``check``), the agent processes on this host, the
    traces, the reference simulation and Theorem 3 of the report."""
    traces = budget.traces(problem.N, problem.n, problem.steps)
    out = spectra_costs(problem, way_out=CHECK_WAY_OUT) if check else []
    out += [budget.swarm_processes(local_agents), dataclasses.replace(traces, field=steps_field)]
    out += simulate_costs(problem, bound=bound, beta_max_steps=beta_max_steps, figure=True,
                          steps_field=steps_field)
    return out
