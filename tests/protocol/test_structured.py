"""The sparse, structured theory path of large graphs against the dense brute force on medium
ones (N = 30..200): spectra, gamma = rho(F), ||H_d||, ||G||, kappa(V), and the similarity bound
on beta checked against the powers of the dense F; and a 1000-follower library scenario through
``analyze --json`` and ``simulate --json`` in process."""

from __future__ import annotations

import json

import numpy as np
import pytest
from battery_kit import run_cli

from etswarm.protocol import problem as problem_mod
from etswarm.protocol.discretize import zoh
from etswarm.protocol.graph_gen import generate_topology
from etswarm.protocol.problem import Problem
from etswarm.protocol.spectra import Spectra, robust_eigenvalues
from etswarm.protocol.theory.bounds import theorem3_bound
from etswarm.protocol.theory.structured import (
    block_radii,
    kappa_eigenvectors,
    sparse_norm2,
    structured_constants,
)
from etswarm.protocol.triggers import Trigger

S = np.array([[0.0, 1.0], [-1.0, 0.0]])      # Example 3's leader

GRAPHS = [
    ("random-30", lambda: generate_topology("random", 30, p=0.15, leader_links=2, seed=1)),
    ("random-80", lambda: generate_topology("random", 80, p=0.06, leader_links=3, seed=2)),
    ("random-200", lambda: generate_topology("random", 200, p=0.03, leader_links=3, seed=1)),
    ("tree-60", lambda: generate_topology("tree", 60, branching=3, weights=[0.5, 1.5], seed=4)),
    ("ring-40", lambda: generate_topology("ring", 40, leader_links=[1, 20], weights=[1, 2])),
]


def _problem(t, *, mu: float = 1.5, h: float = 0.01, d: np.ndarray | None = None) -> Problem:
    return Problem.from_arrays(S, t, h=h, mu=mu, d=d, triggers=Trigger("exponential", 1.0, 0.05),
                               v0=[1.0, 0.0], eta0=0.0, steps=10)


@pytest.mark.parametrize(("name", "make"), GRAPHS, ids=[g[0] for g in GRAPHS])
def test_sparse_spectra_equal_dense(name: str, make) -> None:
    t = make()
    np.testing.assert_array_equal(robust_eigenvalues(t.H_sparse()), robust_eigenvalues(t.H))
    sp = Spectra.of(S, t.H_sparse())
    np.testing.assert_array_equal(sp.eig_H, robust_eigenvalues(t.H))


@pytest.mark.parametrize(("name", "make"), GRAPHS[:2] + GRAPHS[3:],
                         ids=[g[0] for g in GRAPHS[:2] + GRAPHS[3:]])
def test_gamma_and_norms_match_the_dense_F(name: str, make) -> None:
    t = make()
    rng = np.random.default_rng(0)
    d = rng.uniform(0.5, 1.0, t.followers)
    p = _problem(t, d=d)
    F = p.F                                           # the dense I x E - mu DH x Phi
    sp = Spectra.of(S, p.Hd_sparse, keep_vectors=True)
    c = structured_constants(sp, p.Hd_sparse, p.E, p.Phi, p.mu)
    rho = float(np.max(np.abs(np.linalg.eigvals(F))))
    assert c.gamma == pytest.approx(rho, rel=1e-12)
    assert c.norm_H == pytest.approx(float(np.linalg.norm(p.Hd, 2)), rel=1e-12)
    assert c.norm_G == pytest.approx(float(np.linalg.norm(p.G, 2)), rel=1e-12)
    assert sparse_norm2(p.Hd_sparse) == pytest.approx(float(np.linalg.norm(p.Hd, 2)), rel=1e-12)
    # the blocks' spectra are exactly spec(F) (Lemma of eq. (12))
    lam = robust_eigenvalues(p.Hd)
    radii, _ = block_radii(p.E, p.Phi, p.mu, lam)
    assert radii.max() == pytest.approx(rho, rel=1e-12)


@pytest.mark.parametrize(("name", "make"), GRAPHS[:2] + GRAPHS[4:],
                         ids=[g[0] for g in GRAPHS[:2] + GRAPHS[4:]])
def test_similarity_bound_holds_for_every_power(name: str, make) -> None:
    """beta from kappa(V) max kappa(W_j): ||F^k|| <= beta gamma^k for k = 0..400 (brute force),
    and kappa(V) by Lanczos equals the SVD's."""
    t = make()
    p = _problem(t, mu=3.0, h=0.05)
    sp = Spectra.of(S, p.Hd_sparse, keep_vectors=True)
    c = structured_constants(sp, p.Hd_sparse, p.E, p.Phi, p.mu)
    assert 0 < c.gamma < 1 and np.isfinite(c.beta.value) and "similarity bound" in c.beta.method
    _, V = np.linalg.eig(p.Hd)
    V = V / np.linalg.norm(V, axis=0)
    W = np.linalg.inv(V)
    d = np.sqrt(np.linalg.norm(W, axis=1))          # the balanced scaling (unit columns)
    kappas = [np.linalg.cond(V), np.linalg.cond(V * d[None, :])]
    kappa, _ = kappa_eigenvectors(sp, p.Hd_sparse)
    assert kappa == pytest.approx(min(kappas), rel=1e-8)
    P = np.eye(p.F.shape[0])
    for k in range(401):
        assert np.linalg.norm(P, 2) <= c.beta.value * c.gamma ** k * (1 + 1e-9), k
        P = P @ p.F


