"""Fisher-Fuller scaling D for Corollary 3: every eigenvalue of D·H real, positive, simple."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from etswarm.protocol.errors import AssumptionError, DimensionError
from etswarm.protocol.graph import Topology, topology_from_edges
from etswarm.protocol.theory.scaling import (
    IDENTITY_GAP,
    REAL_TOL,
    ScalingError,
    ScalingResult,
    fisher_fuller_scaling,
    has_real_simple_spectrum,
    leading_pivots,
    spectral_robustness,
    spectral_separation,
)

# Example 1 (Fig. 1 of the paper): 0->1, 3->2, 1->3, 2->1, 2->3.
EX1_EDGES = [[0, 1], [3, 2], [1, 3], [2, 1], [2, 3]]
EX1_H = np.array([[2, -1, 0], [0, 1, -1], [-1, -1, 2]], dtype=float)
# Example 3: 0->2, 0->1, 4->1, 1->2, 4->3, 3->4, 3->2, 2->3, 2->4.
EX3_EDGES = [[0, 2], [0, 1], [4, 1], [1, 2], [4, 3], [3, 4], [3, 2], [2, 3], [2, 4]]
EX3_H = np.array([[2, 0, 0, -1], [-1, 3, -1, 0], [0, -1, 2, -1], [0, -1, -1, 2]], dtype=float)


def independent_check(H: np.ndarray, r: ScalingResult) -> None:
    """Re-derive every claim of ``r`` without the module: numpy.roots of det(lambda I - DH)."""
    N = H.shape[0]
    assert r.d.shape == (N,) and np.all(r.d > 0) and r.d.max() == 1.0
    M = np.diag(r.d) @ H
    w = np.linalg.eigvals(M)
    scale = np.max(np.abs(w))
    assert np.max(np.abs(w.imag)) <= REAL_TOL * scale
    lam = np.sort(w.real)
    assert lam[0] > 0
    np.testing.assert_allclose(r.eigenvalues, lam, rtol=1e-9, atol=1e-12 * scale)
    if N > 1:
        gap = np.min(np.diff(lam)) / lam[-1]
        assert gap > 1e-9
        assert r.min_relative_gap == pytest.approx(gap, rel=1e-6)
    # Second opinion on the spectrum from the characteristic polynomial (small N only: roots
    # of a polynomial are ill-conditioned, so compare loosely).
    if N <= 6 and r.min_relative_gap > 1e-2:
        roots = np.roots(np.poly(M))
        np.testing.assert_allclose(np.sort(roots.real), lam, rtol=1e-6, atol=1e-8 * scale)
        assert np.max(np.abs(roots.imag)) <= 1e-6 * scale


# --------------------------------------------------------------------------------------------
# The paper's examples


def test_example1_edges_give_the_papers_H():
    np.testing.assert_array_equal(topology_from_edges(3, EX1_EDGES).H, EX1_H)
    np.testing.assert_array_equal(topology_from_edges(4, EX3_EDGES).H, EX3_H)


def test_example1_H_has_complex_spectrum():
    # The paper prints {2.4196 +- 0.6063j, 0.1067}; det H = 1 forces the real one to be
    # 1/|2.4196+0.6063j|^2 = 0.1607 (digits transposed in the paper). Verified with numpy.
    w = np.linalg.eigvals(EX1_H)
    w = w[np.argsort(w.imag)]
    np.testing.assert_allclose(w, [2.419643 - 0.606291j, 0.160713, 2.419643 + 0.606291j],
                               atol=1e-6)
    assert not has_real_simple_spectrum(EX1_H)


def test_example1_scaling():
    r = fisher_fuller_scaling(EX1_H)
    independent_check(EX1_H, r)
    assert r.method == "fisher-fuller" and r.max_imag == 0.0
    # Regression values of this construction (the properties are checked independently above).
    np.testing.assert_allclose(r.d, [0.486968, 1.0, 0.685390], rtol=1e-5)
    np.testing.assert_allclose(r.eigenvalues, [0.129459, 1.528029, 1.687226], rtol=1e-5)
    assert r.separation > 0.07 and r.condition < 10
    np.testing.assert_allclose(leading_pivots(EX1_H), [2.0, 1.0, 0.5])


def test_example3_H_has_a_defective_double_eigenvalue():
    w = np.sort(np.linalg.eigvals(EX3_H).real)
    np.testing.assert_allclose(w, [(3 - 5 ** 0.5) / 2, (3 + 5 ** 0.5) / 2, 3, 3], atol=1e-7)
    assert np.linalg.matrix_rank(EX3_H - 3 * np.eye(4)) == 3    # one Jordan block for 3
    assert not has_real_simple_spectrum(EX3_H)


def test_example3_scaling():
    r = fisher_fuller_scaling(EX3_H)
    independent_check(EX3_H, r)
    assert r.method == "fisher-fuller"
    np.testing.assert_allclose(r.d, [1.0, 0.414178, 0.553661, 0.388905], rtol=1e-5)
    np.testing.assert_allclose(r.eigenvalues, [0.181698, 1.449703, 1.653993, 1.842273],
                               rtol=1e-5)
    assert r.separation > 0.09


@pytest.mark.parametrize("H", [EX1_H, EX3_H], ids=["example1", "example3"])
def test_robustness_objective_on_examples(H):
    r = fisher_fuller_scaling(H, objective="robustness")
    independent_check(H, r)
    assert r.objective == "robustness"
    assert r.robustness >= fisher_fuller_scaling(H).robustness
    assert r.condition < 3


# --------------------------------------------------------------------------------------------
# Random digraphs with a spanning tree rooted at the leader


def random_topology(rng: np.random.Generator, N: int, kind: str) -> Topology:
    """``tree``: random spanning tree plus extra edges; ``cycle``: one directed cycle through
    all followers, entered from the leader; ``chain``: 0 -> p1 -> ... -> pN, unit weights (H
    has eigenvalue 1 of multiplicity N, a single Jordan block)."""
    order = [int(i) + 1 for i in rng.permutation(N)]
    edges: list[list[float]] = []
    if kind == "chain":
        edges = [[a, b, 1.0] for a, b in zip([0, *order[:-1]], order, strict=True)]
    elif kind == "cycle":
        edges = [[0, order[0], rng.uniform(0.1, 5)]]
        edges += [[a, b, rng.uniform(0.1, 5)]
                  for a, b in zip(order, order[1:] + order[:1], strict=True)]
        for i in order[1:]:
            if rng.random() < 0.15:
                edges.append([0, i, rng.uniform(0.1, 5)])
    else:
        for pos, i in enumerate(order):
            parent = 0 if pos == 0 else [0, *order[:pos]][int(rng.integers(0, pos + 1))]
            edges.append([parent, i, rng.uniform(0.1, 5)])
        have = {(int(e[0]), int(e[1])) for e in edges}
        p = rng.uniform(0.0, 0.4)
        for i in range(1, N + 1):
            for j in range(1, N + 1):
                if i != j and (j, i) not in have and rng.random() < p:
                    edges.append([j, i, rng.uniform(0.1, 5)])
    return topology_from_edges(N, edges)


@pytest.mark.parametrize("kind", ["tree", "cycle", "chain"])
@pytest.mark.parametrize("block", range(4))
def test_random_digraphs(kind, block):
    """4 blocks x 3 kinds x 20 graphs = 240 digraphs of 2..12 followers."""
    rng = np.random.default_rng([7, block, ["tree", "cycle", "chain"].index(kind)])
    complex_seen = 0   # graphs whose H is not real-simple
    for _ in range(20):
        N = int(rng.integers(2, 13))
        H = random_topology(rng, N, kind).H
        complex_seen += not has_real_simple_spectrum(H)
        r = fisher_fuller_scaling(H)
        independent_check(H, r)
        w = np.linalg.eigvals(H)
        if (has_real_simple_spectrum(H) and w.real.min() > 0
                and np.min(np.diff(np.sort(w.real))) >= IDENTITY_GAP * w.real.max()):
            assert r.method == "identity"
        if r.method == "identity":
            np.testing.assert_array_equal(r.d, np.ones(N))
        if kind == "chain":
            assert r.method == "fisher-fuller"
            assert r.min_relative_gap > 0.5 / N     # near {1..N}/N, the best possible 1/N
    if kind == "chain":
        assert complex_seen == 20                   # eigenvalue 1 repeated N times
    if kind == "cycle":
        assert complex_seen >= 10                   # mostly complex (not 2-cycles)


@pytest.mark.parametrize("N", range(2, 13))
def test_chain_splits_single_jordan_block(N):
    H = np.eye(N) - np.eye(N, k=-1)
    assert np.linalg.matrix_rank(H - np.eye(N)) == N - 1
    r = fisher_fuller_scaling(H)
    independent_check(H, r)
    # DH is triangular, so its eigenvalues are d itself; the search spreads them evenly.
    np.testing.assert_allclose(np.sort(r.d), r.eigenvalues, rtol=1e-12)
    assert r.separation > 0.9 / N
    assert r.d.min() > 0.9 / N


def test_robustness_objective_trades_gap_for_conditioning():
    H = np.eye(12) - np.eye(12, k=-1)
    sep, rob = fisher_fuller_scaling(H), fisher_fuller_scaling(H, objective="robustness")
    independent_check(H, rob)
    assert rob.condition < 100 < 1e4 < sep.condition
    assert rob.robustness > sep.robustness and sep.separation > rob.separation


@pytest.mark.parametrize("kind", ["tree", "cycle"])
def test_random_digraphs_robustness_objective(kind):
    rng = np.random.default_rng([11, ["tree", "cycle"].index(kind)])
    for _ in range(10):
        H = random_topology(rng, int(rng.integers(2, 9)), kind).H
        independent_check(H, fisher_fuller_scaling(H, objective="robustness"))


@st.composite
def digraphs(draw):
    N = draw(st.integers(2, 10))
    seed = draw(st.integers(0, 2 ** 32 - 1))
    kind = draw(st.sampled_from(["tree", "cycle", "chain"]))
    scale = draw(st.floats(1e-3, 1e3))
    return scale * random_topology(np.random.default_rng(seed), N, kind).H


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(digraphs())
def test_property_real_positive_simple_and_scale_invariant(H):
    r = fisher_fuller_scaling(H)
    independent_check(H, r)
    # Everything in the construction is relative, so D(cH) = D(H).
    r2 = fisher_fuller_scaling(7.0 * H)
    np.testing.assert_allclose(r2.d, r.d, rtol=1e-6)


# --------------------------------------------------------------------------------------------
# The identity rule


def test_identity_accepted_when_spectrum_already_real_simple():
    # Undirected path 0 - 1 - 2 - 3: symmetric H, real and distinct eigenvalues.
    H = topology_from_edges(3, [[0, 1], [1, 2], [2, 1], [2, 3], [3, 2]]).H
    r = fisher_fuller_scaling(H)
    assert r.method == "identity" and r.steps == ()
    np.testing.assert_array_equal(r.d, np.ones(3))
    independent_check(H, r)


def test_identity_rule_threshold_follows_min_gap():
    H = np.diag([1.0, 1.0 + 1e-5, 2.0])     # real, simple, relative gap 5e-6 < IDENTITY_GAP
    assert fisher_fuller_scaling(H).method == "fisher-fuller"
    assert fisher_fuller_scaling(H, min_gap=1e-6).method == "identity"


def test_single_follower_is_identity():
    r = fisher_fuller_scaling([[0.5]])
    assert r.method == "identity" and r.min_relative_gap == 1.0
    np.testing.assert_array_equal(r.eigenvalues, [0.5])


# --------------------------------------------------------------------------------------------
# Trace and result object


def test_steps_trace_the_induction():
    r = fisher_fuller_scaling(EX3_H)
    assert [s.k for s in r.steps] == [1, 2, 3, 4]
    for s in r.steps:
        Dk = np.diag(s.d)
        lam = np.sort(np.linalg.eigvals(Dk @ EX3_H[:s.k, :s.k]).real)
        np.testing.assert_allclose(s.eigenvalues, lam, rtol=1e-9)
        assert max(s.d) == 1.0 and 0 < s.admissible <= s.candidates
        assert s.pivot == pytest.approx(leading_pivots(EX3_H)[s.k - 1])
    assert r.separation >= r.polished_from * (1 - 1e-12)


def test_result_is_frozen():
    r = fisher_fuller_scaling(EX1_H)
    with pytest.raises(dataclasses.FrozenInstanceError):
        r.d = np.ones(3)  # type: ignore[misc]
    with pytest.raises(ValueError, match="read-only"):
        r.d[0] = 2.0
    np.testing.assert_array_equal(r.D, np.diag(r.d))


# --------------------------------------------------------------------------------------------
# Helpers


def test_spectral_measures():
    assert spectral_separation([1, 2, 3]) == pytest.approx(1 / 3)
    assert spectral_separation([1, 1, 3]) == 0.0
    assert spectral_separation([-1, 2]) == -np.inf
    # Normal matrix: every condition number is 1, so r = min(l1, gaps / 2) / lmax.
    assert spectral_robustness(np.diag([1.0, 2.0, 4.0])) == pytest.approx(0.5 / 4)
    assert spectral_robustness(EX1_H) == -np.inf
    assert has_real_simple_spectrum(np.diag([1.0, 2.0]))
    assert not has_real_simple_spectrum(np.eye(2))
    assert not has_real_simple_spectrum(np.zeros((2, 2)))
    assert has_real_simple_spectrum([[0.0]])


# --------------------------------------------------------------------------------------------
# Errors


def test_laplacian_without_leader_is_rejected():
    # Undirected triangle with no leader edge: H = L is singular (Assumption 1 fails).
    L = [[2, -1, -1], [-1, 2, -1], [-1, -1, 2]]
    with pytest.raises(AssumptionError, match=r"^H: leading principal minor of order 3 "
                       r"\(rows/columns 1\.\.3\) is 0, not > 0: H is not a nonsingular "
                       r"M-matrix, so Assumption 1"):
        fisher_fuller_scaling(L)


def test_negative_leading_minor_is_rejected():
    with pytest.raises(AssumptionError, match=r"minor of order 2 \(rows/columns 1\.\.2\) is "
                       r"-3, not > 0"):
        fisher_fuller_scaling([[1.0, 2.0], [2.0, 1.0]])
    with pytest.raises(ValueError, match=r"minor of order 1 .* is -1, not > 0"):
        fisher_fuller_scaling([[-1.0, 0.0], [0.0, 1.0]])


def test_numerically_zero_minor_is_rejected():
    H = np.array([[1.0, -1.0], [-1.0, 1.0 + 1e-14]])
    with pytest.raises(AssumptionError, match=r"order 2 .* numerically zero"):
        fisher_fuller_scaling(H)


def test_bad_arguments():
    with pytest.raises(DimensionError, match=r"^H: has shape \(2, 3\) but should be square"):
        fisher_fuller_scaling(np.ones((2, 3)))
    with pytest.raises(ValueError, match=r"min_gap must be in \(0, 1\), got 0"):
        fisher_fuller_scaling(EX1_H, min_gap=0)
    with pytest.raises(ValueError, match="objective must be"):
        fisher_fuller_scaling(EX1_H, objective="fast")  # type: ignore[arg-type]


def test_unreachable_min_gap_raises():
    # A chain of 4 has eigenvalues d; the best relative gap is below 1/3.
    with pytest.raises(ScalingError, match=r"relative gap 0\.\d+ < the required 0\.5"):
        fisher_fuller_scaling(np.eye(4) - np.eye(4, k=-1), min_gap=0.5)
