"""Tests of protocol.bounds: beta/gamma, Theorems 3-4 and Corollary 4 of the paper.

Golden numbers for Example 3 come from the paper's text (gamma = 0.9994, beta = 1.0004) and from
independent closed forms computed here (eigenvalue of F from Lemma "eiFmu", eigenvalue condition
number of H); the paper's beta disagrees with sup_k ||F^k||/gamma^k — see docs/bounds.md.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from etswarm.protocol.discretize import zoh
from etswarm.protocol.errors import DimensionError, SpecError
from etswarm.protocol.theory.bounds import (
    InterEventBound,
    TransientConstant,
    check_inter_event_steps,
    transient_constant,
)
from etswarm.protocol.triggers import ExponentialEnvelope
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.linalg import block_diag
from scipy.optimize import brentq

# ---------------------------------------------------------------------------------------------
# Example 3 of the paper
# ---------------------------------------------------------------------------------------------

S3 = np.array([[0.0, 1.0], [-1.0, 0.0]])
H3 = np.array([[2, 0, 0, -1], [-1, 3, -1, 0], [0, -1, 2, -1], [0, -1, -1, 2]], dtype=float)
MU3, H3_STEP = 1.5, 1e-3


def build_F(S: np.ndarray, Hd: np.ndarray, h: float, mu: float) -> np.ndarray:
    E, Phi = zoh(S, h)
    return np.kron(np.eye(Hd.shape[0]), E) - mu * np.kron(Hd, Phi)


@pytest.fixture(scope="module")
def tc3() -> TransientConstant:
    return transient_constant(build_F(S3, H3, H3_STEP, MU3))


def env(sigma_m: float, sigma_M: float, alpha: float) -> ExponentialEnvelope:
    return ExponentialEnvelope(sigma_m, sigma_M, alpha, math.inf, "test")


def brute_beta(F: np.ndarray, gamma: float, K: int) -> float:
    """max_{k<=K} ||F^k|| / gamma^k by a plain loop of matrix products."""
    A = F / gamma
    P = np.eye(F.shape[0])
    best = 1.0
    for _ in range(K):
        P = P @ A
        best = max(best, float(np.linalg.norm(P, 2)))
    return best


def test_example3_gamma_matches_paper_and_closed_form(tc3):
    # Paper: "gamma = 0.9994" (4 decimals).
    assert round(tc3.gamma, 4) == 0.9994
    # Lemma (eiFmu): eigenvalues e^{lq h} - mu li int_0^h e^{lq t} dt; lq = +-i and the
    # eigenvalue of H with the smallest real part, (3 - sqrt 5)/2, give the spectral radius.
    lam = (3 - math.sqrt(5)) / 2
    z = np.exp(1j * H3_STEP) - MU3 * lam * (np.exp(1j * H3_STEP) - 1) / 1j
    assert tc3.gamma == pytest.approx(abs(z), rel=1e-14)
    assert tc3.gamma == pytest.approx(0.9994270510786569, rel=1e-13)


def test_example3_beta_disagrees_with_paper(tc3):
    """sup_k ||F^k||/gamma^k = 1.0087864556..., not the paper's 1.0004 (reported as erratum).

    Independent check: ||F^k||/gamma^k increases monotonically to its limit, the eigenvalue
    condition number ||x|| ||y|| / |y^H x| of H's eigenvalue (3 - sqrt 5)/2 (S is normal, so F is
    unitarily block diagonal with blocks e^{lq h} I - mu phi_q H).
    """
    from scipy.linalg import eig

    w, vl, vr = eig(H3, left=True, right=True)
    i = int(np.argmin(np.abs(w)))
    kappa = np.linalg.norm(vr[:, i]) * np.linalg.norm(vl[:, i]) / abs(vl[:, i].conj() @ vr[:, i])
    assert np.isfinite(tc3.value) and not tc3.defective
    assert tc3.value == pytest.approx(kappa, rel=1e-9)
    assert round(tc3.value, 4) == 1.0088
    assert round(tc3.value, 4) != 1.0004          # the paper's printed value
    # The paper's 1.0004 is only reached as max_{k<=K} for K of about 24 steps.
    assert brute_beta(build_F(S3, H3, H3_STEP, MU3), tc3.gamma, 24) == pytest.approx(1.0004,
                                                                                      abs=5e-5)
    # F is defective (H has a Jordan block at 3) but not at a dominant eigenvalue; the
    # dominant-part bound certifies the scan: upper == value.
    assert tc3.upper == pytest.approx(tc3.value, rel=1e-12)


# ---------------------------------------------------------------------------------------------
# beta and gamma on random matrices, versus brute force
# ---------------------------------------------------------------------------------------------

def rot(r: float, t: float) -> np.ndarray:
    return r * np.array([[math.cos(t), -math.sin(t)], [math.sin(t), math.cos(t)]])


def _orth(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.linalg.qr(rng.standard_normal((n, n)))[0]


def _case(kind: str, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    core = block_diag(rot(0.9, rng.uniform(0.2, 1.0)), 0.5, -0.7, rot(0.6, 1.0))
    if kind == "normal":
        Q = _orth(rng, 6)
        return Q @ core @ Q.T
    if kind == "nonnormal_pair":
        V = rng.standard_normal((6, 6))
        return V @ core @ np.linalg.inv(V)
    if kind == "two_pairs":
        V = rng.standard_normal((6, 6))
        D = block_diag(rot(0.9, 0.3), rot(0.9, 0.71), 0.5, 0.2)
        return V @ D @ np.linalg.inv(V)
    if kind == "negative_real":
        V = rng.standard_normal((5, 5))
        return V @ np.diag([-0.9, 0.9, 0.5, 0.2, 0.1]) @ np.linalg.inv(V)
    if kind == "schur_triangular":
        return np.triu(rng.standard_normal((6, 6)), 1) * 2 + np.diag(rng.uniform(-0.9, 0.9, 6))
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["normal", "nonnormal_pair", "two_pairs", "negative_real",
                                  "schur_triangular"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_beta_matches_brute_force_scan(kind, seed):
    F = _case(kind, seed)
    tc = transient_constant(F)
    assert tc.gamma == pytest.approx(float(np.max(np.abs(np.linalg.eigvals(F)))), rel=1e-14)
    assert np.isfinite(tc.value) and not tc.defective
    assert "CAP" not in tc.method
    if kind == "two_pairs":          # quasi-periodic: value = max over the (long) scan
        assert "distinct frequencies" in tc.method and tc.k_max_scanned >= 16384
        ref = brute_beta(F, tc.gamma, tc.k_max_scanned)
        assert ref >= brute_beta(F, tc.gamma, 4000)
    else:
        ref = brute_beta(F, tc.gamma, 4000)
    assert tc.value == pytest.approx(ref, rel=1e-10)
    assert tc.upper is not None and ref <= tc.upper * (1 + 1e-12)
    if kind == "normal":
        assert tc.value == pytest.approx(1.0, abs=1e-11)
        assert tc.upper == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("kind", ["jordan", "jordan_similar", "jordan4_similar",
                                  "complex_jordan"])
def test_defective_dominant_eigenvalue_gives_inf(kind):
    rng = np.random.default_rng(7)
    if kind == "jordan":
        F = np.array([[0.9, 1.0, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 0.2]])
    elif kind == "jordan_similar":
        V = rng.standard_normal((3, 3))
        F = V @ np.array([[0.9, 1.0, 0.0], [0.0, 0.9, 0.0], [0.0, 0.0, 0.2]]) @ np.linalg.inv(V)
    elif kind == "jordan4_similar":      # computed eigenvalues split by ~eps^(1/4)
        W = rng.standard_normal((4, 4))
        F = W @ (0.8 * np.eye(4) + np.diag(np.ones(3), 1)) @ np.linalg.inv(W)
    else:
        W = rng.standard_normal((4, 4))
        C = rot(0.9, 0.4)
        F = W @ np.block([[C, np.eye(2)], [np.zeros((2, 2)), C]]) @ np.linalg.inv(W)
    tc = transient_constant(F)
    assert tc.value == math.inf and tc.defective and tc.upper is None


def test_semisimple_repeated_and_near_equal_dominant_eigenvalues_are_finite():
    rng = np.random.default_rng(3)
    Q = _orth(rng, 3)
    for d in ([0.9, 0.9, 0.3], [0.9, 0.9 * (1 - 1e-9), 0.3]):
        tc = transient_constant(Q @ np.diag(d) @ Q.T)
        assert not tc.defective
        assert tc.value == pytest.approx(1.0, abs=1e-12)


def test_defective_subdominant_eigenvalue_is_finite():
    F = block_diag(rot(0.9, 0.5), np.array([[0.5, 3.0], [0.0, 0.5]]))
    tc = transient_constant(F)
    assert np.isfinite(tc.value) and not tc.defective
    assert tc.value == pytest.approx(brute_beta(F, 0.9, 2000), rel=1e-12)
    assert tc.upper is not None and tc.upper >= tc.value


def test_nilpotent_and_explicit_gamma():
    N = np.array([[0.0, 1.0], [0.0, 0.0]])
    V = np.array([[1.0, 2.0], [0.5, -1.0]])
    for F in (N, V @ N @ np.linalg.inv(V), np.zeros((2, 2))):
        tc = transient_constant(F)
        assert tc.gamma == 0.0 and tc.value == math.inf
        assert "gamma=g" in tc.method
    tc = transient_constant(N, gamma=0.5)          # ||N^k|| / 0.5^k: 1, 2, 0, 0, ...
    assert tc.value == pytest.approx(2.0) and tc.gamma == 0.5
    J = np.array([[0.9, 1.0], [0.0, 0.9]])
    assert transient_constant(J, gamma=0.5).value == math.inf            # gamma < rho
    tc = transient_constant(J, gamma=0.95)                               # gamma > rho: finite
    assert tc.value == pytest.approx(brute_beta(J, 0.95, 3000), rel=1e-12)
    with pytest.raises(SpecError, match="gamma"):
        transient_constant(J, gamma=-1.0)


def test_scan_cap_is_reported():
    tc = transient_constant(rot(0.9, 1e-4), k_max=1024)   # period 62832 steps > cap
    assert "CAP" in tc.method and tc.k_max_scanned == 1024


# ---------------------------------------------------------------------------------------------
# Theorem 3 / Corollary 4 / Theorem 4: the root solve
# ---------------------------------------------------------------------------------------------

def lhs_rhs(b: InterEventBound, s: np.ndarray, chi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both sides of (solutionS) in plain floating point, with chi in place of chi3."""
    z = 0.0 if b.skew else b.norm_S * s * b.h
    with np.errstate(invalid="ignore", divide="ignore"):
        lhs = s * b.h * np.where(z > 0, np.expm1(z) / np.where(z > 0, z, 1.0), 1.0)
    rhs = b.sigma_m / (b.gamma ** (-s) * chi + b.chi1 * np.exp(b.alpha * b.h * s))
    return lhs, rhs


