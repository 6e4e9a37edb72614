"""Speed of the vectorised simulator, side by side with a plain numpy step loop and the
per-agent reference ``simulate_agents``, in one run (ratios, not only times).

Cases: the paper's Example 3 (N = 4, n = 2, h = 0.001, mu = 1.5, f_i = e^{-alpha t}) with
alpha = 0.25 (64 events in 20000 steps) and alpha = 2 (~900 irregular event steps, then
time-triggered), 20000 steps; and 10^4 followers on a sparse random digraph with a spanning tree
from the leader, n = 2, 1000 steps. ``simulate_agents`` is linear in the steps, so it is timed
on 5000 steps and scaled; the same-length ratio is reported too. Timings are best-of-N with the
compared calls interleaved, so a loaded machine slows both sides alike.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np
from scipy import sparse

from etswarm.protocol.discretize import zoh
from etswarm.protocol.graph import Topology, topology_from_edges
from etswarm.protocol.problem import Problem
from etswarm.protocol.sim import reference, simulator
from etswarm.protocol.sim.result import SimulationResult
from etswarm.protocol.triggers import Trigger


def simulate(S: np.ndarray, top: Topology, *, record_errors: bool = True, **kw: object
             ) -> SimulationResult:
    """The whole path from arrays: build the Problem (validation, ZOH), then simulate."""
    return simulator.simulate(Problem.from_arrays(S, top, **kw),  # type: ignore[arg-type]
                              record_errors=record_errors)


def simulate_agents(S: np.ndarray, top: Topology, **kw: object) -> SimulationResult:
    return reference.simulate_agents(Problem.from_arrays(S, top, **kw))  # type: ignore[arg-type]


S_EX3 = np.array([[0.0, 1.0], [-1.0, 0.0]])
EDGES_EX3 = [[0, 1], [0, 2], [4, 1], [1, 2], [4, 3], [3, 4], [3, 2], [2, 3], [2, 4]]


def example3(alpha: float, steps: int = 20000) -> tuple[np.ndarray, Topology, dict]:
    kw = dict(h=0.001, mu=1.5, d=None, triggers=Trigger("exponential", 1.0, alpha),
              v0=[1.0, 0.0], eta0=0.0, steps=steps)
    return S_EX3, topology_from_edges(4, EDGES_EX3), kw


def random_network(N: int, *, seed: int = 0, extra_in: int = 2) -> Topology:
    """A sparse digraph: a random spanning tree rooted at the leader (1% of the followers hear
    the leader) plus ``extra_in`` random in-edges per follower; ``A`` is a CSR matrix."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(N)
    roots = max(1, N // 100)
    a0 = np.zeros(N)
    a0[order[:roots]] = 1.0
    pos = np.arange(roots, N)
    rows = order[pos]
    cols = order[(rng.random(pos.size) * pos).astype(np.int64)]   # an earlier follower
    r, c = rng.integers(0, N, extra_in * N), rng.integers(0, N, extra_in * N)
    keep = r != c
    rows, cols = np.r_[rows, r[keep]], np.r_[cols, c[keep]]
    A = sparse.csr_array((np.ones(rows.size), (rows, cols)), shape=(N, N))
    A.sum_duplicates()
    A.data[:] = 1.0
    return Topology(A, a0)


def numpy_step_loop(S: np.ndarray, top: Topology, *, h: float, mu: float, d: object,
                    triggers: Trigger, v0: object, eta0: object, steps: int) -> int:
    """The straightforward vectorised loop over steps (dense H); returns the number of events."""
    E, Phi = zoh(S, h)
    N, n = top.followers, E.shape[0]
    H, a0 = top.H, top.a0[:, None]
    g = mu * (np.ones(N) if d is None else np.asarray(d))[:, None]
    f = triggers.threshold(np.arange(steps + 1) * h)
    v = np.asarray(v0, dtype=float)
    eta = np.array(np.broadcast_to(np.asarray(eta0, dtype=float), (N, n)))
    hat = eta.copy()
    error = np.empty((steps + 1, N))
    events = 0
    for k in range(steps + 1):
        error[k] = np.linalg.norm(eta - v, axis=1)
        if k:
            fire = np.linalg.norm(eta - hat, axis=1) > f[k]
            hat[fire] = eta[fire]
            events += int(fire.sum())
        if k == steps:
            break
        u = g * (a0 * v - H @ hat)
        eta = eta @ E.T + u @ Phi.T
        hat = hat @ E.T
        v = E @ v
    return events


def best_of(*fns: Callable[[], object], repeats: int) -> list[float]:
    """Best wall time (time.perf_counter) of each of ``fns`` over ``repeats`` rounds; the calls
    are interleaved so that every function sees the same load."""
    best = [float("inf")] * len(fns)
    for _ in range(repeats):
        for i, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn()
            best[i] = min(best[i], time.perf_counter() - t0)
    return best


REF_STEPS = 5000     # the reference is linear in the steps: timed on 5000, scaled to 20000


def run() -> list[dict]:
    rows: list[dict] = []

    def row(name: str, value: float, unit: str, target: str | None = None,
            ok: bool | None = None) -> None:
        rows.append(dict(name=name, value=value, unit=unit, target=target, ok=ok))

    for alpha in (0.25, 2.0):
        S, top, kw = example3(alpha)
        short = {**kw, "steps": REF_STEPS}
        res = simulate(S, top, **kw)
        events = numpy_step_loop(S, top, **kw)
        pairs = zip(simulate_agents(S, top, **short).event_steps,
                    simulate(S, top, **short).event_steps, strict=True)
        same = all(np.array_equal(x, y) for x, y in pairs)
        (t_sim,) = best_of(lambda S=S, top=top, kw=kw: simulate(S, top, **kw), repeats=7)
        t_loop, t_sim2 = best_of(lambda S=S, top=top, kw=kw: numpy_step_loop(S, top, **kw),
                                 lambda S=S, top=top, kw=kw: simulate(S, top, **kw), repeats=2)
        t_ref, t_sim_short = best_of(
            lambda S=S, top=top, kw=short: simulate_agents(S, top, **kw),
            lambda S=S, top=top, kw=short: simulate(S, top, **kw), repeats=2)
        (t_short,) = best_of(lambda S=S, top=top, kw=short: simulate(S, top, **kw), repeats=7)
        t_sim, t_sim_short = min(t_sim, t_sim2), min(t_sim_short, t_short)
        scale = kw["steps"] / REF_STEPS
        tag = f"Ex.3 alpha={alpha:g}"
        row(f"simulate {tag}, 20000 steps", t_sim, "s", "<= 0.2 s", t_sim <= 0.2)
        row(f"numpy step loop {tag}, 20000 steps", t_loop, "s")
        row(f"speed-up vs numpy step loop, {tag}", t_loop / t_sim, "x")
        row(f"simulate_agents {tag}, {REF_STEPS} steps", t_ref, "s")
        ratio = t_ref * scale / t_sim
        if alpha == 0.25:         # the acceptance case; alpha = 2 is reported, not targeted
            row(f"speed-up vs simulate_agents, {tag} (ref. x{scale:g})", ratio, "x", ">= 50x",
                ratio >= 50)
        else:
            row(f"speed-up vs simulate_agents, {tag} (ref. x{scale:g})", ratio, "x")
        row(f"speed-up vs simulate_agents, {tag}, both {REF_STEPS} steps", t_ref / t_sim_short,
            "x")
        row(f"events after t0, {tag}, 20000 steps", res.total_events, "events",
            "= numpy loop", res.total_events == events)
        row(f"same events as simulate_agents, {tag}, {REF_STEPS} steps", float(same), "bool",
            "1", same)

    top = random_network(10_000)
    kw = dict(h=0.01, mu=1.5, triggers=Trigger("exponential", 1.0, 0.25), v0=[1.0, 0.0],
              eta0=0.0, steps=1000)
    t_big, t_lean = best_of(lambda: simulate(S_EX3, top, **kw),
                            lambda: simulate(S_EX3, top, record_errors=False, **kw), repeats=3)
    res = simulate(S_EX3, top, **kw)
    row("simulate 10^4 followers x 1000 steps", t_big, "s", "<= 2 s", t_big <= 2.0)
    prob = Problem.from_arrays(S_EX3, top, **kw)  # type: ignore[arg-type]
    (t_only,) = best_of(lambda: simulator.simulate(prob), repeats=3)
    row("same, Problem built beforehand (simulate alone)", t_only, "s")
    row("simulate 10^4 x 1000, record_errors=False", t_lean, "s")
    row("10^4 x 1000: follower-steps per second", 1e7 / t_big, "1/s")
    row("10^4 x 1000: events after t0", res.total_events, "events")
    return rows
