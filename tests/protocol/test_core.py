"""Discretisation, triggers, the per-agent state machine, Corollary 3."""

from __future__ import annotations

import math

import numpy as np
import pytest
from randsys import random_S
from scipy.integrate import quad_vec
from scipy.linalg import expm

from etswarm.protocol.discretize import phi1, zoh
from etswarm.protocol.errors import SpecError
from etswarm.protocol.observer import Broadcast, FollowerObserver, LeaderGenerator
from etswarm.protocol.spectra import Spectra
from etswarm.protocol.theory.brute_force import spectral_radius
from etswarm.protocol.theory.sampling import sinusoidal_feasible_periods
from etswarm.protocol.theory.scaling import fisher_fuller_scaling
from etswarm.protocol.theory.sweep import sweep_periods
from etswarm.protocol.triggers import Trigger, exponential_envelope


@pytest.mark.parametrize("seed", range(5))
def test_zoh_matches_quadrature(seed: int) -> None:
    """E = expm(S h) and Phi = int_0^h expm(S tau) dtau (adaptive quadrature), normwise."""
    rng = np.random.default_rng(seed)
    S = random_S(rng, 3)
    h = float(rng.uniform(0.01, 1.0))
    E, Phi = zoh(S, h)
    assert np.linalg.norm(E - expm(S * h)) <= 1e-12 * np.linalg.norm(E)
    ref, _ = quad_vec(lambda t: expm(S * t), 0, h, epsabs=1e-14, epsrel=1e-13)
    assert np.linalg.norm(Phi - ref) <= 1e-10 * np.linalg.norm(Phi)


def test_zoh_singular_and_nilpotent() -> None:
    E, Phi = zoh(np.zeros((2, 2)), 0.3)
    assert np.array_equal(E, np.eye(2)) and np.allclose(Phi, 0.3 * np.eye(2), rtol=1e-15)
    E, Phi = zoh(np.array([[0.0, 1.0], [0.0, 0.0]]), 0.5)   # ramp: exact polynomials
    assert np.allclose(E, [[1, 0.5], [0, 1]], rtol=1e-15)
    assert np.allclose(Phi, [[0.5, 0.125], [0, 0.5]], rtol=1e-15)
    with pytest.raises(SpecError, match="h: sampling period must be a finite number > 0"):
        zoh(np.eye(2), 0.0)


def test_phi1_is_accurate_near_zero_and_far() -> None:
    z = np.array([0, 1e-12, 1e-9j, 1e-6 + 1e-6j, 0.5 - 2j, 30 + 1j, -40 + 0.1j, 2j * np.pi])
    ref = np.array([1.0] + [complex(np.expm1(complex(x)) / x) if abs(x) > 1e-3 else
                            sum(complex(x) ** k / math.factorial(k + 1) for k in range(12))
                            for x in z[1:]])
    assert np.allclose(phi1(z), ref, rtol=1e-14, atol=0)


def test_trigger_thresholds_and_envelopes() -> None:
    t = np.array([0.0, 1.0, 10.0])
    assert np.allclose(Trigger("exponential", 2.0, 0.5).threshold(t), 2 * np.exp(-0.5 * t))
    assert np.allclose(Trigger("reciprocal", 2.0, 0.5).threshold(t), 2 / (0.5 * t + 1))
    assert np.allclose(Trigger("log", 2.0, 0.5).threshold(t), 2 * np.log1p(np.exp(-0.5 * t)))
    assert np.all(Trigger("periodic").threshold(t) == -np.inf)
    env = exponential_envelope([Trigger("exponential", 1.0, 0.25),
                                Trigger("exponential", 0.5, 0.25)], h=0.01, steps=10)
    assert (env.sigma_m, env.sigma_M, env.alpha, env.valid_until) == (0.5, 1.0, 0.25, math.inf)
    env = exponential_envelope([Trigger("log", 1.0, 2.0)], h=0.01, steps=10)
    tt = np.linspace(0, 50, 2001)
    f = Trigger("log", 1.0, 2.0).threshold(tt)
    assert np.all(env.sigma_m * np.exp(-2 * tt) <= f * (1 + 1e-12))
    assert np.all(f <= env.sigma_M * np.exp(-2 * tt) * (1 + 1e-12))
    env = exponential_envelope([Trigger("reciprocal", 1.0, 1.0)], h=0.1, steps=100)
    assert env.valid_until == pytest.approx(10.0) and env.sigma_m == pytest.approx(1 / 11)
    assert exponential_envelope([Trigger("periodic")], h=0.1, steps=10) is None
    with pytest.raises(SpecError, match="trigger.kind: unknown trigger kind 'sometimes'"):
        Trigger("sometimes")