def chi3_direct(b: InterEventBound, k: np.ndarray) -> np.ndarray:
    """chi3 exactly as printed in the paper (valid for x != 1, moderate k)."""
    x = b.gamma * math.exp(b.alpha * b.h)
    return b.mu * b.norm_H * b.beta * b.eta_tilde0_norm * x ** k + b.chi2 * (1 - x ** k)


def _general_S_bound(alpha: float, eta0: float = 2.0, **kw) -> InterEventBound:
    S = np.array([[0.1, 1.0], [-0.5, -0.2]])
    Hd = np.array([[2.0, -1.0, 0.0], [0.0, 1.5, -0.5], [-1.0, 0.0, 1.0]])
    return InterEventBound.from_system(S, Hd, 0.02, 0.8, env(0.7, 1.3, alpha), eta0, **kw)


@pytest.fixture(scope="module", params=["ex3_a0.25", "ex3_a2", "general_a0.5", "general_a8",
                                        "ex3_alpha0"])
def bound(request, tc3) -> InterEventBound:
    name = request.param
    if name.startswith("ex3"):
        alpha = {"ex3_a0.25": 0.25, "ex3_a2": 2.0, "ex3_alpha0": 0.0}[name]
        return InterEventBound.from_system(S3, H3, H3_STEP, MU3, env(1.0, 1.0, alpha), 3.0,
                                           beta=tc3)
    return _general_S_bound(0.5 if name == "general_a0.5" else 8.0)


