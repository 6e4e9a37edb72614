"""The follower observer's arithmetic written out in plain Python floats: a test oracle.

:class:`IeeeObserver` is the frozen :class:`~observer_oracle.OracleObserver` with its two
numeric steps — the update (eqs. (3), (25)) and the trigger's gap — redone one float operation at
a time, in the order :class:`~etswarm.protocol.observer.ObserverBank` documents: every product
and every sum rounded once (IEEE 754 double, what a Python float is), sums left to right, no
numpy and no BLAS in between. :class:`~etswarm.protocol.observer.FollowerObserver` must agree with
it bit for bit, in a bank of one and in a bank of many (``tests/protocol/test_observer_fast.py``).
Everything else (the trigger's thresholds, the roll-forward of a late broadcast, a resume) is
the original's. Not used by the package.
"""

from __future__ import annotations

import math

import numpy as np
from observer_oracle import OracleObserver

__all__ = ["IeeeObserver"]


def _dot(row: list[float], x: list[float]) -> float:
    s = row[0] * x[0]
    for a, b in zip(row[1:], x[1:], strict=True):
        s = s + a * b
    return s


class IeeeObserver(OracleObserver):
    def _gap(self) -> float:
        """The original's gap, summed left to right in floats."""
        d = [a - b for a, b in zip(self.eta.tolist(), self.pred[0].tolist(), strict=True)]
        return math.sqrt(_dot(d, d))

    def update(self) -> None:
        if not self._decided:
            raise RuntimeError(f"follower {self.id}: update() before decide() at step {self.k}")
        E, Phi = self.E.tolist(), self.Phi.tolist()
        P = self.pred.tolist()
        w = self.weights.tolist()
        wsum = float(self.weights.sum())
        n = len(P[0])
        rel = []
        for c in range(n):
            s = w[0] * P[1][c] if w else 0.0
            for r in range(1, len(w)):
                s = s + w[r] * P[1 + r][c]
            s = s + 0.0          # the rule's: -0.0 becomes 0.0, nothing else changes
            s = s - wsum * P[0][c]
            rel.append(self.gain * s)
        eta = self.eta.tolist()
        self.eta = np.array([_dot(E[a], eta) + _dot(Phi[a], rel) for a in range(n)])
        self.pred = np.array([[_dot(E[a], p) for a in range(n)] for p in P])
        self.k += 1
        self._decided = False