def _observer(trigger: Trigger) -> tuple[FollowerObserver, np.ndarray]:
    S = np.array([[0.0, 1.0], [-1.0, 0.0]])
    E, Phi = zoh(S, 0.1)
    ob = FollowerObserver(1, {0: 1.0, 2: 2.0}, E=E, Phi=Phi, gain=1.5, trigger=trigger, h=0.1,
                          eta0=np.zeros(2))
    return ob, E


def test_observer_step_is_the_exact_zoh_update() -> None:
    ob, E = _observer(Trigger("periodic"))
    _, Phi = zoh(np.array([[0.0, 1.0], [-1.0, 0.0]]), 0.1)
    b = ob.decide()
    assert b is not None and (b.sender, b.step, b.index) == (1, 0, 0)
    v = np.array([1.0, 0.0])
    x2 = np.array([0.5, -0.5])
    ob.receive(Broadcast(0, 0, 0, v))
    ob.receive(Broadcast(2, 0, 0, x2))
    ob.update()
    u = 1.5 * (1.0 * (v - 0) + 2.0 * (x2 - 0))
    assert np.allclose(ob.eta, Phi @ u, rtol=1e-15)
    assert ob.k == 1


def test_late_broadcast_is_rolled_forward_exactly() -> None:
    """A neighbour broadcast of step m applied at step k equals E^(k-m) of it (open loop)."""
    on_time, E = _observer(Trigger("exponential", 1e9, 0.0))  # never fires after t0
    late, _ = _observer(Trigger("exponential", 1e9, 0.0))
    x = np.array([0.3, 0.7])
    for ob in (on_time, late):
        ob.decide()
        ob.receive(Broadcast(0, 0, 0, np.array([1.0, 0.0])))
    on_time.receive(Broadcast(2, 0, 0, x))
    for k in range(3):
        for ob in (on_time, late):
            if k:
                ob.decide()
            ob.update()
    late.decide()
    assert late.receive(Broadcast(2, 0, 0, x)) is True and late.late == 1
    on_time.decide()
    assert np.allclose(late.pred[2], on_time.pred[2], rtol=1e-15)
    assert not late.receive(Broadcast(2, 0, 0, x))          # stale: ignored
    with pytest.raises(ValueError, match="from the future step 9"):
        late.receive(Broadcast(2, 9, 1, x))


def test_leader_generator_recurrence() -> None:
    S = np.array([[0.0, 1.0], [-1.0, 0.0]])
    E, _ = zoh(S, 0.01)
    lead = LeaderGenerator(E, np.array([1.0, 0.0]))
    for _ in range(100):
        lead.advance()
    assert np.allclose(lead.sample().eta, [math.cos(1.0), -math.sin(1.0)], atol=1e-13)


def test_corollary3_scaling_removes_graph_phases_in_example1() -> None:
    """With D H real (Fisher–Fuller), every theta_i = 0 and Corollary 2's intervals become
    (2 m pi/w, (2m+1) pi/w); brute force agrees inside one of them."""
    S = np.array([[0.0, 100.0], [-100.0, 0.0]])
    H = np.array([[2.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, -1.0, 2.0]])
    d = fisher_fuller_scaling(H).d
    DH = np.diag(d) @ H
    sp = Spectra.of(S, DH)
    assert np.all(sp.lam_H.imag == 0)
    ivs = sinusoidal_feasible_periods(sp, 0.2)
    assert ivs[0][1] == pytest.approx(math.pi / 100, rel=1e-14)
    sw = sweep_periods(sp, 1e-4, 0.2, 500)
    assert sw.intervals[0][1] == pytest.approx(math.pi / 100, abs=1e-12)
    assert sw.intervals[0][1] > sweep_periods(Spectra.of(S, H), 1e-4, 0.2, 500).intervals[0][1]
    assert spectral_radius(S, DH, 0.03, 1.0) < 1 < spectral_radius(S, H, 0.03, 0.01)