def test_s_solves_its_equation(bound):
    assert bound.applicable
    k = np.array([0, 1, 2, 5, 10, 50, 100, 500, 1000, 3000])
    s = bound.s(k)
    assert s.shape == k.shape and np.all(s > 0)
    np.testing.assert_allclose(bound.chi3(k), chi3_direct(bound, k), rtol=1e-11)
    lhs, rhs = lhs_rhs(bound, s, chi3_direct(bound, k))
    np.testing.assert_allclose(lhs / rhs, 1.0, rtol=0, atol=1e-12)
    # the theorem's bracket: 0 < s <= sigma_m / (h (chi1 + chi3))
    assert np.all(s <= bound.sigma_m / (bound.h * (bound.chi1 + bound.chi3(k))) * (1 + 1e-14))


def test_skew_flag_auto(bound):
    assert bound.skew == (bound.norm_S == 1.0)     # Example 3's S is skew, the general S is not


def test_limits_and_no_overflow(bound):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        big = np.array([1e4, 1e6, 1e9, 1e15, 1e300])
        s = bound.s(big)
        chi = bound.chi3(big)
    assert np.all(np.isfinite(s)) and np.all(s >= 0)
    if bound.x < 1:
        assert bound.s_star is not None and bound.s_star > 0
        assert bound.s_limit == bound.s_star
        np.testing.assert_allclose(s[2:], bound.s_star, rtol=1e-12)
        np.testing.assert_allclose(chi[2:], bound.chi2, rtol=1e-12)
        lhs, rhs = lhs_rhs(bound, np.array([bound.s_star]), np.array([bound.chi2]))
        assert lhs[0] / rhs[0] == pytest.approx(1.0, abs=1e-12)
    else:
        assert bound.s_star is None and bound.tau_d_star is None and bound.s_limit == 0.0
        assert s[-1] == 0.0 and np.all(np.diff(s) <= 0)
        assert chi[-1] == math.inf