def test_theorem3_takes_the_structured_path_from_the_threshold(monkeypatch) -> None:
    t = generate_topology("random", 40, p=0.12, leader_links=2, seed=3)
    dense = theorem3_bound(_problem(t, h=0.05, mu=2.0), beta_max_steps=256)
    monkeypatch.setattr(problem_mod, "STRUCTURED_MIN_N", 10)
    p = _problem(t, h=0.05, mu=2.0)
    assert p.structured
    big = theorem3_bound(p)
    assert big.gamma == pytest.approx(dense.gamma, rel=1e-12)
    assert big.norm_G == pytest.approx(dense.norm_G, rel=1e-12)
    assert big.chi1 == pytest.approx(dense.chi1, rel=1e-12)
    assert big.beta >= dense.beta * (1 - 1e-12)       # an upper bound of the scanned sup
    assert big.s(np.array([10.0]))[0] <= dense.s(np.array([10.0]))[0] * (1 + 1e-12)


def test_a_repeated_eigenvalue_leaves_beta_uncertified() -> None:
    """A tree with equal weights: H = I - (strictly lower) is one Jordan chain, V is singular."""
    t = generate_topology("tree", 120, branching=2)
    p = _problem(t, h=0.05, mu=1.0)
    c = structured_constants(p.spectra, p.Hd_sparse, p.E, p.Phi, p.mu)
    assert c.beta.value == np.inf and "not numerically diagonalisable" in c.beta.method
    assert c.gamma == pytest.approx(float(np.max(np.abs(np.linalg.eigvals(
        p.E - p.mu * p.Phi)))), rel=1e-12)


def test_random_1000_analyze_and_simulate_in_process() -> None:
    code, out, err = run_cli(["analyze", "random-1000", "--json"])
    assert code == 0, err
    a = json.loads(out)
    assert a["feasible"] and a["mu_in_interval"] and len(a["eig_H"]) == 1000
    ie = a["inter_event"]
    assert ie["theory_path"] == "structured" and ie["applicable"]
    assert ie["beta_is_upper_bound"] and ie["beta_certified"] and ie["s_star"] > 0
    assert a["compare_D"]["D"] is None and "O(N^4)" in a["compare_D"]["D_source"]
    code, out, err = run_cli(["simulate", "random-1000", "--json"])
    assert code == 0, err
    s = json.loads(out)
    assert s["followers"] == 1000 and s["steps"] == 400 and not s["forced"]
    assert s["gamma"] == ie["gamma"] and s["beta"] == ie["beta"]
    assert s["bound"]["theory_path"] == "structured" and s["bound_violations"] == 0
    assert 0 < s["total_events"] < s["periodic_broadcasts"]
    E, Phi = zoh(S, 0.05)
    assert s["bound"]["norm_G"] == pytest.approx(1.7 * s["bound"]["norm_H"]
                                                 * np.linalg.norm(Phi, 2), rel=1e-12)


def test_budgets_of_the_structured_path() -> None:
    """1000 followers (one block of 1000) and a 10^4-follower tree fit the default budget; a
    10^4-follower random digraph (one block of 10^4) is refused for its spectrum, at once."""
    from etswarm.protocol import budget
    from etswarm.scenarios.library import open_problem
    from etswarm.scenarios.results.costs import analyze_costs, simulate_costs, spectra_costs

    limits = budget.Limits(memory_bytes=16e9, seconds=budget.DEFAULT_SECONDS)
    _, p = open_problem("random-1000")
    costs = analyze_costs(p, bound=True, scaling=True)
    assert not any("dense" in c.what or "Fisher-Fuller" in c.what for c in costs)
    fits = budget.refuse_unless_fits(costs, limits)
    assert 0.5 < sum(c.seconds for c in fits) < 20
    tree = generate_topology("tree", 10_000, branching=3, weights=[0.5, 1.5], seed=1)
    pt = _problem(tree).with_steps(1000)
    budget.refuse_unless_fits(spectra_costs(pt) + simulate_costs(
        pt, bound=True, beta_max_steps=None, figure=False), limits)
    rnd = generate_topology("random", 10_000, p=0.0012, leader_links=20, seed=1)
    with pytest.raises(budget.BudgetError, match="spectrum of the 10000x10000 H"):
        budget.refuse_unless_fits(spectra_costs(_problem(rnd)), limits)
