"""Theorem 1, the gain interval and the optimal gain against brute force on random systems.

Brute force = the spectral radius of F(mu) = I (x) e^{Sh} - mu H (x) int e^{S tau} built
explicitly with scipy.linalg.expm (etswarm.protocol.theory.brute_force), no closed form involved.
"""

from __future__ import annotations

import numpy as np
import pytest
from randsys import random_S, random_topology

from etswarm.protocol.spectra import Spectra, robust_eigenvalues
from etswarm.protocol.theory.brute_force import build_F, spectral_radius
from etswarm.protocol.theory.gains import optimal_gain, property1_bound, rho_at
from etswarm.protocol.theory.sampling import (
    analyze_sampling,
    continuous_time_gain_limit,
    gain_interval,
    pair_geometry,
    q_set,
)


def _brute_rho(F: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(F))))


def _systems(count: int, seed: int):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        S = random_S(rng, transform=bool(rng.random() < 0.7))
        N = int(rng.integers(1, 6))
        H = random_topology(rng, N).H
        scale = max(float(np.max(np.abs(np.linalg.eigvals(S)))), 0.3)
        hs = rng.uniform(0.01, 2.5, size=4) / scale
        yield rng, S, H, hs


@pytest.mark.parametrize("seed", range(4))
def test_spectral_radius_closed_form_equals_brute_force(seed: int) -> None:
    """rho(F(mu)) from the parabolas a(mu-m)^2+b equals max|eig(F)| of the explicit F."""
    checked = 0
    for rng, S, H, hs in _systems(60, seed):
        sp = Spectra.of(S, H)
        for h in hs:
            geo = pair_geometry(sp, np.array([h]))
            for mu in rng.uniform(0, 3.0 / (h * np.max(np.abs(sp.lam_H))), size=3):
                closed = float(rho_at(geo, mu)[0])
                brute = spectral_radius(S, H, h, mu)
                assert closed == pytest.approx(brute, rel=1e-9, abs=1e-12)
                checked += 1
    assert checked == 60 * 4 * 3


@pytest.mark.parametrize("seed", range(4))
def test_theorem1_and_gain_interval_against_brute_force(seed: int) -> None:
    """Feasible h: F Schur inside the interval, rho = 1 at its ends, > 1 just outside.
    Infeasible h: no mu on a fine scan makes F Schur (and at least one reason is given)."""
    n_feasible = n_infeasible = 0
    for _rng, S, H, hs in _systems(55, 100 + seed):
        sp = Spectra.of(S, H)
        for h in hs:
            rep = analyze_sampling(sp, float(h))
            if rep.feasible:
                n_feasible += 1
                lo, hi = rep.mu_interval
                assert _brute_rho(build_F(S, H, h, 0.5 * (lo + hi))) < 1
                if lo > 0:
                    assert _brute_rho(build_F(S, H, h, lo)) == pytest.approx(1.0, abs=1e-8)
                    assert _brute_rho(build_F(S, H, h, lo * (1 - 1e-6))) > 1 - 1e-12
                assert _brute_rho(build_F(S, H, h, hi)) == pytest.approx(1.0, abs=1e-8)
                assert _brute_rho(build_F(S, H, h, hi * (1 + 1e-6))) > 1
                assert all(rep.conditions.values())
                assert rep.reasons == []
            else:
                n_infeasible += 1
                assert rep.reasons, "an infeasible h must say why"
                assert not all(rep.conditions.values())
                mu_max = 4.0 / (h * float(np.min(np.abs(sp.lam_H))))
                rhos = [_brute_rho(build_F(S, H, h, mu))
                        for mu in np.linspace(0, mu_max, 400)[1:]]
                assert min(rhos) >= 1 - 1e-9
    assert n_feasible > 20 and n_infeasible > 5


@pytest.mark.parametrize("seed", range(3))
def test_optimal_gain_is_the_minimum_of_brute_force_rho(seed: int) -> None:
    """mu* minimises rho(F(mu)) (checked on a dense grid), rho(F(mu*)) matches brute force,
    and Property 1's bound holds."""
    for rng, S, H, hs in _systems(40, 200 + seed):
        sp = Spectra.of(S, H)
        h = float(hs[0])
        geo = pair_geometry(sp, np.array([h]))
        og = optimal_gain(geo)
        mu_star, rho_star = float(og.mu[0]), float(og.rho[0])
        assert _brute_rho(build_F(S, H, h, mu_star)) == pytest.approx(rho_star, rel=1e-9,
                                                                      abs=1e-12)
        lo, hi, feas = gain_interval(geo)
        top = float(hi[0]) if feas[0] else 4.0 / (h * float(np.min(np.abs(sp.lam_H))))
        grid = np.linspace(0, top, 300)
        assert np.all(rho_at(geo, grid[:, None])[:, 0] >= rho_star - 1e-12)
        assert rho_star >= float(property1_bound(geo)[0]) - 1e-12
        if feas[0]:
            assert lo[0] <= mu_star <= hi[0] and rho_star < 1
        del rng