def test_monotone_when_chi3_increases(bound):
    k = np.arange(0, 20000, 7)
    s = bound.s(k)
    a = bound.mu * bound.norm_H * bound.beta * bound.eta_tilde0_norm
    if bound.x >= 1 or a <= bound.chi2:          # chi3 = chi2 + (a - chi2) x^k increasing
        assert np.all(np.diff(s) <= 1e-12 * s[:-1])
    else:
        assert np.all(np.diff(s) >= -1e-12 * s[:-1])


def test_s_increases_in_k_when_initial_error_dominates():
    b = _general_S_bound(0.5, eta0=1e4)
    assert b.x < 1 and b.mu * b.norm_H * b.beta * b.eta_tilde0_norm > b.chi2
    s = b.s(np.arange(0, 5000, 10))
    assert np.all(np.diff(s) >= 0) and s[-1] <= b.s_star


def test_tau_d_is_h_times_s_and_solves_theorem4(bound):
    """Theorem 4's equation in tau, solved independently with brentq."""
    k = np.array([1, 100, 2000])
    tau = bound.tau_d(k)
    np.testing.assert_array_equal(tau, bound.h * bound.s(k))
    for kk, t in zip(k, tau, strict=True):
        c3 = float(chi3_direct(bound, np.array([kk]))[0])

        def eq(tt: float, c3: float = c3) -> float:
            lhs = tt if bound.skew else math.expm1(bound.norm_S * tt) / bound.norm_S
            return lhs - bound.sigma_m / (bound.gamma ** (-tt / bound.h) * c3
                                          + bound.chi1 * math.exp(bound.alpha * tt))

        ref = brentq(eq, 0.0, bound.sigma_m / (bound.chi1 + c3), xtol=1e-300, rtol=1e-15)
        assert t == pytest.approx(ref, rel=1e-12)
    if bound.s_star is not None:
        assert bound.tau_d_star == bound.h * bound.s_star


def test_vectorised_shapes(bound):
    k = np.arange(12).reshape(3, 4)
    assert bound.s(k).shape == (3, 4)
    assert np.ndim(bound.s(5)) == 0
    with pytest.raises(SpecError, match="k"):
        bound.s([-1])


def _direct_bound(gamma: float, alpha: float, h: float, **kw) -> InterEventBound:
    base = dict(beta=1.2, norm_G=0.05, norm_H=2.0, norm_S=0.0, sigma_m=0.5, sigma_M=1.0,
                mu=1.0, N=4, eta_tilde0_norm=1.5, skew=True)
    base.update(kw)
    chi1 = base["mu"] * base["norm_H"] * math.sqrt(base["N"]) * base["sigma_M"]
    L = math.log(gamma) + alpha * h
    c = chi1 * base["beta"] * base["norm_G"] * math.exp(alpha * h)
    chi2 = c / -math.expm1(L) if L != 0 else math.inf
    return InterEventBound(gamma=gamma, alpha=alpha, h=h, chi1=chi1, chi2=chi2, **base)


