"""Theorem 1 sweeps: closed form (vectorised) vs brute-force spectral-radius scanning.

Both compute, per sampling period h, whether h is feasible and the gain interval's ends; the
brute force builds F(mu) with expm for every mu it tries and refines the ends with brentq to
1e-13 (the closed form is exact to rounding), so the comparison is at equal accuracy. The two
run side by side in this one process; the ratio is of the time per h value.
"""

from __future__ import annotations

import time

import numpy as np

from etswarm.protocol.spectra import Spectra
from etswarm.protocol.theory.brute_force import brute_force_gain_interval
from etswarm.protocol.theory.gains import optimal_gain
from etswarm.protocol.theory.sampling import gain_interval, pair_geometry
from etswarm.protocol.theory.sweep import sweep_periods

S1 = np.array([[0.0, 100.0], [-100.0, 0.0]])
H1 = np.array([[2.0, -1.0, 0.0], [0.0, 1.0, -1.0], [-1.0, -1.0, 2.0]])


def _best(f, repeat: int = 3) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        best = min(best, time.perf_counter() - t0)
    return best


def run() -> list[dict]:
    sp = Spectra.of(S1, H1)
    hs = np.linspace(1e-4, 0.2, 100_000)

    def closed() -> None:
        geo = pair_geometry(sp, hs)
        gain_interval(geo)
        optimal_gain(geo)

    t_closed = _best(closed)
    sub = np.linspace(1e-3, 0.2, 12)
    t0 = time.perf_counter()
    agree = 0
    geo = pair_geometry(sp, sub)
    lo, hi, feas = gain_interval(geo)
    for j, h in enumerate(sub):
        bf = brute_force_gain_interval(S1, H1, float(h), mu_max=2000.0, grid=2000)
        ok = (bf is None) == (not feas[j]) and (bf is None or abs(bf[1] - hi[j]) <= 1e-8 * hi[j])
        agree += ok
    t_brute = (time.perf_counter() - t0) / sub.size
    per_closed = t_closed / hs.size
    t_sweep = _best(lambda: sweep_periods(sp, 1e-4, 0.2, 100_000), repeat=1)
    return [
        {"name": "closed form: 1e5 h of Example 1 (feasibility, interval, mu*)",
         "value": t_closed, "unit": "s", "target": "about 1 s", "ok": t_closed <= 1.5},
        {"name": "brute force per h (expm + eigvals scan + brentq)", "value": t_brute,
         "unit": "s"},
        {"name": "speed-up closed form / brute force, per h", "value": t_brute / per_closed,
         "unit": "x", "target": ">= 1000x", "ok": t_brute / per_closed >= 1000},
        {"name": "brute force agrees with closed form (of 12 h)", "value": agree,
         "unit": "h values", "ok": agree == sub.size},
        {"name": "exact sweep with boundaries, 1e5 user points", "value": t_sweep, "unit": "s"},
    ]
