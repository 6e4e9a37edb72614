"""The paper's three examples (Section V), reproduced; disagreements are errata (docs/errata.md).

Every expected number says where it comes from: "paper" (printed in the paper, to its digits),
or "brute force" (etswarm.protocol.theory.brute_force: F(mu) built with expm, its spectral
radius by eigvals).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from etswarm.protocol.spectra import Spectra, robust_eigenvalues
from etswarm.protocol.theory.brute_force import brute_force_gain_interval, build_F, spectral_radius
from etswarm.protocol.theory.gains import optimal_gain
from etswarm.protocol.theory.sampling import (
    analyze_sampling,
    pair_geometry,
    sinusoidal_feasible_periods,
)
from etswarm.protocol.theory.sweep import sweep_periods
from etswarm.scenarios.library import open_problem, open_scenario
from etswarm.scenarios.results.simulation import run_simulation


@pytest.fixture(scope="module")
def ex1() -> tuple[np.ndarray, np.ndarray]:
    sc = open_scenario("paper-example-1")
    return sc.S(), sc.topology().H


@pytest.fixture(scope="module")
def ex2() -> tuple[np.ndarray, np.ndarray]:
    sc = open_scenario("paper-example-2")
    return sc.S(), sc.topology().H


def test_example1_eigenvalues_of_H(ex1) -> None:
    """Paper: {2.4196 ± 0.6063j, 0.1067}; trace(H) = 5 and det(H) = 1 force 0.1607 (erratum 1)."""
    _, H = ex1
    lam = robust_eigenvalues(H)
    assert lam.real.sum() == pytest.approx(np.trace(H), abs=1e-12)
    assert sorted(np.round(lam.real, 4)) == [0.1607, 2.4196, 2.4196]
    assert sorted(np.round(np.abs(lam.imag), 4)) == [0.0, 0.6063, 0.6063]
    theta = np.sort(np.round(np.angle(lam), 4))
    assert list(theta) == [-0.2455, 0.0, 0.2455]  # paper: theta_i in {0, ±0.2455}


def test_example1_h02_gain_interval(ex1) -> None:
    """Paper: h = 0.2 is non-pathological with interval (0, 50.2333); mu = 25 converges."""
    S, H = ex1
    rep = analyze_sampling(Spectra.of(S, H), 0.2)
    assert rep.feasible
    lo, hi = rep.mu_interval
    assert lo == 0.0 and round(hi, 4) == 50.2333
    bf = brute_force_gain_interval(S, H, 0.2, mu_max=60.0)
    assert bf[1] == pytest.approx(hi, rel=1e-10)
    assert spectral_radius(S, H, 0.2, 25.0) < 1


def test_example1_h00265_is_not_pathological(ex1) -> None:
    """Paper: h = 0.0265 is pathological. Theorem 1 and brute force: it is feasible, for
    mu in (0, 0.011614); the boundary is h* = (pi - 2 max|theta_i|)/100 = 0.02650562 (erratum 2).
    The paper's simulation diverges because mu = 25 lies outside that interval."""
    S, H = ex1
    sp = Spectra.of(S, H)
    rep = analyze_sampling(sp, 0.0265)
    assert rep.feasible
    assert rep.mu_interval[1] == pytest.approx(0.011613996, rel=1e-6)
    mu_ok = 0.5 * rep.mu_interval[1]
    assert spectral_radius(S, H, 0.0265, mu_ok) < 1          # brute force agrees
    assert spectral_radius(S, H, 0.0265, 25.0) > 1           # the paper's figure 3(a)
    theta = float(np.max(np.abs(np.angle(robust_eigenvalues(H)))))
    h_star = (math.pi - 2 * theta) / 100
    sw = sweep_periods(sp, 1e-3, 0.03, 100)
    assert sw.intervals[0][1] == pytest.approx(h_star, abs=1e-12)
    assert not analyze_sampling(sp, h_star * (1 + 1e-9)).feasible


def test_example1_corollary2_equals_theorem1_sweep(ex1) -> None:
    """Corollary 2's explicit intervals are exactly Theorem 1's feasible set."""
    S, H = ex1
    sp = Spectra.of(S, H)
    cor2 = sinusoidal_feasible_periods(sp, 0.3)
    sw = sweep_periods(sp, 1e-4, 0.3, 1000)
    assert len(cor2) == len(sw.intervals) == 5
    for (a, b), (c, d) in zip(cor2, sw.intervals, strict=True):
        assert max(a, 1e-4) == pytest.approx(c, abs=1e-12)
        assert b == pytest.approx(d, abs=1e-12)


