"""Theorem 3 checked on events: check_inter_event_steps, and a brute-force event simulator
(a plain loop, independent of the library's simulators) on Example 3 and random systems."""

from __future__ import annotations

import math

import numpy as np
import pytest
from theorykit import H3, H3_STEP, MU3, S3, build_F, direct_bound, env, example3_transient

from etswarm.protocol.discretize import zoh
from etswarm.protocol.errors import DimensionError, SpecError
from etswarm.protocol.theory.bound_check import check_inter_event_steps
from etswarm.protocol.theory.bounds import InterEventBound
from etswarm.protocol.theory.transient import TransientConstant


@pytest.fixture(scope="module")
def tc3() -> TransientConstant:
    return example3_transient()

# ---------------------------------------------------------------------------------------------
# check_inter_event_steps
# ---------------------------------------------------------------------------------------------

def test_check_counts_violations_exactly():
    b = direct_bound(0.9, 0.0, 0.01)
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
    # events counts after t0 (docs/conventions.md), as everywhere; the t0 event in events_with_t0
    assert p1["events"] == p1["events_after_t0"] == 5 and p1["events_with_t0"] == 6
    assert p1["intervals"] == 5 and p1["min_step"] == 1
    assert p1["max_step"] == 79 and p1["late_min_step"] == 79         # 120 >= 0.9 * 120
    assert res.per_follower[3]["intervals"] == 0 and res.per_follower[3]["late_min_step"] is None


def test_check_validation():
    b = direct_bound(0.9, 0.0, 0.01)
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
    """Plain loop over steps of the network (eqs. (2), (3), (4)).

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
