"""The vectorised simulator against the per-agent reference, and its closed forms.

Exactness contract: identical event sequences and the same errors and states, to 1e-12 relative
to ``max(1, |state|)``, as ``simulate_agents`` (N ``FollowerObserver`` s in a Python loop). Two
simulators that round differently can only agree where the problem is well conditioned, so the
random cases are screened (``_conditioning``): the triggering functions stay far above the
rounding level of the states, and the linear error map along the event sequence amplifies
perturbations by at most 1e3 (some switched event sequences amplify 1-ulp changes by 1e40).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from scipy import sparse

from etswarm.protocol.discretize import zoh
from etswarm.protocol.errors import SpecError
from etswarm.protocol.graph import Topology, topology_from_edges
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim.reference import simulate_agents
from etswarm.protocol.sim.simulator import NonFiniteStateError, SimulationResult, simulate
from etswarm.protocol.triggers import TRIGGER_KINDS, Trigger

METHODS = ("pattern", "quiet")
S_EX3 = np.array([[0.0, 1.0], [-1.0, 0.0]])
EDGES_EX3 = [[0, 1], [0, 2], [4, 1], [1, 2], [4, 3], [3, 4], [3, 2], [2, 3], [2, 4]]
S_EX1 = np.array([[0.0, 100.0], [-100.0, 0.0]])
EDGES_EX1 = [[0, 1], [3, 2], [1, 3], [2, 1], [2, 3]]


def sim(S: object, top: object, *, method: str = "auto", record_errors: bool = True,
        **kw: object) -> SimulationResult:
    """:func:`simulate` of the problem built from these arrays."""
    return simulate(Problem.from_arrays(S, top, **kw), method=method,  # type: ignore[arg-type]
                    record_errors=record_errors)


def sim_agents(S: object, top: object, **kw: object) -> SimulationResult:
    """:func:`simulate_agents` of the problem built from these arrays."""
    return simulate_agents(Problem.from_arrays(S, top, **kw))  # type: ignore[arg-type]


def _example3(alpha: float, steps: int = 5000) -> dict:
    return dict(h=0.001, mu=1.5, d=None, triggers=Trigger("exponential", 1.0, alpha),
                v0=[1.0, 0.0], eta0=0.0, steps=steps)


@cache
def _reference_example3(alpha: float) -> SimulationResult:
    return sim_agents(S_EX3, topology_from_edges(4, EDGES_EX3), **_example3(alpha))


def _leader_norms(S: np.ndarray, h: float, v0: np.ndarray, steps: int) -> np.ndarray:
    E, _ = zoh(S, h)
    v, out = np.asarray(v0, dtype=float), np.empty(steps + 1)
    for k in range(steps + 1):
        out[k] = np.linalg.norm(v)
        v = E @ v
    return out


def assert_same(a: SimulationResult, r: SimulationResult, S: np.ndarray, kw: dict,
                tol: float = 1e-12) -> None:
    """Identical events; errors, ``eta``, ``eta_hat``, ``v`` equal to ``tol`` relative to state."""
    assert (a.steps, a.followers) == (r.steps, r.followers)
    for i, (x, y) in enumerate(zip(a.event_steps, r.event_steps, strict=True), start=1):
        np.testing.assert_array_equal(x, y, err_msg=f"event steps of follower {i}")
        assert x.dtype == np.int64
    scale = np.maximum(1.0, _leader_norms(S, kw["h"], kw["v0"], kw["steps"]))[:, None]
    assert np.max(np.abs(a.error - r.error) / np.maximum(scale, r.error)) <= tol
    for name in ("eta", "eta_hat"):
        x, y = getattr(a, name), getattr(r, name)
        rel = np.linalg.norm(x - y, axis=1) / np.maximum(1.0, np.linalg.norm(y, axis=1))
        assert rel.max() <= tol, name
    assert np.linalg.norm(a.v - r.v) <= tol * max(1.0, np.linalg.norm(r.v))


# -- the paper's examples ------------------------------------------------------------------------
@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("alpha", [0.25, 2.0])
def test_example3_matches_reference(alpha: float, method: str) -> None:
    kw = _example3(alpha)
    a = sim(S_EX3, topology_from_edges(4, EDGES_EX3), method=method, **kw)
    r = _reference_example3(alpha)
    assert_same(a, r, S_EX3, kw)
    assert r.total_events > 0


def test_example3_alpha2_full_horizon_matches_reference() -> None:
    """20000 steps: irregular events, cyclic patterns, then everybody fires at every step."""
    kw = _example3(2.0, steps=20000)
    top = topology_from_edges(4, EDGES_EX3)
    assert_same(sim(S_EX3, top, **kw), sim_agents(S_EX3, top, **kw), S_EX3, kw)


def test_example3_alpha2_degrades_to_time_triggered() -> None:
    """Paper, Example 3: a fast trigger (gamma e^{alpha h} >= 1) ends in firing at every step."""
    r = sim(S_EX3, topology_from_edges(4, EDGES_EX3), **_example3(2.0, steps=20000))
    for i in range(1, 5):
        assert np.all(r.inter_event_steps(i)[-1000:] == 1)
    slow = sim(S_EX3, topology_from_edges(4, EDGES_EX3), **_example3(0.25, steps=20000))
    assert slow.total_events < 100 < r.total_events
    assert slow.final_error < 0.01


@pytest.mark.parametrize("method", METHODS)
def test_example1_periodic_matches_reference(method: str) -> None:
    top = topology_from_edges(3, EDGES_EX1)
    np.testing.assert_array_equal(top.H, [[2, -1, 0], [0, 1, -1], [-1, -1, 2]])  # paper, Ex. 1
    kw = dict(h=0.2, mu=25.0, triggers=Trigger("periodic"), v0=[1.0, 0.0], eta0=0.0,
              steps=600)
    a = sim(S_EX1, top, method=method, **kw)
    assert_same(a, sim_agents(S_EX1, top, **kw), S_EX1, kw)
    assert a.total_events == 3 * 600
    assert a.final_error < 1e-6          # h = 0.2, mu = 25 is non-pathological (Example 1)


# -- closed forms (independent of the reference) -----------------------------------------------
@pytest.mark.parametrize("method", METHODS)
def test_time_triggered_error_is_F_power(method: str) -> None:
    r"""Periodic triggers: :math:`\tilde\eta(t_k) = F^k\tilde\eta(0)` (eq. (11))."""
    top = topology_from_edges(4, EDGES_EX3)
    d = np.array([1.0, 0.5, 2.0, 1.5])
    h, mu, steps = 0.05, 0.8, 300
    rng = np.random.default_rng(3)
    v0, eta0 = rng.normal(size=2), rng.normal(size=(4, 2))
    res = sim(S_EX3, top, h=h, mu=mu, d=d, triggers=Trigger("periodic"), v0=v0,
                   eta0=eta0, steps=steps, method=method)
    E, Phi = zoh(S_EX3, h)
    F = np.kron(np.eye(4), E) - mu * np.kron(d[:, None] * top.H, Phi)
    e = (eta0 - v0).ravel()
    for k in range(steps + 1):
        np.testing.assert_allclose(res.error[k], np.linalg.norm(e.reshape(4, 2), axis=1),
                                   rtol=1e-12, atol=1e-13)
        e = F @ e


@pytest.mark.parametrize("method", METHODS)
def test_quiet_closed_form(method: str) -> None:
    r"""No event after :math:`t_0`:
    :math:`\eta(t_k) = E^k\eta_0 + kE^{k-1}\Phi\,\mu d a_0(v_0 - \eta_0)` (E, Phi commute)."""
    top = topology_from_edges(1, [[0, 1, 2.0]])
    h, mu, d, steps = 0.01, 0.3, [1.5], 400
    v0, eta0 = np.array([1.0, -0.5]), np.array([[0.2, 0.1]])
    res = sim(S_EX3, top, h=h, mu=mu, d=d, triggers=Trigger("exponential", 1e9, 0.0),
                   v0=v0, eta0=eta0, steps=steps, method=method)
    assert res.total_events == 0
    E, Phi = zoh(S_EX3, h)
    Ek = np.linalg.matrix_power(E, steps)
    eta = Ek @ eta0[0] + steps * np.linalg.matrix_power(E, steps - 1) @ Phi @ (
        mu * 1.5 * 2.0 * (v0 - eta0[0]))
    np.testing.assert_allclose(res.eta[0], eta, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(res.eta_hat[0], Ek @ eta0[0], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_trigger_is_strict(method: str) -> None:
    """S = 0: the gap is 0.5 k exactly; with f = 1 the first event is at k = 3, not 2."""
    top = topology_from_edges(1, [[0, 1]])
    E, Phi = zoh([[0.0]], 0.5)
    assert (E[0, 0], Phi[0, 0]) == (1.0, 0.5)
    kw = dict(h=0.5, mu=1.0, triggers=Trigger("exponential", 1.0, 0.0), v0=[1.0], eta0=0.0,
              steps=4)
    for res in (sim([[0.0]], top, method=method, **kw), sim_agents([[0.0]], top, **kw)):
        np.testing.assert_array_equal(res.event_steps[0], [0, 3])


# -- random networks, spectra, gains and triggers ------------------------------------------------
def _random_topology(rng: np.random.Generator, N: int) -> Topology:
    """A random weighted digraph with a spanning tree rooted at the leader (Assumption 1)."""
    A, a0 = np.zeros((N, N)), np.zeros(N)
    order = rng.permutation(N)
    for pos, i in enumerate(order):
        j = int(rng.integers(-1, pos)) if pos else -1
        if j < 0:
            a0[i] = rng.uniform(0.5, 2.0)
        else:
            A[i, order[j]] = rng.uniform(0.5, 2.0)
    extra = (rng.random((N, N)) < 0.3) & (A == 0)
    np.fill_diagonal(extra, False)
    A[extra] = rng.uniform(0.5, 2.0, size=int(extra.sum()))
    return Topology(A, a0)


_BLOCKS = ("stable", "unstable", "imaginary", "zero", "complex-stable", "complex-unstable")


def _random_S(rng: np.random.Generator) -> np.ndarray:
    """Real Jordan blocks of the kinds in ``_BLOCKS`` in a random, well-conditioned basis."""
    blocks = []
    for kind in rng.choice(_BLOCKS, size=int(rng.integers(1, 3))):
        if kind == "stable":
            blocks.append([[-rng.uniform(0.1, 2.0)]])
        elif kind == "unstable":
            blocks.append([[rng.uniform(0.05, 0.5)]])
        elif kind == "zero":
            blocks.append([[0.0]])
        else:
            w = rng.uniform(0.5, 3.0)
            s = {"imaginary": 0.0, "complex-stable": -rng.uniform(0.1, 1.0),
                 "complex-unstable": rng.uniform(0.05, 0.3)}[kind]
            blocks.append([[s, w], [-w, s]])
    n = sum(len(b) for b in blocks)
    J, o = np.zeros((n, n)), 0
    for b in blocks:
        J[o:o + len(b), o:o + len(b)] = b
        o += len(b)
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    V = Q @ np.diag(rng.uniform(0.7, 1.5, n))
    return V @ J @ np.linalg.inv(V)


def _best_mu(S: np.ndarray, top: Topology, d: np.ndarray, h: float) -> tuple[float, float]:
    """The mu on a grid minimising rho(F(mu)), F = I (x) E - mu DH (x) Phi, and that rho."""
    E, Phi = zoh(S, h)
    N = top.followers
    IE, DHP = np.kron(np.eye(N), E), np.kron(d[:, None] * top.H, Phi)
    rho, mu = min((max(abs(np.linalg.eigvals(IE - mu * DHP))), mu)
                  for mu in np.geomspace(0.01, 100.0, 60))
    return float(mu), float(rho)


def _random_case(seed: int, max_followers: int = 8) -> tuple[np.ndarray, Topology, dict]:
    rng = np.random.default_rng(seed)
    N = int(rng.integers(2, max_followers + 1))
    top = _random_topology(rng, N)
    S = _random_S(rng)
    n = S.shape[0]
    d = rng.uniform(0.5, 2.0, N)
    h = float(rng.uniform(0.01, 0.1))
    mu, rho = _best_mu(S, top, d, h)
    steps = int(rng.integers(200, 1200))
    growth = max(0.0, float(np.linalg.eigvals(S).real.max()))
    if growth > 0:                       # keep |v| <= 1e3 |v0|
        steps = max(20, min(steps, int(np.log(1e3) / (growth * h))))
    amax = 12.0 / (steps * h)            # f_i(t) >= sigma_i e^{-12}: far above rounding
    triggers = []
    for _ in range(N):
        kind = str(rng.choice(TRIGGER_KINDS))
        triggers.append(Trigger(kind, float(rng.uniform(0.05, 2.0)),
                                float(rng.uniform(0.0, 3.0 if kind == "reciprocal" else amax))))
    kw = dict(h=h, mu=mu, d=d, triggers=triggers, v0=rng.normal(size=n),
              eta0=rng.normal(size=(N, n)), steps=steps)
    return S, top, kw


def _conditioning(S: np.ndarray, top: Topology, kw: dict, r: SimulationResult) -> float:
    r"""max_k ||Phi(k, 0)||_2 of the linear error map along the event sequence of ``r``.

    Between events the state :math:`(\tilde\eta, \bar\eta)` moves by a fixed matrix and each
    event zeroes :math:`\bar\eta_i`, so this bounds how much a rounding difference can grow.
    """
    E, Phi = zoh(S, kw["h"])
    N, n = top.followers, S.shape[0]
    IE = np.kron(np.eye(N), E)
    K = kw["mu"] * np.kron(kw["d"][:, None] * top.H, Phi)
    M = np.block([[IE - K, K], [-K, IE + K]])
    fired = np.zeros((kw["steps"] + 1, N), dtype=bool)
    for i, ev in enumerate(r.event_steps):
        fired[ev, i] = True
    P, worst = np.eye(2 * N * n), 1.0
    for k in range(1, kw["steps"] + 1):
        P = M @ P
        P.reshape(2, N, n, -1)[1, fired[k]] = 0.0
        if k % 10 == 0 or k == kw["steps"]:
            worst = max(worst, float(np.linalg.norm(P, 2)))
    return worst


@cache
def _well_conditioned_case(seed: int) -> tuple[np.ndarray, Topology, dict, SimulationResult]:
    """The first of seeds ``seed, seed + 1000, ...`` whose problem is well conditioned."""
    for attempt in range(10):
        S, top, kw = _random_case(seed + 1000 * attempt)
        r = sim_agents(S, top, **kw)
        if _conditioning(S, top, kw, r) <= 1e3:
            return S, top, kw, r
    raise AssertionError(f"no well-conditioned case near seed {seed}")


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("seed", range(40))
def test_random_networks_match_reference(seed: int, method: str) -> None:
    S, top, kw, r = _well_conditioned_case(seed)
    a = sim(S, top, method=method, **kw)
    assert_same(a, r, S, kw)


def test_random_cases_cover_every_kind() -> None:
    """The seeded cases exercise every trigger kind, N = 2..8 and every kind of spectrum."""
    kinds, sizes, spectra = set(), set(), set()
    for seed in range(40):
        S, top, kw, _ = _well_conditioned_case(seed)
        kinds |= {tr.kind for tr in kw["triggers"]}
        sizes.add(top.followers)
        lam = np.linalg.eigvals(S)
        spectra |= {"stable" if z.real < -1e-9 else "unstable" if z.real > 1e-9 else
                    "zero" if abs(z) < 1e-9 else "imaginary" for z in lam}
    assert kinds == set(TRIGGER_KINDS)
    assert spectra == {"stable", "unstable", "zero", "imaginary"}
    assert sizes == set(range(2, 9))


@cache
def _larger_case() -> tuple[Topology, dict, SimulationResult]:
    """N = 24, n = 2: the first well-conditioned of a few seeded draws."""
    for seed in range(10):
        rng = np.random.default_rng(100 + seed)
        top = _random_topology(rng, 24)
        d = rng.uniform(0.5, 2.0, 24)
        kw = dict(h=0.05, mu=_best_mu(S_EX3, top, d, 0.05)[0], d=d, v0=[1.0, 0.0],
                  eta0=rng.normal(size=(24, 2)), steps=200,
                  triggers=[Trigger("exponential", 0.5, 0.1 + 0.02 * i) for i in range(24)])
        r = sim_agents(S_EX3, top, **kw)
        if _conditioning(S_EX3, top, kw, r) <= 1e3:
            return top, kw, r
    raise AssertionError("no well-conditioned draw")


@pytest.mark.parametrize("method", ["auto", "pattern"])
def test_larger_network_sparse_adjacency(method: str) -> None:
    """``auto`` picks the quiet engine here (2Nn = 96 > 32); ``A`` given as a CSR matrix."""
    top, kw, r = _larger_case()
    a = sim(S_EX3, Topology(sparse.csr_array(top.A), top.a0), method=method, **kw)
    assert_same(a, r, S_EX3, kw)
    assert r.total_events > 100


@settings(max_examples=50, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(seed=st.integers(0, 2**31 - 1), steps=st.integers(0, 150),
       record=st.booleans(), method=st.sampled_from(METHODS))
def test_invariants(seed: int, steps: int, record: bool, method: str) -> None:
    S, top, kw = _random_case(seed, max_followers=6)
    kw["steps"] = steps
    a = sim(S, top, record_errors=record, method=method, **kw)
    assert a.error is None if not record else a.error.shape == (steps + 1, top.followers)
    for i, ev in enumerate(a.event_steps, start=1):
        assert ev[0] == 0 and np.all(np.diff(ev) > 0) and ev[-1] <= steps
        if kw["triggers"][i - 1].kind == "periodic":
            np.testing.assert_array_equal(ev, np.arange(steps + 1))
        np.testing.assert_array_equal(a.inter_event_steps(i), np.diff(ev))
    assert a.total_events == sum(len(ev) - 1 for ev in a.event_steps)
    r = sim_agents(S, top, **kw)
    assume(_conditioning(S, top, kw, r) <= 1e3)
    for x, y in zip(a.event_steps, r.event_steps, strict=True):
        np.testing.assert_array_equal(x, y)
    assert a.final_error == pytest.approx(r.final_error, rel=1e-12, abs=1e-12)


# -- result object, errors -----------------------------------------------------------------------
def test_result_api() -> None:
    a = sim(S_EX3, topology_from_edges(4, EDGES_EX3), **_example3(0.25, steps=3000))
    b = sim(S_EX3, topology_from_edges(4, EDGES_EX3), record_errors=False,
                 **_example3(0.25, steps=3000))
    assert b.error is None
    assert b.final_error == pytest.approx(a.final_error, rel=1e-12)
    assert a.final_error == a.error[-1].max()
    np.testing.assert_array_equal(a.events_per_follower, [len(e) - 1 for e in a.event_steps])
    assert a.total_events == int(a.events_per_follower.sum())
    with pytest.raises(ValueError, match="follower ids are 1 .. 4"):
        a.inter_event_steps(0)
    with pytest.raises(ValueError):
        a.eta[0, 0] = 1.0                # read-only
    np.testing.assert_allclose(a.error[0], 1.0)
    e0 = sim(S_EX3, topology_from_edges(4, EDGES_EX3), **_example3(0.25, steps=0))
    assert [list(e) for e in e0.event_steps] == [[0]] * 4 and e0.total_events == 0


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(("mu", "where"), [(0.5, "leader state v"), (50.0, "estimation error")])
def test_overflow_names_the_step(mu: float, where: str, method: str) -> None:
    top = topology_from_edges(2, [[0, 1], [1, 2]])
    kw = dict(h=0.5, mu=mu, triggers=Trigger("periodic"), v0=[1.0], eta0=0.0, steps=2000)
    with pytest.raises(NonFiniteStateError, match=where) as ours:
        sim([[1.0]], top, method=method, **kw)
    with pytest.raises(NonFiniteStateError, match=where) as ref:
        sim_agents([[1.0]], top, **kw)
    assert ours.value.step == ref.value.step
    assert f"at step {ours.value.step} " in str(ours.value)


@pytest.mark.parametrize(("change", "match"), [
    ({"mu": 0.0}, "mu: must be a finite number > 0"),
    ({"d": [1.0, -1.0, 1.0, 1.0]}, "d: gains d_i must be > 0"),
    ({"d": [1.0, 1.0]}, "d: has length 2 but should have length 4"),
    ({"triggers": [Trigger("periodic")] * 3}, "triggers: expected one Trigger or 4"),
    ({"eta0": np.zeros((3, 2))}, r"eta0: must broadcast to shape \(4, 2\)"),
    ({"v0": [1.0]}, "v0: has length 1 but should have length 2"),
    ({"steps": -1}, "steps: must be an integer >= 0"),
    ({"steps": 2.5}, "steps: must be an integer >= 0"),
    ({"h": 0.0}, "h: sampling period must be"),
    ({"method": "fast"}, "method: unknown method 'fast'"),
])
def test_invalid_arguments(change: dict, match: str) -> None:
    kw = {**_example3(0.25, steps=10), **change}
    with pytest.raises(SpecError, match=match):
        sim(S_EX3, topology_from_edges(4, EDGES_EX3), **kw)


def test_pattern_engine_refuses_huge_networks() -> None:
    top = Topology(sparse.csr_array((300, 300)), np.ones(300))
    with pytest.raises(SpecError, match="method: the pattern engine works with dense"):
        sim(S_EX3, top, method="pattern", **_example3(0.25, steps=10))
    assert sim(S_EX3, top, **_example3(0.25, steps=10)).followers == 300