def test_x_equal_one_limit():
    b = _direct_bound(0.5, math.log(2.0), 1.0)          # ln(0.5) + ln 2 == 0 exactly
    assert b.log_x == 0.0 and b.s_star is None
    k = np.array([0.0, 1.0, 10.0, 1e3])
    a = b.mu * b.norm_H * b.beta * b.eta_tilde0_norm
    c = b.chi1 * b.beta * b.norm_G * 2.0
    np.testing.assert_allclose(b.chi3(k), a + c * k, rtol=1e-14)
    for g in (0.5 * (1 - 1e-9), 0.5 * (1 + 1e-9)):       # continuity across x = 1
        np.testing.assert_allclose(_direct_bound(g, math.log(2.0), 1.0).s(k), b.s(k), rtol=1e-6)
    lhs, rhs = lhs_rhs(b, b.s(k), a + c * k)
    np.testing.assert_allclose(lhs / rhs, 1.0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(gamma=st.floats(0.05, 0.999), alpha=st.floats(0.0, 5.0), h=st.floats(1e-4, 0.5),
       norm_S=st.floats(0.0, 3.0), skew=st.booleans(), eta0=st.floats(0.0, 1e3),
       sigma_m=st.floats(1e-3, 1.0), k=st.integers(0, 5000))
def test_s_residual_property(gamma, alpha, h, norm_S, skew, eta0, sigma_m, k):
    b = _direct_bound(gamma, alpha, h, norm_S=norm_S, skew=skew, eta_tilde0_norm=eta0,
                      sigma_m=sigma_m)
    s = b.s(np.array([k]))
    L = math.log(gamma) + alpha * h
    a = b.mu * b.norm_H * b.beta * eta0
    c = b.chi1 * b.beta * b.norm_G * math.exp(alpha * h)
    if k * L > 600:
        return                                   # plain floating point cannot check it
    q = k if L == 0 else math.expm1(k * L) / math.expm1(L)
    chi = a * math.exp(k * L) + c * q
    assert s[0] > 0
    # both sides of (solutionS) in log form, so that gamma^(-s) may exceed the float range
    sv = float(s[0])
    z = 0.0 if b.skew else b.norm_S * sv * b.h
    log_growth = 0.0 if z == 0 else (z + math.log(-math.expm1(-z)) - math.log(z))
    log_lhs = math.log(sv * b.h) + log_growth
    terms = [math.log(b.chi1) + b.alpha * b.h * sv]
    if chi > 0:
        terms.append(-sv * math.log(b.gamma) + math.log(chi))
    log_rhs = math.log(b.sigma_m) - float(np.logaddexp.reduce(terms))
    assert log_lhs == pytest.approx(log_rhs, abs=1e-11)


def test_chi1_consistency_is_checked():
    with pytest.raises(SpecError, match="chi1"):
        dataclasses.replace(_direct_bound(0.5, 0.1, 1.0), chi1=1.0)


# ---------------------------------------------------------------------------------------------
# Corollary 4 and applicability
# ---------------------------------------------------------------------------------------------

def test_corollary4_flag():
    Hd = np.array([[1.0, 0.0], [-1.0, 2.0]])
    e = env(1.0, 1.0, 0.1)
    b_zero = InterEventBound.from_system(np.zeros((2, 2)), Hd, 0.05, 1.0, e, 1.0)
    assert b_zero.skew and b_zero.norm_S == 0.0
    skew = InterEventBound.from_system(S3, Hd, 0.05, 1.0, e, 1.0)
    thm3 = InterEventBound.from_system(S3, Hd, 0.05, 1.0, e, 1.0, corollary4=False)
    assert skew.skew and not thm3.skew
    k = np.arange(1, 400)
    assert np.all(thm3.s(k) < skew.s(k))          # Corollary 4 is tighter
    dissipative = np.array([[-0.5, 1.0], [-1.0, -0.2]])
    forced = InterEventBound.from_system(dissipative, Hd, 0.05, 1.0, e, 1.0, corollary4=True)
    auto = InterEventBound.from_system(dissipative, Hd, 0.05, 1.0, e, 1.0)
    assert forced.skew and not auto.skew
    with pytest.raises(SpecError, match="corollary4"):
        InterEventBound.from_system(np.array([[0.1, 1.0], [-1.0, 0.0]]), Hd, 0.05, 1.0, e, 1.0,
                                    corollary4=True)


def test_not_applicable_when_F_not_schur_or_beta_infinite():
    Hd = np.array([[1.0, 0.0], [-1.0, 2.0]])
    e = env(1.0, 1.0, 0.1)
    b = InterEventBound.from_system(S3, Hd, 0.05, 100.0, e, 1.0)        # mu far too large
    assert b.gamma > 1 and not b.applicable and "not Schur" in b.reason
    np.testing.assert_array_equal(b.s([1, 2, 3]), 0.0)
    assert b.s_star is None
    # Hd = I + nilpotent with S = 0: F = I - mu h Hd has a defective dominant eigenvalue.
    b = InterEventBound.from_system(np.zeros((1, 1)), np.array([[1.0, -1.0], [0.0, 1.0]]),
                                    0.1, 1.0, e, 1.0)
    assert b.beta == math.inf and not b.applicable and "infinite" in b.reason
    np.testing.assert_array_equal(b.s([1, 10]), 0.0)


def test_from_system_validation():
    with pytest.raises(SpecError, match="h"):
        InterEventBound.from_system(S3, H3, -1.0, 1.0, env(1, 1, 0), 1.0)
    with pytest.raises(SpecError, match="envelope"):
        InterEventBound.from_system(S3, H3, 0.1, 1.0, env(2, 1, 0), 1.0)
    with pytest.raises(DimensionError, match="Hd"):
        InterEventBound.from_system(S3, np.ones((2, 3)), 0.1, 1.0, env(1, 1, 0), 1.0)


# ---------------------------------------------------------------------------------------------
# check_inter_event_steps
# ---------------------------------------------------------------------------------------------

def test_check_counts_violations_exactly():
    b = _direct_bound(0.9, 0.0, 0.01)
    s_all = b.s(np.arange(0, 200))
    assert s_all.max() > 2                                # some intervals of 1..2 steps violate
    ev = [np.array([0, 1, 3, 40, 41, 120]), np.array([0, 60, 100]), np.array([0, 2, 5, 9]),
          np.array([0])]
    res = check_inter_event_steps(ev, b)
    ends = np.concatenate([e[1:] for e in ev])
    st = np.concatenate([np.diff(e) for e in ev])
    bound_k = b.s(ends)
    assert res.checked == ends.size
    assert res.violations == int(np.sum(~(st > bound_k)))
    assert res.min_margin == pytest.approx(float(np.min(st - bound_k)))
    fv = res.first_violation
    assert fv is not None and fv["follower"] == 1 and fv["l"] == 0 and fv["k"] == 1
    assert fv["s"] == 1 and fv["bound"] == pytest.approx(float(b.s(1)))
    p1 = res.per_follower[0]
    assert p1["events"] == 6 and p1["intervals"] == 5 and p1["min_step"] == 1
    assert p1["max_step"] == 79 and p1["late_min_step"] == 79         # 120 >= 0.9 * 120
    assert res.per_follower[3]["intervals"] == 0 and res.per_follower[3]["late_min_step"] is None


def test_check_validation():
    b = _direct_bound(0.9, 0.0, 0.01)
    good = [np.array([0, 5])] * 4
    with pytest.raises(DimensionError, match="event_steps"):
        check_inter_event_steps(good[:3], b)
    with pytest.raises(SpecError, match="step 0"):
        check_inter_event_steps([np.array([1, 5])] + good[1:], b)
    with pytest.raises(SpecError, match="increasing"):
        check_inter_event_steps([np.array([0, 5, 5])] + good[1:], b)


# ---------------------------------------------------------------------------------------------
# Theorem 3 itself: a brute-force event simulator
# ---------------------------------------------------------------------------------------------

def simulate_events(S, A, a0, d, mu, h, sigma, alpha, steps, eta0, v0) -> list[np.ndarray]:
    """Plain loop over steps of the network (eqs. (compensator), (exosystem1), (setrigger)).

    eta_i(k+1) = E eta_i + Phi mu d_i [sum_j a_ij (hat_j - hat_i) + a_i0 (v - hat_i)],
    hat_p(k+1-) = E hat_p(k); follower i fires at k >= 1 iff
    ||eta_i - hat_i|| > sigma_i e^{-alpha t_k}; t_0 is an event of every follower.
    """
    E, Phi = zoh(S, h)
    N = A.shape[0]
    eta, v, hat = eta0.copy(), v0.copy(), np.zeros_like(eta0)
    events: list[list[int]] = [[0] for _ in range(N)]
    for k in range(steps + 1):
        for i in range(N):
            if k == 0 or np.linalg.norm(eta[i] - hat[i]) > sigma[i] * math.exp(-alpha * k * h):
                hat[i] = eta[i]
                if k:
                    events[i].append(k)
        new = np.empty_like(eta)
        for i in range(N):
            acc = a0[i] * (v - hat[i])
            for j in range(N):
                if A[i, j] != 0:
                    acc = acc + A[i, j] * (hat[j] - hat[i])
            new[i] = E @ eta[i] + Phi @ (mu * d[i] * acc)
        eta, v, hat = new, E @ v, hat @ E.T
    return [np.array(e) for e in events]


def _run_theorem3(S, A, a0, d, mu, h, sigma, alpha, steps, eta0, v0, beta=None):
    H = np.diag(A.sum(axis=1) + a0) - A
    Hd = np.diag(d) @ H
    ev = simulate_events(S, A, a0, d, mu, h, sigma, alpha, steps, eta0, v0)
    b = InterEventBound.from_system(S, Hd, h, mu, env(sigma.min(), sigma.max(), alpha),
                                    float(np.linalg.norm(eta0 - v0)), beta=beta)
    assert b.applicable, b.reason
    return b, check_inter_event_steps(ev, b)


@pytest.mark.parametrize("alpha", [0.25, 2.0])
def test_theorem3_holds_on_example3(alpha, tc3):
    A = np.diag(np.diag(H3)) - H3
    a0 = H3.sum(axis=1)
    rng = np.random.default_rng(11)
    v0, eta0 = rng.standard_normal(2), 2.0 * rng.standard_normal((4, 2))
    b, res = _run_theorem3(S3, A, a0, np.ones(4), MU3, H3_STEP, np.ones(4), alpha, 3000,
                           eta0, v0, beta=tc3)
    assert (b.x < 1) == (alpha == 0.25)
    assert res.checked > 10
    assert res.violations == 0, res.first_violation
    assert res.min_margin > 0


RANDOM_SYSTEMS = [
    # (seed, S, h, alpha, with D)
    (1, [[0.2, 1.5], [-1.5, 0.2]], 0.02, 0.5, False),      # unstable leader, x < 1
    (2, [[0.3, 0.8], [-0.4, -0.1]], 0.02, 3.0, False),     # general S, x > 1
    (3, [[-0.2, 1.0], [-1.0, -0.2]], 0.05, 0.0, True),     # stable leader, alpha = 0, D H
    (4, [[0.0, 2.0], [-2.0, 0.0]], 0.01, 1.0, True),       # skew S (Corollary 4), D H
]


@pytest.mark.parametrize(("seed", "S", "h", "alpha", "with_d"), RANDOM_SYSTEMS)
def test_theorem3_holds_on_random_systems(seed, S, h, alpha, with_d):
    rng = np.random.default_rng(seed)
    S = np.array(S)
    N = 3
    A = np.zeros((N, N))
    A[1, 0], A[2, 1] = rng.uniform(0.5, 2.0, 2)           # spanning tree 0 -> 1 -> 2 -> 3
    A[0, 2] = rng.uniform(0.5, 2.0)                        # a cycle back to follower 1
    a0 = np.array([rng.uniform(0.5, 2.0), 0.0, 0.0])
    d = rng.uniform(0.5, 2.0, N) if with_d else np.ones(N)
    Hd = np.diag(d) @ (np.diag(A.sum(axis=1) + a0) - A)
    mus = np.linspace(0.05, 4.0, 80)
    rhos = [np.max(np.abs(np.linalg.eigvals(build_F(S, Hd, h, m)))) for m in mus]
    mu = float(mus[int(np.argmin(rhos))])
    assert min(rhos) < 1
    sigma = rng.uniform(0.3, 1.5, N)
    v0, eta0 = rng.standard_normal(2), 2.0 * rng.standard_normal((N, 2))
    b, res = _run_theorem3(S, A, a0, d, mu, h, sigma, alpha, 1500, eta0, v0)
    assert b.skew == (seed == 4)
    assert res.checked > 5
    assert res.violations == 0, res.first_violation