def test_example2_pathological_and_feasible(ex2) -> None:
    """Paper: h = 0.04 pathological (empty intersection), h = 0.035 gives (16.3937, 17.5988)."""
    S, H = ex2
    sp = Spectra.of(S, H)
    bad = analyze_sampling(sp, 0.04)
    assert not bad.feasible
    assert bad.conditions == {"phase": True, "magnitude": True,
                              "nonzero_spectral_mapping": True, "gain_intersection": False}
    assert "gain intersection (IV) is empty" in bad.reasons[0]
    good = analyze_sampling(sp, 0.035)
    lo, hi = good.mu_interval
    assert (round(lo, 4), round(hi, 4)) == (16.3937, 17.5988)
    bf = brute_force_gain_interval(S, H, 0.035, mu_max=20.0, grid=20000)
    assert bf == pytest.approx((lo, hi), rel=1e-9)
    # Remark 3 (eq. (20)): real spectra, theta = 0: lo = max |l_q|/|l_i|
    lam = robust_eigenvalues(H)
    assert lo == pytest.approx(lam.real.max() / lam.real.min(), rel=1e-12)
    assert spectral_radius(S, H, 0.035, 17.0) < 1 < spectral_radius(S, H, 0.04, 17.0)


def test_example2_feasible_set_is_one_interval(ex2) -> None:
    S, H = ex2
    sw = sweep_periods(Spectra.of(S, H), 1e-3, 0.1, 200)
    assert len(sw.intervals) == 1
    h_end = sw.intervals[0][1]
    assert 0.035 < h_end < 0.04
    assert sw.boundaries[0].conditions == ["gain_intersection"]


def test_example3_gamma_and_beta() -> None:
    """Paper: gamma = 0.9994, beta = 1.0004. gamma agrees; beta = sup_k ||F^k||/gamma^k is
    1.00879 by brute-force power scanning (erratum 3)."""
    sc = open_scenario("paper-example-3")
    S, H = sc.S(), sc.topology().H
    F = build_F(S, H, 0.001, 1.5)
    gamma = float(np.max(np.abs(np.linalg.eigvals(F))))
    assert round(gamma, 4) == 0.9994
    run = run_simulation(open_problem("paper-example-3", steps=2000)[1])
    assert run.bound.gamma == pytest.approx(gamma, rel=1e-12)
    A = F / gamma
    M = np.linalg.matrix_power(A, 40000)
    brute = max(np.linalg.norm(np.linalg.matrix_power(A, k) @ M, 2) for k in range(0, 6000, 7))
    assert run.bound.beta == pytest.approx(1.00879, abs=1e-5)
    assert run.bound.beta >= brute - 1e-9
    assert abs(run.bound.beta - 1.0004) > 5e-3


@pytest.mark.parametrize("name, finite_s_star", [("paper-example-3", True),
                                                 ("paper-example-3-alpha2", False)])
def test_example3_inter_event_steps_respect_theorem3(name: str, finite_s_star: bool) -> None:
    """Theorem 3 holds on the paper's Example 3 (20 000 steps): no measured inter-event step is
    <= s(k,h); gamma e^(alpha h) < 1 for alpha = 0.25 (s* exists), >= 1 for alpha = 2."""
    run = run_simulation(open_problem(name)[1])
    assert run.check.checked == run.result.total_events > 0
    assert run.check.violations == 0
    x = run.bound.gamma * math.exp(run.bound.alpha * run.bound.h)
    assert (x < 1) == finite_s_star
    assert (run.bound.s_star is not None) == finite_s_star
    if name.endswith("alpha2"):
        # the fast trigger degrades to periodic sampling: late inter-event steps are 1
        assert all(np.diff(ev)[-50:].max() == 1 for ev in run.result.event_steps)


def test_property2_fails_for_a_single_eigen_pair() -> None:
    """Property 2 (optimum at an intersection of parabolas) is false in general: with one
    eigen-pair the optimum is the parabola's vertex, where Property 1's bound is attained."""
    S = np.array([[0.3]])
    H = np.array([[1.0]])
    geo = pair_geometry(Spectra.of(S, H), np.array([0.5]))
    og = optimal_gain(geo)
    assert og.kind[0] == "vertex"
    assert og.rho[0] == pytest.approx(0.0, abs=1e-15)  # deadbeat: e^(0.15) - mu * c = 0
    assert spectral_radius(S, H, 0.5, float(og.mu[0])) == pytest.approx(0.0, abs=1e-12)
