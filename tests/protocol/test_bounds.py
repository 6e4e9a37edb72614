"""Tests of Theorems 3 and 4 and Corollary 4 (eqs. (32)-(34), (40)-(43)): the root solve of
s(k,h) and s*(h), their limits, Corollary 4's left side, and when the bound applies."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import brentq
from theorykit import H3, H3_STEP, MU3, S3, direct_bound, env, example3_transient

from etswarm.protocol.errors import DimensionError, SpecError
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.theory.transient import TransientConstant


@pytest.fixture(scope="module")
def tc3() -> TransientConstant:
    return example3_transient()

# ---------------------------------------------------------------------------------------------
# Theorem 3 / Corollary 4 / Theorem 4: the root solve
# ---------------------------------------------------------------------------------------------

def lhs_rhs(b: InterEventBound, s: np.ndarray, chi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both sides of (34a) in plain floating point, with chi in place of chi3."""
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
    # the theorem's bracket: 0 < s <= sigma_m / (h (chi1 + chi3)); the solve works in u = ln s
    # to 1e-15 max(1, |u|), so at s ~ 1e-194 (|u| ~ 446) s itself is good to ~4e-13 relative
    top = bound.sigma_m / (bound.h * (bound.chi1 + bound.chi3(k)))
    u = np.log(s)
    assert np.all(u <= np.log(top) + 4e-15 * np.maximum(1.0, np.abs(u)))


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


def test_x_equal_one_limit():
    b = direct_bound(0.5, math.log(2.0), 1.0)          # ln(0.5) + ln 2 == 0 exactly
    assert b.log_x == 0.0 and b.s_star is None
    k = np.array([0.0, 1.0, 10.0, 1e3])
    a = b.mu * b.norm_H * b.beta * b.eta_tilde0_norm
    c = b.chi1 * b.beta * b.norm_G * 2.0
    np.testing.assert_allclose(b.chi3(k), a + c * k, rtol=1e-14)
    for g in (0.5 * (1 - 1e-9), 0.5 * (1 + 1e-9)):       # continuity across x = 1
        np.testing.assert_allclose(direct_bound(g, math.log(2.0), 1.0).s(k), b.s(k), rtol=1e-6)
    lhs, rhs = lhs_rhs(b, b.s(k), a + c * k)
    np.testing.assert_allclose(lhs / rhs, 1.0, atol=1e-12)


@settings(max_examples=150, deadline=None)
@given(gamma=st.floats(0.05, 0.999), alpha=st.floats(0.0, 5.0), h=st.floats(1e-4, 0.5),
       norm_S=st.floats(0.0, 3.0), skew=st.booleans(), eta0=st.floats(0.0, 1e3),
       sigma_m=st.floats(1e-3, 1.0), k=st.integers(0, 5000))
def test_s_residual_property(gamma, alpha, h, norm_S, skew, eta0, sigma_m, k):
    b = direct_bound(gamma, alpha, h, norm_S=norm_S, skew=skew, eta_tilde0_norm=eta0,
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
    # both sides of (34a) in log form, so that gamma^(-s) may exceed the float range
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
        dataclasses.replace(direct_bound(0.5, 0.1, 1.0), chi1=1.0)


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


