"""Random systems for cross-checks: mixed spectra for S, random digraphs with a spanning tree."""

from __future__ import annotations

import numpy as np

from etswarm.protocol.graph import Topology


def random_S(rng: np.random.Generator, n_blocks: int | None = None, *, transform: bool = True
             ) -> np.ndarray:
    """Real S built from blocks with every kind of eigenvalue of the paper's partition:
    Re > 0, Re < 0, Re = 0 with Im != 0, and 0 — real or complex — then (optionally) a random
    similarity so nothing is structurally exact."""
    blocks = []
    k = n_blocks or int(rng.integers(1, 4))
    for _ in range(k):
        kind = rng.choice(["pos", "neg", "imag", "zero", "cpos", "cneg"])
        if kind == "pos":
            blocks.append(np.array([[rng.uniform(0.05, 2.0)]]))
        elif kind == "neg":
            blocks.append(np.array([[-rng.uniform(0.05, 2.0)]]))
        elif kind == "zero":
            blocks.append(np.array([[0.0]]))
        else:
            x = {"imag": 0.0, "cpos": rng.uniform(0.05, 1.0), "cneg": -rng.uniform(0.05, 1.0)}[kind]
            y = rng.uniform(0.3, 6.0)
            blocks.append(np.array([[x, y], [-y, x]]))
    n = sum(b.shape[0] for b in blocks)
    S = np.zeros((n, n))
    i = 0
    for b in blocks:
        S[i:i + b.shape[0], i:i + b.shape[0]] = b
        i += b.shape[0]
    if transform:
        T = rng.standard_normal((n, n)) + 2 * np.eye(n)
        S = T @ S @ np.linalg.inv(T)
    return S


def random_topology(rng: np.random.Generator, N: int, extra: float = 0.3,
                    weights: bool = True) -> Topology:
    """A random spanning tree rooted at the leader plus random extra edges (cycles allowed)."""
    A = np.zeros((N, N))
    a0 = np.zeros(N)
    order = rng.permutation(N)
    for pos, i in enumerate(order):
        parent = -1 if pos == 0 else int(rng.integers(-1, pos))
        w = rng.uniform(0.3, 2.0) if weights else 1.0
        if parent < 0:
            a0[i] = w
        else:
            A[i, order[parent]] = w
    for i in range(N):
        for j in range(N):
            if i != j and A[i, j] == 0 and rng.random() < extra:
                A[i, j] = rng.uniform(0.3, 2.0) if weights else 1.0
    return Topology(A, a0)
