"""Tests of the transient constant (Section IV): ||F^k|| <= beta gamma^k, gamma = rho(F).

Golden numbers for Example 3 come from the paper's text (gamma = 0.9994, beta = 1.0004) and from
independent closed forms computed here (eigenvalue of F from Lemma 3, eq. (12); eigenvalue
condition number of H); the paper's beta disagrees with sup_k ||F^k||/gamma^k — see
docs/errata.md, item 3.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from scipy.linalg import block_diag
from theorykit import H3, H3_STEP, LIBRARY, MU3, S3, build_F, example3_transient

from etswarm.protocol.errors import SpecError
from etswarm.protocol.problem import Problem
from etswarm.protocol.spec.scenario import load_scenario
from etswarm.protocol.theory.bounds import beta_certified, theorem3_bound
from etswarm.protocol.theory.transient import (
    SCAN_STEPS_MAX,
    TransientConstant,
    default_scan_steps,
    transient_constant,
)


@pytest.fixture(scope="module")
def tc3() -> TransientConstant:
    return example3_transient()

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
    # Lemma 3, eq. (12): eigenvalues e^{lq h} - mu li int_0^h e^{lq t} dt; lq = +-i and the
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
    # upper (from eigenvectors) and the scan's value agree to the BLAS kernels' rounding
    assert tc3.upper == pytest.approx(tc3.value, rel=1e-10)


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
    # the scan divides by the computed gamma: k steps add ~k eps to ||(F/gamma)^k||
    assert tc.upper is not None and ref <= tc.upper * (1 + 1e-10)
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


def test_scan_does_not_depend_on_the_clock(monkeypatch):
    # a slow (loaded) machine: every clock reading is an hour later than the last one. The
    # scan behind every report is capped by a number of powers only, so beta and its
    # certificate do not change (a time budget would have cut this scan after one batch).
    problem = Problem.from_scenario(load_scenario(LIBRARY / "paper-example-3.toml"))
    calm = theorem3_bound(problem)
    hour = iter(range(0, 10**9, 3600))
    for name in ("perf_counter", "monotonic", "time", "process_time"):
        monkeypatch.setattr(time, name, lambda: float(next(hour)))
    loaded = theorem3_bound(problem.with_steps(problem.steps))
    assert calm is not None and loaded is not None
    a, b = calm.beta_info, loaded.beta_info
    assert (b.value, b.upper, b.method) == (a.value, a.upper, a.method)
    assert "CAP" not in a.method and beta_certified(calm)


def test_default_cap_is_a_count_of_powers():
    assert default_scan_steps(8) == SCAN_STEPS_MAX                  # Example 3: never capped
    assert default_scan_steps(100) == 4096                          # a few seconds' worth
    assert 4096 < default_scan_steps(40) < SCAN_STEPS_MAX
    assert default_scan_steps(40) == default_scan_steps(40)


def test_large_non_normal_matrix_is_not_taken_for_nilpotent():
    """(F/||F||)^n vanishes to working precision for n = 240 although rho(F) = 0.3 ~ ||F||/3:
    F is not nilpotent (the power test alone said it was: gamma = 0, beta = inf)."""
    n = 240
    F = np.diag(np.linspace(0.05, 0.3, n)) + 0.5 * np.diag(np.ones(n - 1), 1)
    eps = np.finfo(float).eps
    assert np.linalg.norm(np.linalg.matrix_power(F / np.linalg.norm(F, 2), n), 2) <= 1e3 * n * eps
    tc = transient_constant(F, k_max=64)
    assert tc.gamma == pytest.approx(0.3, rel=1e-12)
    assert "nilpotent" not in tc.method