def test_two_hundred_random_systems_feasibility_matches_brute_force() -> None:
    """Theorem 1's verdict equals 'some mu on a fine brute-force scan gives rho < 1' for 200
    random systems (mixed spectra, random digraphs with a spanning tree)."""
    agree = 0
    for _rng, S, H, hs in _systems(200, 999):
        sp = Spectra.of(S, H)
        h = float(hs[1])
        rep = analyze_sampling(sp, h)
        if rep.feasible:
            brute = _brute_rho(build_F(S, H, h, float(optimal_gain(
                pair_geometry(sp, np.array([h]))).mu[0]))) < 1
        else:
            mu_max = 4.0 / (h * float(np.min(np.abs(sp.lam_H))))
            brute = any(_brute_rho(build_F(S, H, h, mu)) < 1 - 1e-9
                        for mu in np.linspace(0, mu_max, 300)[1:])
        assert brute == rep.feasible, (S, H, h)
        agree += 1
    assert agree == 200


def test_q_sets_and_robust_spectrum_of_transformed_imaginary_pair() -> None:
    rng = np.random.default_rng(5)
    T = rng.standard_normal((2, 2)) + 2 * np.eye(2)
    S = T @ np.array([[0.0, 3.0], [-3.0, 0.0]]) @ np.linalg.inv(T)
    lam = robust_eigenvalues(S)
    assert np.all(lam.real == 0) and [q_set(complex(x)) for x in lam] == [3, 3]
    assert q_set(0j) == 4 and q_set(1 + 1j) == 1 and q_set(-1 + 0j) == 2


def test_chain_graph_jordan_block_has_real_spectrum() -> None:
    """A chain 0->1->...->10 gives H with eigenvalue 1 in one Jordan block; plain eigvals
    would invent graph phases, robust_eigenvalues returns exactly 1."""
    N = 10
    H = np.eye(N) - np.eye(N, k=-1)
    lam = robust_eigenvalues(H)
    assert np.all(lam == 1)
    rng = np.random.default_rng(0)
    P = np.eye(N)[rng.permutation(N)]
    assert np.all(robust_eigenvalues(P @ H @ P.T) == 1)


def test_zero_eigenvalue_q4_closed_form() -> None:
    """lambda_q = 0 (paper's Q4 limits, eq. (18)): interval (0, 2 Re l_i / (|l_i|^2 h))."""
    S = np.array([[0.0, 1.0], [0.0, 0.0]])  # double integrator: ramp leader, Jordan block
    H = np.array([[1.0, 0.0], [-1.0, 1.0]])
    sp = Spectra.of(S, H)
    h = 0.1
    rep = analyze_sampling(sp, h)
    assert rep.feasible
    assert rep.mu_interval == pytest.approx((0.0, 2 / h), rel=1e-15)


def test_condition_iii_at_exact_multiple_of_the_period() -> None:
    S = np.array([[0.0, 2.0], [-2.0, 0.0]])
    H = np.array([[1.0]])
    sp = Spectra.of(S, H)
    rep = analyze_sampling(sp, np.pi)  # Im(l) h = 2 pi
    assert not rep.feasible
    assert rep.conditions == {"phase": True, "magnitude": True,
                              "nonzero_spectral_mapping": False, "gain_intersection": True}
    assert "non-zero spectral mapping (III)" in rep.reasons[0]
    assert spectral_radius(S, H, np.pi, 0.3) == pytest.approx(1.0, abs=1e-12)


def test_corollary1_small_h_limit() -> None:
    """As h -> 0 the lower end tends to max Re(l_q)/Re(l_i) and the upper end to infinity."""
    rng = np.random.default_rng(3)
    S = random_S(rng, 3)
    H = random_topology(rng, 4).H
    sp = Spectra.of(S, H)
    lim = continuous_time_gain_limit(sp)["mu_lo_limit"]
    rep = analyze_sampling(sp, 1e-7)
    assert rep.feasible
    assert rep.mu_interval[0] == pytest.approx(max(lim, 0.0), rel=1e-5, abs=1e-6)
    assert rep.mu_interval[1] > 1e6


def test_special_case1_magnitude_identity_eq19() -> None:
    """Special Case 1 (theta_i = theta_q, Section III-C): psi = phi_q, and by eq. (19)
    1 - e^{2 Re h} sin^2 psi = [e^{Re h} cos(Im h) - 1]^2 / (U^2 + V^2): the magnitude
    condition (II) holds for every h but the isolated points e^{Re h} cos(Im h) = 1."""
    x, y = 0.3, 2.0
    S = np.array([[x, y], [-y, x]])                   # lambda_q = 0.3 +- 2j
    H = 1.7 * np.array([[x, -y], [y, x]])             # lambda_i = 1.7 lambda_q: same phase
    sp = Spectra.of(S, H)
    hs = np.linspace(0.01, 6.0, 4001)
    geo = pair_geometry(sp, hs)
    p = int(np.flatnonzero((sp.pair_lam_S.imag > 0) & (sp.pair_lam_H.imag > 0))[0])
    U = np.exp(x * hs) - np.cos(y * hs)               # eq. (6a)
    V = np.sin(y * hs)                                # eq. (6b)
    np.testing.assert_allclose(1.0 - geo.b[:, p],
                               (np.exp(x * hs) * np.cos(y * hs) - 1) ** 2 / (U ** 2 + V ** 2),
                               rtol=1e-9, atol=1e-12)
    assert geo.magnitude_ok()[:, p].all()             # no grid point is an isolated root
    # the isolated points: e^{x h} cos(y h) = 1 near h = 2 pi k / y (k = 1: h ~ 2.91)
    from scipy.optimize import brentq

    h_star = brentq(lambda h: np.exp(x * h) * np.cos(y * h) - 1.0, 2.5, 3.1)
    b_star = float(pair_geometry(sp, np.array([h_star])).b[0, p])
    assert b_star == pytest.approx(1.0, abs=1e-9)
